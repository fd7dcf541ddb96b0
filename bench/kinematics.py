"""Forward-kinematics speed: time per single pose (N = 1) and poses/s batched (N = 100,000).

Prints one JSON object. Targets on a 2-core machine: <= 30 us per single pose,
>= 1,000,000 poses/s batched.
"""

from __future__ import annotations

import json
import time

import numpy as np

from vhand_live.model import HandPose, kinematics_for


def main() -> None:
    kin = kinematics_for()
    rng = np.random.default_rng(0)
    single = HandPose.from_angles(rng.uniform(-20, 90, 24))
    kin.keypoints(single)
    samples = []
    for _ in range(20000):
        t0 = time.perf_counter_ns()
        kin.keypoints(single)
        samples.append(time.perf_counter_ns() - t0)
    us = np.array(samples) / 1000.0
    n = 100_000
    batch = HandPose(
        rng.uniform(-20, 90, (n, 24)), rng.normal(size=(n, 3)), rng.normal(size=(n, 4))
    )
    kin.frames(batch)
    rates = []
    for _ in range(10):
        t0 = time.perf_counter()
        kin.frames(batch)
        rates.append(n / (time.perf_counter() - t0))
    print(
        json.dumps(
            {
                "bench": "kinematics",
                "single_pose_us": {
                    "median": round(float(np.median(us)), 2),
                    "p99": round(float(np.percentile(us, 99)), 2),
                    "target_max": 30,
                },
                "batched_poses_per_s": {
                    "median": round(float(np.median(rates))),
                    "p99_low": round(float(np.percentile(rates, 1))),
                    "target_min": 1_000_000,
                    "n": n,
                },
            }
        )
    )


if __name__ == "__main__":
    main()
