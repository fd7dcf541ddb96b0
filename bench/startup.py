"""Time to first pose: ``vhand serve`` started -> its first pose received by a subscriber.

What a user waits for after typing ``vhand serve`` (or ``make demo``): the interpreter, the
imports, the numba kernels (loaded from the cache, or compiled when it is empty), the sockets,
the simulated glove behind its pty, and the first sample through the pipeline. The daemon runs
as users run it (``--headless``: the twin process starts too, and competes for the cores).

Three measurements in the same run, each from ``Popen`` to the event:

- floor: ``python -c pass`` to its exit (the interpreter's own start-up on this machine today);
- warm: ``vhand serve`` with the numba cache it normally uses (``vhand warmup`` filled it; one
  unmeasured start fills it first if not);
- cold: ``vhand serve`` with ``NUMBA_CACHE_DIR`` pointing at a fresh empty folder (the first run
  after an install without ``make setup``'s warm-up: every kernel is compiled).

Prints one JSON object: median and p99 of each, and the ratios to the floor. Target: warm median
<= 2 s. ``--warm-runs`` (default 5) and ``--cold-runs`` (default 1: a cold start compiles for
tens of seconds; 0 skips it).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np
import zmq

TARGET_WARM_S = 2.0
FIRST_POSE_TIMEOUT_S = 600.0


def free_endpoint() -> str:
    with contextlib.closing(socket.socket()) as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp://127.0.0.1:{s.getsockname()[1]}"


def python_startup_s() -> float:
    started = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    return time.perf_counter() - started


def first_pose_s(ctx: zmq.Context, env: dict[str, str], workdir: str) -> float:
    """Seconds from starting ``vhand serve`` to receiving its first pose; stops it after."""
    pub, control, observe = free_endpoint(), free_endpoint(), free_endpoint()
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.setsockopt(zmq.SUBSCRIBE, b"pose")
    sub.connect(pub)  # connected before the daemon binds: no pose is missed
    cmd = [sys.executable, "-m", "vhand_live.cli", "serve", "--headless"]
    cmd += ["--source", "sim:lucidgloves", "--pub", pub, "--control", control]
    cmd += ["--observe", observe]
    started = time.perf_counter()
    proc = subprocess.Popen(
        cmd,
        env=env,
        cwd=workdir,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = started + FIRST_POSE_TIMEOUT_S
        while not sub.poll(50):
            if proc.poll() is not None:
                err = proc.stderr.read() if proc.stderr else ""
                raise RuntimeError(f"vhand serve exited {proc.returncode}: {err}")
            if time.perf_counter() > deadline:
                raise RuntimeError(f"no pose within {FIRST_POSE_TIMEOUT_S:g} s")
        took = time.perf_counter() - started
        sub.recv_multipart()
    finally:
        sub.close(linger=0)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    return took


def summary(values: list[float]) -> dict[str, Any]:
    arr = np.asarray(values)
    return {
        "runs": len(values),
        "median_s": round(float(np.median(arr)), 3),
        "p99_s": round(float(np.percentile(arr, 99)), 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warm-runs", type=int, default=5)
    parser.add_argument("--cold-runs", type=int, default=1)
    args = parser.parse_args()
    ctx = zmq.Context()
    with tempfile.TemporaryDirectory(prefix="vhand-startup-") as tmp:
        env = dict(os.environ, VHAND_DB=os.path.join(tmp, "vhand.sqlite"))
        for name in ("DISPLAY", "WAYLAND_DISPLAY"):
            env.pop(name, None)
        first_pose_s(ctx, env, tmp)  # fills the usual cache if it is empty; not measured
        floor, warm, cold = [], [], []
        for _ in range(args.warm_runs):
            floor.append(python_startup_s())
            warm.append(first_pose_s(ctx, env, tmp))
        for i in range(args.cold_runs):
            cold_env = dict(env, NUMBA_CACHE_DIR=os.path.join(tmp, f"numba-cold-{i}"))
            cold.append(first_pose_s(ctx, cold_env, tmp))
    ctx.term()
    floor_median = float(np.median(floor))
    out: dict[str, Any] = {
        "bench": "startup",
        "what": "vhand serve --headless --source sim:lucidgloves: Popen -> first pose received",
        "machine": {"cpus": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2)},
        "floor_python_c_pass": summary(floor),
        "warm": summary(warm),
        "warm_ratio_to_floor": round(float(np.median(warm)) / floor_median, 1),
        "warm_minus_floor_s": round(float(np.median(warm)) - floor_median, 3),
        "target_warm_median_s": TARGET_WARM_S,
        "warm_meets_target": bool(np.median(warm) <= TARGET_WARM_S),
    }
    if cold:
        out["cold"] = summary(cold)
        out["cold_ratio_to_floor"] = round(float(np.median(cold)) / floor_median, 1)
        out["cold_ratio_to_warm"] = round(float(np.median(cold)) / float(np.median(warm)), 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
