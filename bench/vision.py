"""Vision bridge speed: frames/s of the whole bridge and the share of each stage.

The input is a short clip rendered by the twin itself (the built-in gestures open -> fist ->
point -> V, interpolated, seen by the movable camera), written as PNG files. The bridge runs on
it as ``vhand vision CLIP --track --overlay translucent --local-fit`` would: read the frame,
MediaPipe Hands (tracking mode, full model), publish the observation over a real ZeroMQ socket to
a subscriber, fit the keypoints (``KeypointFitter``), place the fitted hand by PnP and render the
translucent overlay from the aligned camera (EGL). Prints one JSON object: frames/s (median and
p99 of the per-frame rate), milliseconds per stage, and the fit's share of the frame.

Numbers taken while other jobs use the two cores are noisy; rerun on an idle machine.
"""

from __future__ import annotations

import json
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zmq

GESTURES = ("basic/open", "basic/fist", "basic/point", "asl-letters/V")
STEPS_PER_GESTURE = 12
WARMUP_FRAMES = 5


def render_clip(folder: Path, calibration: Path) -> int:
    """Write the interpolated gesture clip as PNG frames and camera 0's calibration (JSON)."""
    import cv2

    from vhand_live.db import GestureDB
    from vhand_live.render import CameraRig, Renderer
    from vhand_live.vision.evaluation import gesture_poses

    with GestureDB.open(folder / "gestures.sqlite") as db:
        poses = list(gesture_poses(GESTURES, db).values())
    rig = CameraRig.default(size=(640, 480))
    calibration.write_text(json.dumps({"K": rig[0].K.tolist(), "size": list(rig[0].size)}))
    n = 0
    with Renderer.offscreen((640, 480)) as renderer:
        for a, b in zip(poses, poses[1:] + poses[:1], strict=True):
            for t in np.linspace(0.0, 1.0, STEPS_PER_GESTURE, endpoint=False):
                pose = a.replace(angles_deg=(1 - t) * a.angles_deg + t * b.angles_deg)
                rgb = renderer.render(pose, rig, cameras=[0])[0].rgb
                cv2.imwrite(str(folder / f"clip_{n:04d}.png"), np.ascontiguousarray(rgb[..., ::-1]))
                n += 1
    return n


def main() -> None:
    from vhand_live.vision.bridge import BridgeConfig, VisionBridge

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "clip"
        folder.mkdir()
        calibration = Path(tmp) / "camera0.json"
        n = render_clip(folder, calibration)
        ctx = zmq.Context()
        sub = ctx.socket(zmq.SUB)
        sub.setsockopt(zmq.LINGER, 0)
        port = sub.bind_to_random_port("tcp://127.0.0.1")
        sub.setsockopt(zmq.SUBSCRIBE, b"observation")
        received = [0]
        stop = threading.Event()

        def drain() -> None:  # the daemon's side: receive and discard
            while not stop.is_set():
                if sub.poll(50):
                    sub.recv_multipart()
                    received[0] += 1

        thread = threading.Thread(target=drain, daemon=True)
        thread.start()
        bridge = VisionBridge(
            BridgeConfig(
                source=str(folder),
                observe=f"tcp://127.0.0.1:{port}",
                static_images=False,
                overlay="translucent",
                local_fit=True,
                hand_size="male-p50",  # the clip's hand; the fit does not estimate it
                out_dir=Path(tmp) / "overlay",
                calibration=calibration,
            )
        )
        frame_s: list[float] = []
        stages: dict[str, list[float]] = {}
        detected = 0
        t_prev = time.perf_counter()
        for i, result in enumerate(bridge.frames()):
            now = time.perf_counter()
            if i >= WARMUP_FRAMES:
                frame_s.append(now - t_prev)
                for k, v in result.timings_s.items():
                    stages.setdefault(k, []).append(v)
                detected += result.detection is not None
            t_prev = now
        stop.set()
        thread.join()
        sub.close(0)
        ctx.term()
    fps = 1.0 / np.array(frame_s)
    stage_ms = {k: round(float(np.median(v)) * 1000, 2) for k, v in stages.items()}
    total_ms = float(np.median(frame_s)) * 1000
    print(
        json.dumps(
            {
                "bench": "vision",
                "frames": len(frame_s),
                "clip_frames": n,
                "detected": detected,
                "observations_received": received[0],
                "bridge_fps": {
                    "median": round(float(np.median(fps)), 1),
                    "p99_low": round(float(np.percentile(fps, 1)), 1),
                },
                "frame_ms": {
                    "median": round(total_ms, 2),
                    "p99": round(float(np.percentile(frame_s, 99)) * 1000, 2),
                },
                "stage_ms_median": stage_ms,
                "fit_share": round(stage_ms.get("fit", 0.0) / total_ms, 3),
                "note": "2-core machine shared with other jobs: rerun idle for stable numbers",
            }
        )
    )


if __name__ == "__main__":
    main()
