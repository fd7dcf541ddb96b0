"""Gesture database speed on a real SQLite file (WAL, synchronous=FULL) in a temporary folder.

Prints one JSON object:
- gesture save (one transaction each, fsync'd) and get, per call (median, p99);
- animation get (12 keyframes by reference) per call;
- playback: the 0.8 s ASL J sampled at 20 fps with constraint projection, per call, and a
  player's single pose_at (the daemon's per-frame cost);
- take reduction: a 60 s, 60 Hz capture of smooth motion (3600 frames), time and kept ratio.
"""

from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from vhand_live.db import GestureDB, reduce_keyframes
from vhand_live.model import NUM_DOFS, HandPose


def timed(fn: Callable[[int], object], n: int) -> dict[str, float]:
    fn(-1)  # warm-up (compiles, fills caches); -1 keeps it off the measured names
    samples = []
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn(i)
        samples.append(time.perf_counter_ns() - t0)
    us = np.array(samples) / 1000.0
    return {
        "median_us": round(float(np.median(us)), 1),
        "p99_us": round(float(np.percentile(us, 99)), 1),
    }


def main() -> None:
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp, GestureDB.open(Path(tmp) / "bench.sqlite") as db:
        pose = HandPose.from_angles(rng.uniform(0, 60, NUM_DOFS))
        save = timed(lambda i: db.save_gesture("bench", f"g{i}", pose), 300)
        get = timed(lambda i: db.get_gesture(f"bench/g{i % 300}"), 1000)
        db.save_animation("bench", "a", [(0.1 * k, f"bench/g{k}") for k in range(12)])
        get_anim = timed(lambda i: db.get_animation("bench/a"), 300)
        j = db.get_animation("asl-letters/J")
        sample = timed(lambda i: j.sample(20.0), 300)
        player = j.player()
        pose_at = timed(lambda i: player.pose_at(0.001 * (i % 800)), 2000)

    t = np.arange(0, 60, 1 / 60)
    freqs = rng.uniform(0.1, 1.5, NUM_DOFS)
    angles = 30 + 25 * np.sin(2 * np.pi * freqs * t[:, None] + rng.uniform(0, 6, NUM_DOFS))
    take = HandPose.from_angles(angles)
    reduce_keyframes(t[:100], take[0:100])
    t0 = time.perf_counter()
    keep = reduce_keyframes(t, take, tolerance_deg=1.0)
    reduce_s = time.perf_counter() - t0
    print(
        json.dumps(
            {
                "bench": "db",
                "gesture_save": save,
                "gesture_get": get,
                "animation_get_12_keyframes": get_anim,
                "playback_sample_J_20fps_projected": sample,
                "player_pose_at": pose_at,
                "take_reduction_3600_frames": {
                    "seconds": round(reduce_s, 3),
                    "kept_fraction": round(len(keep) / len(t), 3),
                    "tolerance_deg": 1.0,
                },
            }
        )
    )


if __name__ == "__main__":
    main()
