"""``vhand dataset``: plan shards, render them on Dask workers, write the index.

The client plans each shard (:mod:`vhand_live.dataset.plan`) and hands it to a worker, which
renders and seals it (:mod:`vhand_live.dataset.shard`); at most two shards per worker are in
flight, so a million-frame spec never sits in memory. Finished shards are verified and
skipped, so a re-run after a crash (of a worker, the client or the machine) renders only what
is missing. ``index.json`` is rewritten atomically after every shard and holds no times or
host names: the same spec and seed give the same bytes.

Without ``scheduler`` an embedded :class:`distributed.LocalCluster` runs one single-threaded
worker process per core (each owning one EGL renderer), bound to loopback, and each worker's CPU
rasteriser (Mesa llvmpipe) uses the worker's share of the cores (:func:`worker_environment`).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from vhand_live.dataset import variety
from vhand_live.dataset.plan import SHARD_NAME_FORMAT, plan_shard
from vhand_live.dataset.poses import FeasibleSampler, PoseLibrary
from vhand_live.dataset.shard import render_shard, shard_entry, verify_shard
from vhand_live.dataset.spec import DatasetSpec
from vhand_live.errors import ConfigError, RecordingError, VHandError
from vhand_live.render import RASTER_THREADS_ENV

log = logging.getLogger(__name__)

INDEX_SCHEMA: Final = "vhand.dataset/1"
INDEX_NAME: Final = "index.json"
MARKER: Final = ".vhand-dataset"
ProgressCallback = Callable[[int, int], None]
"""``progress(frames_done, frames_total)``, after each finished (or skipped) shard."""


class DatasetError(VHandError, RuntimeError):
    """A dataset run could not finish (a shard failed on every attempt)."""


@dataclass(frozen=True)
class DatasetResult:
    folder: Path
    shards: int
    rendered: int
    skipped: int
    frames: int


def _prepare(out: Path, spec: DatasetSpec) -> None:
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise ConfigError(f"--out {str(out)!r} holds other files; choose a new or empty folder")
    out.mkdir(parents=True, exist_ok=True)
    marker = out / MARKER
    digest = spec.digest()
    if marker.is_file():
        earlier = marker.read_text(encoding="utf-8").strip()
        if earlier and earlier != digest:
            raise ConfigError(
                f"{str(out)!r} holds a dataset of another spec (sha256 {earlier[:12]}...); "
                "choose a new folder"
            )
    marker.write_text(digest + "\n", encoding="utf-8")


def _write_index(out: Path, spec: DatasetSpec, entries: dict[int, dict[str, Any]]) -> None:
    shards = [entries[k] for k in sorted(entries)]
    index = {
        "schema": INDEX_SCHEMA,
        "status": "complete" if len(shards) == spec.shard_count else "incomplete",
        "spec_sha256": spec.digest(),
        "spec": spec.to_dict(),
        "frames": spec.frames,
        "frames_done": sum(e["frames"] for e in shards),
        "shard_count": spec.shard_count,
        "cameras": list(spec.cameras),
        "size": list(spec.size),
        "shards": shards,
    }
    tmp = out / f".{INDEX_NAME}.tmp"
    tmp.write_text(json.dumps(index, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, out / INDEX_NAME)


def worker_environment(workers: int, cores: int) -> dict[str, str]:
    """The environment of each of ``workers`` embedded workers on ``cores`` cores: a CPU
    rasteriser with as many raster threads as the worker's share of the cores, or none (it
    rasterises on the worker's own thread) where each worker has one core or less.

    llvmpipe starts one raster thread per core by default, beside the worker's own thread, so
    that one worker alone keeps ~1.2 cores busy; with a worker on every core those threads only
    queue behind the other workers' (two workers on two cores: 14.0 images/s with them, 16.0
    without; README, dataset throughput). While raster threads draw, the worker's own thread
    waits for them, so a share of N cores gets N of them. An ``LP_NUM_THREADS`` already set in
    this process's environment is the user's choice and is kept (one set through Dask's
    ``distributed.nanny.environ`` config is overridden: set it in the environment).
    """
    if RASTER_THREADS_ENV in os.environ:
        return {RASTER_THREADS_ENV: os.environ[RASTER_THREADS_ENV]}
    share = max(1, cores) // max(1, workers)
    return {RASTER_THREADS_ENV: str(share if share > 1 else 0)}


def usable_cores() -> int:
    """The cores this process may run on (its affinity, e.g. a container's or a batch job's
    CPU set), not every core of the machine."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


def local_cluster(workers: int | None = None, raster_threads: int | None = None) -> Any:
    """The embedded cluster: ``workers`` (default: one per usable core) single-threaded
    worker processes on loopback, each with :func:`worker_environment`, or with
    ``raster_threads`` raster threads when given (a benchmark's comparison)."""
    from distributed import LocalCluster

    cores = usable_cores()
    n = workers or cores
    env = worker_environment(n, cores)
    if raster_threads is not None:
        env = {RASTER_THREADS_ENV: str(int(raster_threads))}
    return LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",  # its HTTP server always runs: a free loopback port
        env=env,
    )


def _client(scheduler: str | None, workers: int | None) -> tuple[Any, Any]:
    from distributed import Client

    if scheduler:
        try:
            return Client(scheduler, timeout=30), None
        except OSError as exc:
            raise ConfigError(f"--scheduler {scheduler!r}: cannot connect: {exc}") from None
    cluster = local_cluster(workers)
    return Client(cluster), cluster


def build_dataset(
    spec: DatasetSpec,
    out_dir: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: ProgressCallback | None = None,
    full_verify: bool = False,
    retries: int = 2,
) -> DatasetResult:
    """Render every unfinished shard of ``spec`` into ``out_dir`` (see the module docstring)."""
    out = Path(out_dir).expanduser().resolve()
    if workers is not None and not 1 <= workers <= 1024:
        raise ConfigError(f"--workers must be in 1..1024, got {workers}")
    library = PoseLibrary.load(
        spec.poses, str(spec.path(spec.poses.database)) if spec.poses.database else None
    )
    sampler = FeasibleSampler()
    image_dir = spec.path(spec.background.images) if spec.background.images else None
    images = variety.image_files(spec.background, image_dir)
    _prepare(out, spec)
    digest = spec.digest()
    entries: dict[int, dict[str, Any]] = {}
    pending: list[int] = []
    for k in range(spec.shard_count):
        folder = out / SHARD_NAME_FORMAT.format(k)
        if verify_shard(folder, digest, spec.shard_frames(k), full=full_verify):
            entries[k] = shard_entry(folder, plan_shard(spec, k, library, sampler, images))
        else:
            pending.append(k)
    done_frames = sum(e["frames"] for e in entries.values())
    if progress is not None:
        progress(done_frames, spec.frames)
    _write_index(out, spec, entries)
    if not pending:
        return DatasetResult(out, spec.shard_count, 0, len(entries), spec.frames)
    from distributed import as_completed

    client, cluster = _client(scheduler, workers)
    skipped = len(entries)
    try:
        queue = list(pending)

        def submit(k: int) -> Any:
            plan = plan_shard(spec, k, library, sampler, images)
            return client.submit(
                render_shard,
                spec,
                plan,
                str(out),
                key=f"vhand-shard-{digest[:12]}-{k:05d}",
                pure=False,
                retries=retries,
            )

        running = as_completed()
        in_flight = 0

        def top_up() -> None:
            # two shards per worker: one rendering, one queued behind it; re-read each time,
            # since a cluster may grow (dask-jobqueue, Kubernetes) or lose workers meanwhile
            # (the count alone: without n_workers=0 every call ships every worker's record)
            nonlocal in_flight
            workers_now = int(client.scheduler_info(n_workers=0).get("n_workers", 0)) or 1
            while queue and in_flight < 2 * workers_now:
                running.add(submit(queue.pop(0)))
                in_flight += 1

        top_up()
        failures: list[str] = []
        for future in running:
            in_flight -= 1
            try:
                entry = future.result()
            except Exception as exc:  # a shard failed on every attempt: keep the others going
                failures.append(f"{future.key}: {exc}")
                log.error("dataset shard %s failed: %s", future.key, exc)
            else:
                entries[int(entry["index"])] = entry
                done_frames += int(entry["frames"])
                _write_index(out, spec, entries)
                if progress is not None:
                    progress(done_frames, spec.frames)
            top_up()
        if failures:
            raise DatasetError(
                f"{len(failures)} shard(s) failed (re-run to retry them): {failures[0]}"
            )
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return DatasetResult(out, spec.shard_count, len(pending), skipped, spec.frames)


def validate_dataset(folder: str | Path, *, full: bool = False) -> dict[str, Any]:
    """Check a dataset folder: its index is complete and every shard it lists is sealed and
    intact (with ``full``, every file's sha256 and every image decoded). Returns the index."""
    from vhand_live.recorder.manifest import validate_recording

    root = Path(folder)
    try:
        index = json.loads((root / INDEX_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise RecordingError(f"{root}: no readable {INDEX_NAME}: {exc}") from None
    if index.get("schema") != INDEX_SCHEMA:
        raise RecordingError(f"{root}: {INDEX_NAME} schema is {index.get('schema')!r}")
    problems = []
    if index.get("status") != "complete":
        problems.append(f"status is {index.get('status')!r}")
    for entry in index.get("shards", []):
        shard = root / entry["name"]
        if not verify_shard(shard, index["spec_sha256"], entry["frames"], full=full):
            problems.append(f"{entry['name']} is not intact")
            continue
        validate_recording(shard, decode=full)
    if problems:
        raise RecordingError(f"dataset {root} is not valid: " + "; ".join(problems[:5]))
    return dict(index)
