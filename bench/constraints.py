"""Constraint projection speed: time per single pose and poses/s batched.

Prints one JSON object. Targets on a 2-core machine: ``project`` <= 50 us per single pose,
>= 1,000,000 poses/s batched. Two input distributions, both with the streaming and the
interactive defaults:

- ``stream``: feasible poses plus 3 deg Gaussian jitter per DOF (what a glove or vision stream
  sends: mostly inside the constraints, a few DOFs just outside);
- ``uniform``: every DOF uniform over its limits widened by 20 deg (the worst case: nearly every
  pose violates several constraints, most MCP blocks need the subrange search).
"""

from __future__ import annotations

import json
import time

import numpy as np

from vhand_live.constraints import ConstraintConfig, ConstraintEngine
from vhand_live.model import HandPose

N_BATCH = 200_000
N_SINGLE = 5_000


def distributions(engine: ConstraintEngine, rng: np.random.Generator) -> dict[str, np.ndarray]:
    lim = engine.limits_deg
    uniform = rng.uniform(lim[:, 0] - 20.0, lim[:, 1] + 20.0, (N_BATCH, 24))
    feasible = engine.project_angles(rng.uniform(lim[:, 0], lim[:, 1], (N_BATCH, 24)))
    stream = feasible + rng.normal(scale=3.0, size=feasible.shape)
    return {"stream": stream, "uniform": uniform}


def single_pose_us(engine: ConstraintEngine, angles: np.ndarray) -> dict[str, float]:
    poses = [HandPose.from_angles(a) for a in angles[:N_SINGLE]]
    engine.project(poses[0])
    samples = np.empty(len(poses))
    for i, pose in enumerate(poses):
        t0 = time.perf_counter_ns()
        engine.project(pose)
        samples[i] = time.perf_counter_ns() - t0
    us = samples / 1000.0
    return {
        "median": round(float(np.median(us)), 2),
        "p99": round(float(np.percentile(us, 99)), 2),
        "target_max": 50,
    }


def batched_rate(engine: ConstraintEngine, angles: np.ndarray) -> dict[str, float]:
    engine.project_angles(angles[:1000])
    rates = []
    for _ in range(7):
        t0 = time.perf_counter()
        engine.project_angles(angles)
        rates.append(len(angles) / (time.perf_counter() - t0))
    return {
        "median": round(float(np.median(rates))),
        "p99_low": round(float(np.percentile(rates, 1))),
        "target_min": 1_000_000,
        "n": len(angles),
    }


def main() -> None:
    rng = np.random.default_rng(0)
    out: dict[str, object] = {"bench": "constraints"}
    for name, config in (
        ("streaming", ConstraintConfig.streaming()),
        ("interactive", ConstraintConfig.interactive()),
    ):
        engine = ConstraintEngine(config)
        data = distributions(engine, rng)
        out[name] = {
            "project_single_pose_us": {k: single_pose_us(engine, v) for k, v in data.items()},
            "project_batched_poses_per_s": {k: batched_rate(engine, v) for k, v in data.items()},
        }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
