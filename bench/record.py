"""Offline recording throughput: a 9-camera 640x480 animation, every PNG and text file written.

Prints one JSON object: sustained frames/s (median and p1-low over sliding windows of 10 frames,
after a warm-up) for colour only and for colour + 16-bit depth + part-label masks, with PNG
encoding in the writer threads (the default) and in two worker processes. Target on a 2-core
machine: >= 15 frames/s for colour only. Wall-clock numbers are noisy when other jobs share the
CPU; ``cpu_ms_per_frame`` (all threads, llvmpipe's included, and the encoder processes with
their start-up) is the steadier figure.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from vhand_live.model import DOF_INDEX, HandPose
from vhand_live.recorder import frame_times, record_offline
from vhand_live.render import Renderer
from vhand_live.render.camera import CameraRig

FRAMES = 100
WARMUP = 10
WINDOW = 10
SIZE = (640, 480)


def animation(n: int) -> HandPose:
    """A fist closing and opening with a turning wrist: every frame differs."""
    t = np.linspace(0.0, 2.0 * np.pi, n)
    close = 0.5 - 0.5 * np.cos(t)
    angles = np.zeros((n, 24))
    for finger in ("index", "middle", "ring", "pinky"):
        angles[:, DOF_INDEX[f"{finger}_mcp_flex"]] = 80.0 * close
        angles[:, DOF_INDEX[f"{finger}_pip_flex"]] = 95.0 * close
        angles[:, DOF_INDEX[f"{finger}_dip_flex"]] = 60.0 * close
    angles[:, DOF_INDEX["thumb_cmc_abd"]] = 30.0 * close
    angles[:, DOF_INDEX["wrist_rot"]] = 40.0 * np.sin(t)
    return HandPose.from_angles(angles)


def run_case(renderer: Renderer, rig: CameraRig, poses: HandPose, out: Path, **kw: object) -> dict:
    stamps: list[float] = []
    cpu0 = os.times()
    t0 = time.perf_counter()
    stats = record_offline(
        poses,
        frame_times(len(poses), 20.0),
        renderer,
        rig,
        list(range(9)),
        out,
        prefix="bench",
        fps=20.0,
        progress=lambda done, total: stamps.append(time.perf_counter()),
        force=True,
        **kw,  # type: ignore[arg-type]
    )
    total_s = time.perf_counter() - t0
    cpu1 = os.times()
    # CPU of this process (GL thread, llvmpipe's threads, writers) and of the encoder processes
    # (counted once they have exited, at the end of the recording).
    cpu_s = sum(cpu1[i] - cpu0[i] for i in range(4))
    st = np.array(stamps[WARMUP:])
    rates = WINDOW / (st[WINDOW:] - st[:-WINDOW])
    sustained = (len(st) - 1) / (st[-1] - st[0])
    return {
        "sustained_fps": round(float(sustained), 2),
        "window_fps_median": round(float(np.median(rates)), 2),
        "window_fps_p1_low": round(float(np.percentile(rates, 1)), 2),
        "end_to_end_fps": round(stats.written / total_s, 2),
        "cpu_ms_per_frame": round(1000.0 * cpu_s / stats.written, 1),
        "frames": stats.written,
        "mb_per_frame": round(stats.bytes_written / stats.written / 1e6, 2),
    }


def render_only(
    renderer: Renderer, rig: CameraRig, poses: HandPose, outputs: tuple[str, ...]
) -> dict:
    """The renderer alone (what the recorder asks of it per frame), for comparison."""
    cpu0 = os.times()
    t0 = time.perf_counter()
    for i in range(len(poses)):
        renderer.render(poses[i], rig, cameras=range(9), outputs=outputs)
    wall_s = time.perf_counter() - t0
    cpu_s = sum(b - a for a, b in zip(cpu0[:4], os.times()[:4], strict=True))
    return {
        "fps": round(len(poses) / wall_s, 2),
        "cpu_ms_per_frame": round(1000.0 * cpu_s / len(poses), 1),
    }


def main() -> None:
    frames = int(sys.argv[1]) if len(sys.argv) > 1 else FRAMES
    rig = CameraRig.default(size=SIZE)
    poses = animation(frames)
    results: dict[str, object] = {"bench": "record", "cameras": 9, "size": list(SIZE)}
    tmp = Path(tempfile.mkdtemp(prefix="vhand-bench-record-"))
    try:
        with Renderer.offscreen(size=SIZE) as renderer:
            renderer.render(poses[0], rig, cameras=range(9), outputs=("rgb", "depth", "mask"))
            results["render_only_rgb_depth"] = render_only(renderer, rig, poses, ("rgb", "depth"))
            results["render_only_rgb_depth_mask"] = render_only(
                renderer, rig, poses, ("rgb", "depth", "mask")
            )
            for encoder, processes in (("threads", 0), ("processes", 2)):
                for label, extra in (("rgb", False), ("rgb_depth_masks", True)):
                    results[f"{label}_{encoder}"] = run_case(
                        renderer,
                        rig,
                        poses,
                        tmp / f"{label}-{encoder}",
                        depth=extra,
                        masks=extra,
                        encoder_processes=processes,
                    )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    results["target_min_fps"] = 15
    print(json.dumps(results))


if __name__ == "__main__":
    main()
