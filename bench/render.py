"""Offscreen rendering speed (EGL; llvmpipe on a CPU-only machine).

Prints one JSON object: frames/s for the nine-camera rig at 640x480 with RGB readback, with RGB
and depth (what a recording reads), with all three outputs (RGB, depth, mask), and for a single
640x480 view; the median and the slowest 1% of frames, and the CPU time per frame. Targets on a
2-core machine: nine views >= 25 frames/s, one view >= 150 frames/s. Wall-clock rates drop when
other processes share the cores: the floor, measured in the same run, is what handing nine
640x480 images to numpy costs with nothing drawn (one framebuffer of nine tiles, RGBA and
metric depth, read into new arrays); each nine-view entry's ``ratio_to_floor`` is its frame
time over the floor's, and ``load_average_1min`` says how busy the machine was.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable

import numpy as np

from vhand_live.model import HandPose
from vhand_live.render import CameraRig, Renderer, RenderStyle


def rates(step: Callable[[int], object], frames: int) -> dict[str, float]:
    step(0)  # warm up: shader compile, buffers, first allocation
    times = []
    cpu0 = time.process_time()
    for i in range(frames):
        t0 = time.perf_counter()
        step(i)
        times.append(time.perf_counter() - t0)
    cpu_ms = (time.process_time() - cpu0) / frames * 1000.0
    fps = 1.0 / np.array(times)
    return {
        "median_fps": round(float(np.median(fps)), 1),
        "p99_fps": round(float(np.percentile(fps, 1)), 1),
        # CPU time of all threads (llvmpipe rasterises on two): less sensitive to other load
        "cpu_ms_per_frame": round(cpu_ms, 2),
    }


def readback_floor(
    renderer: Renderer, size: tuple[int, int], views: int
) -> Callable[[int], object]:
    """One frame of the floor: ``views`` images' RGBA and depth read into new numpy arrays
    from a framebuffer of the renderer's context, nothing drawn."""
    w, h = size
    ctx = renderer.ctx
    fbo = ctx.framebuffer(
        [ctx.texture((w, h * views), 4), ctx.texture((w, h * views), 1, dtype="f4")]
    )

    def step(i: int) -> object:
        rgba = np.empty((h * views, w, 4), np.uint8)
        depth = np.empty((h * views, w), np.float32)
        fbo.read_into(rgba, components=4, attachment=0)
        fbo.read_into(depth, components=1, attachment=1, dtype="f4")
        return rgba, depth

    return step


def over_floor(entry: dict[str, float], floor: dict[str, float]) -> dict[str, float]:
    """The entry with its frame time over the floor's (median frame times)."""
    return {**entry, "ratio_to_floor": round(floor["median_fps"] / entry["median_fps"], 2)}


def main() -> None:
    rig = CameraRig.default(size=(640, 480))
    t0 = time.perf_counter()
    renderer = Renderer.offscreen(size=(640, 480))
    mesh = renderer.mesh()
    build_s = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    poses = [HandPose.from_angles(rng.uniform(0, 60, 24)) for _ in range(16)]
    style = RenderStyle()
    nine = list(range(9))

    def nine_rgb(i: int) -> object:
        return renderer.render(poses[i % 16], rig, cameras=nine, style=style)

    def nine_rgb_depth(i: int) -> object:
        return renderer.render(
            poses[i % 16], rig, cameras=nine, style=style, outputs=("rgb", "depth")
        )

    def nine_all(i: int) -> object:
        return renderer.render(
            poses[i % 16], rig, cameras=nine, style=style, outputs=("rgb", "depth", "mask")
        )

    def one_rgb(i: int) -> object:
        return renderer.render(poses[i % 16], rig, cameras=[0], style=style)

    load = [round(os.getloadavg()[0], 2)]
    floor = rates(readback_floor(renderer, (640, 480), 9), 60)
    result = {
        "bench": "render",
        "renderer": renderer.ctx.info["GL_RENDERER"],
        "triangles": mesh.num_triangles,
        "mesh_build_and_context_s": round(build_s, 2),
        "floor_nine_640x480_readbacks": floor,
        "nine_views_640x480_rgb": {**over_floor(rates(nine_rgb, 60), floor), "target_min_fps": 25},
        # what a recording reads (depth decides the keypoints' visibility), without masks
        "nine_views_640x480_rgb_depth": over_floor(rates(nine_rgb_depth, 40), floor),
        "nine_views_640x480_rgb_depth_mask": over_floor(rates(nine_all, 40), floor),
        "one_view_640x480_rgb": {**rates(one_rgb, 300), "target_min_fps": 150},
    }
    load.append(round(os.getloadavg()[0], 2))
    result["load_average_1min"] = {"start": load[0], "end": load[1]}
    renderer.close()
    print(json.dumps(result))


if __name__ == "__main__":
    main()
