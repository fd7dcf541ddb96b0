"""Dataset throughput on Dask, and the cost of the quality preset.

Prints one JSON object:

- ``dataset``: annotated images per second (640x480 RGB + depth + part mask, the frame's
  manifest entry and text file, and the shard's FreiHAND and COCO exports), rendered by
  ``build_dataset`` on a LocalCluster of 1 and then 2 worker processes (each worker warmed up
  first: its renderer, its skin template, its shaders; each timed shard adapts the template
  to its subject). ``images_per_s`` is the steady rate: the frames of the shards that end
  after every worker's first one, over the time from the last of those first ends to the
  last shard's end, so that connecting the client and filling the pipeline (a fixed cost,
  which weighed more the faster the run) stay out of it; ``images_per_s_whole_run`` counts
  them. Each worker renders ``--shards-per-worker`` shards of ``--frames-per-shard`` frames
  (default 8 x 6: 48 images a worker; 3 x 3 was too few for a stable figure). The clusters
  are ``build_dataset``'s own (``runner.local_cluster``: with a worker per core, each worker
  rasterises on its own thread). The floor is one such worker alone, measured in the same
  run; ``scaling`` = 2 workers / that worker (target >= 1.7 on two free cores; on cores
  shared with other work it says how much is left: ``load_average_1min`` around each phase
  says how busy the machine was). ``one_worker_all_cores`` is what ``--workers 1`` gives
  (its rasteriser's threads on every core), and the two workers' rate over it.
- ``render``: frames/s of the nine-camera rig at 640x480 (RGB + depth + mask) with the
  ``fast`` and the ``quality`` preset in this process, frames interleaved (median, slowest
  1%, CPU of all threads per frame), and their ratio; interleaved with them the floor of
  bench/render.py (nine 640x480 images' RGBA and depth read into numpy, nothing drawn), and
  each preset's frame time over the floor's.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from vhand_live.dataset.spec import DatasetSpec

os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error")

SPEC = """
frames = {frames}
seed = {seed}
frames_per_shard = {per_shard}
size = [640, 480]
cameras = [0]
preset = "quality"
[poses]
animations = 0.0
"""


def spec(tmp: Path, name: str, frames: int, per_shard: int, seed: int) -> DatasetSpec:
    from vhand_live.dataset.spec import load_spec

    path = tmp / f"{name}.toml"
    path.write_text(SPEC.format(frames=frames, per_shard=per_shard, seed=seed))
    return load_spec(path)


def process_cpu_s() -> float:
    """CPU seconds of this process, every thread (a worker's llvmpipe and PNG threads too)."""
    import psutil  # type: ignore[import-untyped]

    times = psutil.Process().cpu_times()
    return float(times.user + times.system)


def warm_worker(size: tuple[int, int]) -> None:
    from vhand_live.dataset.shard import TEMPLATE_HAND_SIZE, subject_mesh, worker_renderer
    from vhand_live.model import HandPose
    from vhand_live.render import CameraRig, RenderStyle

    renderer = worker_renderer(size)
    renderer.use_meshes([subject_mesh(TEMPLATE_HAND_SIZE)])
    renderer.render(
        HandPose.rest(),
        CameraRig.default(size=size),
        cameras=[0],
        style=RenderStyle.preset("quality"),
        outputs=("rgb", "depth", "mask"),
    )


def dataset_rate(
    tmp: Path,
    workers: int,
    shards_per_worker: int,
    per_shard: int,
    raster_threads: int | None = None,
) -> dict:
    """The rate of ``workers`` workers of the embedded cluster (``build_dataset``'s own, with
    its per-worker raster threads), or with ``LP_NUM_THREADS=raster_threads`` when given."""
    from distributed import Client

    from vhand_live.dataset.runner import build_dataset, local_cluster
    from vhand_live.render import RASTER_THREADS_ENV

    cluster = local_cluster(workers, raster_threads)
    tag = "-own" if raster_threads is None else f"-lp{raster_threads}"  # a folder per run
    with cluster, Client(cluster) as client:
        env = client.run(lambda: os.environ.get(RASTER_THREADS_ENV))
        # every worker opens its renderer, builds its skin template and compiles its shaders
        # before the clock starts (a warm-up dataset alone may land on one worker); as a task,
        # so in the thread that runs the shards (an EGL context is current in one thread)
        client.gather(
            [
                client.submit(warm_worker, (640, 480), workers=[address], pure=False)
                for address in client.scheduler_info()["workers"]
            ]
        )
        warm = spec(tmp, f"warm{workers}{tag}", workers, 1, seed=100 + workers)
        build_dataset(warm, tmp / f"warm{workers}{tag}", scheduler=cluster.scheduler_address)
        timed = spec(
            tmp, f"timed{workers}{tag}", workers * shards_per_worker * per_shard, per_shard, 1
        )
        done: list[float] = []
        workers_cpu0 = client.run(process_cpu_s)
        main_cpu0 = time.process_time()
        t0 = time.perf_counter()
        build_dataset(
            timed,
            tmp / f"timed{workers}{tag}",
            scheduler=cluster.scheduler_address,
            progress=lambda n, total: done.append(time.perf_counter()),
        )
        seconds = time.perf_counter() - t0
        main_cpu_s = time.process_time() - main_cpu0
        workers_cpu = client.run(process_cpu_s)
    workers_cpu_s = sum(workers_cpu[a] - workers_cpu0[a] for a in workers_cpu0)
    frames = workers * shards_per_worker * per_shard
    # progress() is called once before any shard (frames already done), then once per shard
    ends = np.array(done[1:])
    # the workers start together, so their first shards end together: the clock runs from the
    # end of every worker's first shard to the last shard's end, and counts the shards between
    steady_s = float(ends[-1] - ends[workers - 1])
    # per-shard wall time per image, from the completion times of the shards
    gaps = np.diff(np.array([t0, *ends]))
    per_image_s = gaps[gaps > 0] * workers / per_shard
    return {
        "workers": workers,
        "images": frames,
        "seconds": round(seconds, 2),
        "images_per_s": round((frames - workers * per_shard) / steady_s, 3),
        "images_per_s_whole_run": round(frames / seconds, 3),
        "median_s_per_image": round(float(np.median(per_image_s)), 3),
        "p99_s_per_image": round(float(np.percentile(per_image_s, 99)), 3),
        # how many cores the worker processes kept busy (all their threads) and the client's
        # process (client, scheduler, planning, index writes): one worker already near 2 of
        # 2 cores leaves a second one little to add
        "raster_threads_per_worker": next(iter(env.values()), None),
        "worker_processes_cores_busy": round(workers_cpu_s / seconds, 2),
        "client_process_cores_busy": round(main_cpu_s / seconds, 2),
    }


def render_rates(frames: int) -> dict:
    """Nine-view frames/s of both presets and of the floor, frames interleaved (floor, fast,
    quality, floor, ...) so that a change in the machine's load falls on all alike."""
    from render import readback_floor

    from vhand_live.model import HandPose
    from vhand_live.render import CameraRig, Renderer, RenderStyle

    rig = CameraRig.default(size=(640, 480))
    rng = np.random.default_rng(0)
    poses = [HandPose.from_angles(rng.uniform(0, 60, 24)) for _ in range(8)]
    styles = {name: RenderStyle.preset(name) for name in ("fast", "quality")}
    with Renderer.offscreen(size=(640, 480)) as renderer:

        def render_step(style: RenderStyle) -> Callable[[int], object]:
            def step(i: int) -> object:
                return renderer.render(
                    poses[i % 8], rig, style=style, outputs=("rgb", "depth", "mask")
                )

            return step

        steps = {
            "floor": readback_floor(renderer, (640, 480), 9),
            **{name: render_step(style) for name, style in styles.items()},
        }
        for step in steps.values():
            step(0)
        times: dict[str, list[float]] = {name: [] for name in steps}
        cpu_s = dict.fromkeys(steps, 0.0)
        for i in range(frames):
            for name, step in steps.items():
                c0, t0 = time.process_time(), time.perf_counter()
                step(i)
                times[name].append(time.perf_counter() - t0)
                cpu_s[name] += time.process_time() - c0
    out = {}
    for name, seconds in times.items():
        fps = 1.0 / np.array(seconds)
        out[name] = {
            "median_fps": round(float(np.median(fps)), 2),
            "p99_fps": round(float(np.percentile(fps, 1)), 2),
            "cpu_ms_per_frame": round(cpu_s[name] / frames * 1000.0, 1),
        }
    for name in styles:
        ratio = out["floor"]["median_fps"] / out[name]["median_fps"]
        out[name]["ratio_to_floor"] = round(ratio, 2)
    return out


def load_average() -> float:
    """The machine's 1-minute load average: how much of its cores other work took."""
    return round(os.getloadavg()[0], 2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shards-per-worker", type=int, default=8)
    parser.add_argument("--frames-per-shard", type=int, default=6)
    parser.add_argument("--render-frames", type=int, default=10, help="nine-view frames a preset")
    args = parser.parse_args()
    if args.shards_per_worker < 2 or args.frames_per_shard < 1 or args.render_frames < 1:
        parser.error("--shards-per-worker must be >= 2, the other counts >= 1")
    sizes = {"shards_per_worker": args.shards_per_worker, "per_shard": args.frames_per_shard}
    tmp = Path(tempfile.mkdtemp(prefix="vhand-bench-dataset-"))
    load = {"start": load_average()}
    try:
        # the floor: one worker as each of two runs (rasterising on its own thread)
        one = dataset_rate(tmp, workers=1, raster_threads=0, **sizes)
        load["after_1_worker"] = load_average()
        two = dataset_rate(tmp, workers=2, **sizes)
        load["after_2_workers"] = load_average()
        # what `vhand dataset --workers 1` gives on this machine: its raster threads on every core
        alone = dataset_rate(tmp, workers=1, **sizes)
        load["after_1_worker_all_cores"] = load_average()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    rates = render_rates(args.render_frames)
    load["end"] = load_average()
    fast, quality = rates["fast"], rates["quality"]
    print(
        json.dumps(
            {
                "bench": "dataset",
                "cpu_count": os.cpu_count(),
                "load_average_1min": load,
                "dataset": {
                    "image": "640x480 rgb+depth+mask, annotations and exports, quality preset",
                    "floor_1_worker": one,
                    "two_workers": two,
                    "scaling": round(two["images_per_s"] / one["images_per_s"], 2),
                    "scaling_target": 1.7,
                    "one_worker_all_cores": alone,
                    "two_workers_over_one_worker_all_cores": round(
                        two["images_per_s"] / alone["images_per_s"], 2
                    ),
                },
                "render_9_views_640x480": {
                    "floor_nine_640x480_readbacks": rates["floor"],
                    "fast": fast,
                    "quality": quality,
                    "quality_over_fast": round(quality["median_fps"] / fast["median_fps"], 3),
                    "targets_fps": {"fast": 25, "quality": 10},
                },
            }
        )
    )


if __name__ == "__main__":
    main()
