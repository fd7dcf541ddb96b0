"""Per-sample cost of packing one ``vhand.pose/1`` payload on the daemon's publish path.

Three encoders of the same random poses, interleaved in one run so a drift of the machine hits
all of them alike:

- ``fast``: :class:`vhand_live.wire.PosePayloadEncoder`, what the daemon publishes with (the
  pre-built template, no per-sample dict);
- ``reference``: :func:`vhand_live.wire.pose_payload`, the definition of the bytes (a dict
  built and packed per sample);
- ``floor``: ``msgpack.packb`` of a preallocated flat list of the message's 94 float64 values
  and five scalars: the least any msgpack encoder of these numbers can cost from Python.

``--baseline REF`` also times the publish encoder of git revision ``REF`` (its
``wire/pose_encoder.py``, or ``daemon/payload.py`` where it lived before), interleaved with the
others, checked to pack the same bytes, and reports ``speedup_vs_baseline``.

Prints one JSON object: median and p99 per sample (us) of each, and the ratios fast / floor and
reference / fast. Each timed call packs one message (``perf_counter_ns`` around it), so the
figures are per sample as the daemon sees them, not amortised over a batch.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from types import ModuleType
from typing import Any

import msgpack
import numpy as np
from baseline_module import module_at

from vhand_live import wire
from vhand_live.model.dofs import DOF_NAMES

SAMPLES = 20_000
POSES = 256
ENCODER_PATHS = ("vhand_live/wire/pose_encoder.py", "vhand_live/daemon/payload.py")


def encoder_at(ref: str) -> ModuleType:
    """The publish encoder's module as it was at git revision ``ref``, from a temp dir."""
    return module_at(ref, ENCODER_PATHS, "baseline_encoder")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", metavar="REF", help="also time the encoder of this git rev")
    cli = parser.parse_args()
    rng = np.random.default_rng(7)
    angles = rng.uniform(-30.0, 90.0, (POSES, 24))
    positions = rng.uniform(-0.5, 0.5, (POSES, 3))
    quaternions = rng.normal(size=(POSES, 4))
    quaternions /= np.linalg.norm(quaternions, axis=1, keepdims=True)
    keypoints = rng.uniform(-0.3, 0.3, (POSES, 21, 3))
    corrections = [
        {DOF_NAMES[j]: float(rng.uniform(-5, 5)) for j in rng.choice(24, int(n), replace=False)}
        for n in rng.integers(0, 4, POSES)
    ]
    flat = [0.0] * 99
    # the arguments of sample i, as the daemon passes them (published: now)
    samples: list[tuple[tuple[np.ndarray, ...], dict[str, Any]]] = [
        (
            (angles[i], positions[i], quaternions[i], keypoints[i]),
            {
                "hand": "right",
                "seq": i,
                "stamp": 1.0e9 + i,
                "source": "lucidgloves",
                "corrections_deg": corrections[i],
            },
        )
        for i in range(POSES)
    ]

    def through(encoder: Any) -> Callable[[int], bytes]:
        def encode(i: int) -> bytes:
            arrays, fields = samples[i]
            return encoder.encode(*arrays, **fields)

        return encode

    def reference(i: int) -> bytes:
        (a, p, q, k), fields = samples[i]
        return wire.pose_payload(a, p, q, keypoints_m=k, **fields)

    def floor(i: int) -> bytes:
        return msgpack.packb(flat, use_bin_type=True)

    encoders: dict[str, Callable[[int], bytes]] = {
        "fast": through(wire.PosePayloadEncoder()),
        "reference": reference,
        "floor": floor,
    }
    if cli.baseline:
        encoders["baseline"] = through(encoder_at(cli.baseline).PosePayloadEncoder())
    for i in range(POSES):  # warm-up, and the check that all pack the same message
        want = msgpack.unpackb(reference(i))
        want.pop("published")
        for name, encode in encoders.items():
            if name != "floor":
                got = msgpack.unpackb(encode(i))
                assert got.pop("published") >= 0 and got == want, name
    times = {name: np.empty(SAMPLES) for name in encoders}
    clock = time.perf_counter_ns
    for k in range(SAMPLES):
        i = k % POSES
        for name, encode in encoders.items():
            t0 = clock()
            encode(i)
            times[name][k] = clock() - t0
    out: dict[str, object] = {"samples": SAMPLES}
    for name, ns in times.items():
        us = ns / 1000.0
        out[name] = {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99))}
    med = {name: float(np.median(ns)) for name, ns in times.items()}
    out["ratio_fast_to_floor"] = med["fast"] / med["floor"]
    out["ratio_reference_to_fast"] = med["reference"] / med["fast"]
    if cli.baseline:
        out["baseline_ref"] = cli.baseline
        out["speedup_vs_baseline"] = med["baseline"] / med["fast"]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
