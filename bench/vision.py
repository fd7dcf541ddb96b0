"""Vision bridge speed: frames/s of the whole bridge and the share of each stage.

The input is a short clip rendered by the twin itself (the built-in gestures open -> fist ->
point -> V, interpolated, seen by the movable camera), written as PNG files. The bridge runs on
it as ``vhand vision CLIP --track --overlay translucent --local-fit`` would: read the frame,
MediaPipe Hands (tracking mode, full model), publish the observation over a real ZeroMQ socket to
a subscriber, fit the keypoints (``KeypointFitter``), place the fitted hand by PnP and render the
translucent overlay from the aligned camera (EGL). Prints one JSON object: frames/s (median and
p99 of the per-frame rate), milliseconds per stage, and the fit's share of the frame.

``python bench/vision.py --rig`` measures the multi-view path instead (``vhand vision --rig``):
fusion + fit milliseconds per frame of three views (cameras 0, 3, 6: the clip's true keypoints
projected with 1 px noise, warm-started frame after frame), against the floor of the 3-D fit
alone on the same triangulated keypoints; and end-to-end instants/s of three 640x480 PNG views
(each worker reading and decoding its view, MediaPipe in tracking mode, fusion and fit in this
process), with the CPU time an instant costs in all the bridge's processes and MediaPipe's
share of it, against two floors on the same frames already decoded: MediaPipe alone in one
process, the views one after the other (measured before and after the pipeline), and MediaPipe
alone in one process per view at once; then the pipeline with 1 and 2 workers. ``--fusion``
prints the fusion + fit part alone.

Numbers taken while other jobs use the two cores are noisy (Linux shares the CPU per session,
so the frames/s follow what other sessions leave); the CPU per instant and its ratio to
MediaPipe's own CPU do not depend on them. Rerun on an idle machine.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import zmq
from pipeline import cpu_s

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


RIG_CAMERAS = (0, 3, 6)


def clip_poses() -> list:
    """The interpolated gesture clip's poses (built-in gestures, no database file needed)."""
    from vhand_live.vision.evaluation import gesture_poses

    poses = list(gesture_poses(GESTURES).values())
    out = []
    for a, b in zip(poses, poses[1:] + poses[:1], strict=True):
        for t in np.linspace(0.0, 1.0, STEPS_PER_GESTURE, endpoint=False):
            out.append(a.replace(angles_deg=(1 - t) * a.angles_deg + t * b.angles_deg))
    return out


def fusion_timings() -> dict:
    from vhand_live.fitting.keypoints import KeypointFitter
    from vhand_live.model.skeleton import hand_size
    from vhand_live.render.camera import CameraRig
    from vhand_live.vision.fitting import CameraView, ObservationFitter
    from vhand_live.vision.fusion import triangulate
    from vhand_live.vision.landmarks import mediapipe_landmarks

    rig = CameraRig.default(size=(640, 480))
    rng = np.random.default_rng(0)
    frames = []
    landmarks = mediapipe_landmarks()  # the fitter's model of the detector's landmarks
    for pose in clip_poses() * 2:
        kp = landmarks.landmarks_m(pose, hand_size("male-p50"))[0]
        views = []
        for cid in RIG_CAMERAS:
            cam = rig.by_id(cid)
            px, _ = cam.project(kp)
            noisy = px + rng.normal(0.0, 1.0, px.shape)
            views.append(CameraView(noisy, cam.K, cam.world_from_camera, np.ones(21)))
        frames.append(views)
    fitter = ObservationFitter(size="male-p50")
    floor = KeypointFitter(size="male-p50")
    fused_s, floor_s, fused_cpu, floor_cpu = [], [], [], []
    for i, views in enumerate(frames):
        t, c = time.perf_counter(), time.process_time()
        fitter.fit_views(views, "right")
        dt, dc = time.perf_counter() - t, time.process_time() - c
        tri = triangulate(views)
        t, c = time.perf_counter(), time.process_time()
        floor.fit(tri.keypoints_m, confidence=tri.confidence, hand="right")
        df, dfc = time.perf_counter() - t, time.process_time() - c
        if i >= WARMUP_FRAMES:
            fused_s.append(dt)
            floor_s.append(df)
            fused_cpu.append(dc)
            floor_cpu.append(dfc)
    med, flo = float(np.median(fused_s)), float(np.median(floor_s))
    return {
        "frames": len(fused_s),
        "fusion_fit_ms": {
            "median": round(med * 1000, 3),
            "p99": round(float(np.percentile(fused_s, 99)) * 1000, 3),
        },
        "floor_3d_fit_ms": {
            "median": round(flo * 1000, 3),
            "p99": round(float(np.percentile(floor_s, 99)) * 1000, 3),
        },
        "ratio": round(med / flo, 2),
        # CPU time of this process: what the work costs when other jobs share the cores
        "fusion_fit_cpu_ms": {
            "median": round(float(np.median(fused_cpu)) * 1000, 3),
            "p99": round(float(np.percentile(fused_cpu, 99)) * 1000, 3),
        },
        "floor_3d_fit_cpu_ms": {"median": round(float(np.median(floor_cpu)) * 1000, 3)},
        "cpu_ratio": round(float(np.median(fused_cpu)) / max(float(np.median(floor_cpu)), 1e-9), 2),
        "target_ms": 3.0,
    }


def _cpu_s(pids: list[int]) -> float:
    """CPU seconds (user + system, all threads) the processes have used so far (Linux /proc)."""
    return sum(cpu_s(pid) for pid in pids)


def bridge_rate(root: Path, cameras: tuple[int, ...], workers: int | None = None) -> dict:
    """Instants/s of ``vhand vision --rig`` with a local fit over the rendered clip, and the CPU
    time an instant costs in all of the bridge's processes (this one and the workers)."""
    from vhand_live.render.camera import CameraRig
    from vhand_live.vision.multiview import PREFETCH_FRAMES, MultiViewBridge, MultiViewConfig
    from vhand_live.vision.rig import Rig

    entries = [e for e in CameraRig.default(size=(640, 480)).rig_cameras() if e["id"] in cameras]
    bridge = MultiViewBridge(
        MultiViewConfig(
            rig=Rig.from_entries(entries),
            inputs=[str(root / f"cam{c}") for c in cameras],
            static_images=False,
            local_fit=True,
            publish=False,
            hand_size="male-p50",
            workers=workers,
        )
    )
    pids = [os.getpid(), *bridge.pool.pids]
    n = len(list((root / f"cam{cameras[0]}").iterdir()))
    # CPU is read where the workers are PREFETCH_FRAMES ahead at both ends (steady state)
    last = n - 1 - PREFETCH_FRAMES
    frame_s: list[float] = []
    timings: dict[str, list[float]] = {}
    cpu0 = cpu1 = 0.0
    t_prev = time.perf_counter()
    for i, r in enumerate(bridge.instants()):
        now = time.perf_counter()
        if i == WARMUP_FRAMES:
            cpu0 = _cpu_s(pids)
        if i == last:
            cpu1 = _cpu_s(pids)
        if WARMUP_FRAMES < i <= last:
            frame_s.append(now - t_prev)
            for k, v in r.timings_s.items():
                timings.setdefault(k, []).append(v)
        t_prev = now
    med = float(np.median(frame_s))
    cpu_per_instant = (cpu1 - cpu0) / len(frame_s)
    return {
        "views": len(cameras),
        "workers": bridge.pool.workers,
        "instants": len(frame_s),
        "fps": {
            "median": round(1.0 / med, 2),
            "p99_low": round(1.0 / float(np.percentile(frame_s, 99)), 2),
        },
        "cpu_ms_per_instant": round(cpu_per_instant * 1000, 1),
        # MediaPipe's CPU (all views) as a part of everything the bridge's processes spent
        "mediapipe_cpu_share": round(float(np.mean(timings["detect_cpu"])) / cpu_per_instant, 3),
        "stage_ms_median": {k: round(float(np.median(v)) * 1000, 2) for k, v in timings.items()},
    }


def _read_view(folder: Path) -> list:
    from vhand_live.vision.sources import read_image

    return [read_image(p) for p in sorted(folder.iterdir())]


def _mediapipe_alone(folder: Path, barrier: Any, out: Any) -> None:
    """One view's MediaPipe on its frames, already decoded, nothing else (a floor's worker)."""
    from vhand_live.vision.detector import MediaPipeHands

    images = _read_view(folder)
    with MediaPipeHands(static_images=False) as detector:
        for image in images[:WARMUP_FRAMES]:
            detector.detect(image)
        barrier.wait()
        t = time.perf_counter()
        for image in images[WARMUP_FRAMES:]:
            detector.detect(image)
        out.put(time.perf_counter() - t)


def mediapipe_one_process(root: Path, cameras: tuple[int, ...]) -> dict:
    """MediaPipe alone on the same frames (decoded beforehand, tracking mode, full model), the
    views one after the other in one process: its frames/s and CPU per instant."""
    from vhand_live.vision.detector import MediaPipeHands

    views = [_read_view(root / f"cam{c}") for c in cameras]
    detectors = [MediaPipeHands(static_images=False) for _ in cameras]
    instant_s, instant_cpu = [], []
    try:
        for k in range(len(views[0])):
            t, c = time.perf_counter(), time.process_time()
            for detector, images in zip(detectors, views, strict=True):
                detector.detect(images[k])
            if k >= WARMUP_FRAMES:
                instant_s.append(time.perf_counter() - t)
                instant_cpu.append(time.process_time() - c)
    finally:
        for detector in detectors:
            detector.close()
    return {
        "fps": round(1.0 / float(np.median(instant_s)), 2),
        "cpu_ms_per_instant": round(float(np.mean(instant_cpu)) * 1000, 1),
    }


def mediapipe_parallel(root: Path, cameras: tuple[int, ...]) -> float:
    """Frames/s of MediaPipe alone with one process per view at once, the frames decoded
    beforehand: what no pipeline of one worker per view beats on these cores."""
    ctx = mp.get_context("spawn")
    barrier, out = ctx.Barrier(len(cameras)), ctx.Queue()
    procs = [
        ctx.Process(target=_mediapipe_alone, args=(root / f"cam{c}", barrier, out)) for c in cameras
    ]
    for proc in procs:
        proc.start()
    elapsed = [out.get(timeout=300) for _ in procs]
    for proc in procs:
        proc.join()
    measured = len(list((root / f"cam{cameras[0]}").iterdir())) - WARMUP_FRAMES
    return round(measured / max(elapsed), 2)


def rig_main() -> None:
    import cv2

    from vhand_live.render import CameraRig, Renderer

    timings = fusion_timings()
    rig = CameraRig.default(size=(640, 480))
    poses = clip_poses()[: 2 * STEPS_PER_GESTURE]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for c in RIG_CAMERAS:
            (root / f"cam{c}").mkdir()
        with Renderer.offscreen((640, 480)) as renderer:
            for n, pose in enumerate(poses):
                out = renderer.render(pose, rig, cameras=list(RIG_CAMERAS))
                for c in RIG_CAMERAS:
                    rgb = np.ascontiguousarray(out[c].rgb[..., ::-1])
                    cv2.imwrite(str(root / f"cam{c}" / f"{n:04d}.png"), rgb)
        load = os.getloadavg()[0]
        # the floors before and after the pipeline, which the load of other jobs moves
        before = mediapipe_one_process(root, RIG_CAMERAS)
        three = bridge_rate(root, RIG_CAMERAS)
        after = mediapipe_one_process(root, RIG_CAMERAS)
        parallel = mediapipe_parallel(root, RIG_CAMERAS)
        scaling = {w: bridge_rate(root, RIG_CAMERAS, workers=w)["fps"]["median"] for w in (1, 2)}
        load = (load + os.getloadavg()[0]) / 2
    fps = three["fps"]["median"]
    floors = {
        "one_process_fps_before_after": [before["fps"], after["fps"]],
        "one_process_cpu_ms_per_instant": round(
            (before["cpu_ms_per_instant"] + after["cpu_ms_per_instant"]) / 2, 1
        ),
        "parallel_fps": parallel,
    }
    one_process_fps = (before["fps"] + after["fps"]) / 2
    print(
        json.dumps(
            {
                "bench": "vision-rig",
                **timings,
                "end_to_end": three,
                "floor_mediapipe": floors,
                "fps_ratio_to_mediapipe_one_process": round(fps / one_process_fps, 3),
                "fps_ratio_to_mediapipe_parallel": round(fps / floors["parallel_fps"], 3),
                # what an instant costs against MediaPipe's own cost: this ratio does not
                # depend on how much of the cores other jobs leave
                "cpu_ratio_to_mediapipe": round(
                    three["cpu_ms_per_instant"] / floors["one_process_cpu_ms_per_instant"], 3
                ),
                "fps_by_workers": {**scaling, three["workers"]: fps},
                "target_fps": 10.0,
                "cores": os.cpu_count(),
                "load_average_1min": round(load, 2),
                "note": "2-core machine shared with other jobs: rerun idle for stable numbers",
            }
        )
    )


if __name__ == "__main__":
    if sys.argv[1:] == ["--rig"]:
        rig_main()
    elif sys.argv[1:] == ["--fusion"]:
        # the fusion + fit milliseconds alone (the first part of --rig), in a few seconds
        print(json.dumps({"bench": "vision-fusion", **fusion_timings()}))
    else:
        main()
