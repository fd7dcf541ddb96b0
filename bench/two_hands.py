"""Two gloves through one daemon: per-hand latency, and its ratio to one glove in the same run.

As ``bench/pipeline.py`` (whose harness this reuses): simulated LucidGloves gloves behind real
pseudo-terminals, ``vhand serve --source right=none --source left=none`` in another process with
the live twin rendering offscreen, the subscriber here. First one glove (right) at 500
samples/s, then two (right and left) at 500 samples/s each.

Each simulated glove runs in a process of its own (``pipeline.GloveProcess``), as two gloves are
two pieces of hardware: in this process, beside the subscriber, two glove threads shared one
interpreter lock and fell behind their schedule. The gloves run free (LucidGloves firmware with
force feedback off: a line per loop without waiting for the host's answer; the daemon's driver
then sends none, ``reply = false``). In the firmware's default lock-step a glove sends its next
line only once the host answered the last (glove_protocols.md section 1, pacing), so its rate is
the round trip's, not 500/s (on the loaded two-core machine ~140 lines/s per glove). Each
glove's achieved rate in the measured window is printed (``achieved_rate_hz``), so a machine too
busy to write 500 lines/s shows as such instead of passing for it.

Latency: every line a glove wrote in the window is matched to the pose published for it, its
own line (``pipeline.line_latencies``, which says how); lines the pty dropped because the daemon
did not read them in time (``dropped_writes``) get no pose.

The floor, measured in the same run: one free-running glove on the same kind of pty read by a
bare pyserial reader that forwards each line over PUB -> SUB (``pipeline.measure_floor``).

Prints one JSON object: per hand, median and p99 latency with two gloves; the one-glove figures;
the ratio two-glove / one-glove (median and p99) per hand; the floor and each figure's ratio to
it; lines written, published and lost and the achieved rates per hand; hands messages received.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import zmq

sys.path.insert(0, str(Path(__file__).parent))
import pipeline as harness

from vhand_live import wire
from vhand_live.client import ControlClient

RATE_HZ = 500
WARMUP_S = 2.0
MEASURE_S = 4.0


def measure(
    hands: tuple[str, ...], control: ControlClient, sub: zmq.Socket[bytes]
) -> dict[str, Any]:
    """Gloves on ``hands`` at RATE_HZ each: latency per hand (the other hand's source none)."""
    gloves = {hand: harness.GloveProcess(RATE_HZ) for hand in hands}
    writes: dict[str, np.ndarray] = {}
    dropped: dict[str, int] = {}
    try:
        for hand in ("right", "left"):
            source = f"lucidgloves:{gloves[hand].port_path}" if hand in gloves else "none"
            reply = control.request("set_source", source=source, hand=hand)
            if not reply["ok"]:
                raise harness.BenchFailed(f"the daemon refused {source}: {reply.get('error')}")
        harness.LIMIT.phase(f"measuring {' and '.join(hands)}")
        harness.drain(sub, WARMUP_S)
        raw: list[tuple[float, list[bytes]]] = []
        t0 = time.time()
        t_end = time.monotonic() + MEASURE_S
        while time.monotonic() < t_end:
            if sub.poll(50):
                raw.append((time.time(), sub.recv_multipart()))
        t1 = time.time()
        # the last lines are still in flight: collect them too
        tail = time.monotonic() + 0.5
        while time.monotonic() < tail:
            if sub.poll(10):
                raw.append((time.time(), sub.recv_multipart()))
    finally:
        for hand, glove in gloves.items():
            writes[hand], dropped[hand] = glove.stop()
        for hand in gloves:
            control.request("set_source", source="none", hand=hand)
    out: dict[str, Any] = {
        "hands_messages": sum(1 for _, f in raw if f[0] == wire.HANDS_TOPIC),
    }
    for hand in hands:
        topic = wire.HAND_POSE_TOPICS[hand]  # type: ignore[index]
        decoded = [(t, wire.decode_pose(f)) for t, f in raw if f[0] == topic]
        recv = np.array([(t, m.stamp, m.seq) for t, m in decoded])
        result = harness.line_latencies(
            recv[:, 0], recv[:, 1], recv[:, 2].astype(np.int64), writes[hand], t0, t1
        )
        result["dropped_writes"] = dropped[hand]
        out[hand] = result
    return out


def ratio(a: float, b: float) -> float:
    return round(a / b, 2) if b else float("nan")


def main() -> None:
    sources = ["right=none", "left=none"]
    topics = [wire.POSE_TOPIC, wire.HANDS_TOPIC]
    # three measurements (one glove, two, the floor) after the daemon's start
    harness.LIMIT.arm(harness.SERVE_START_S + 3 * harness.PER_RATE_S)
    with tempfile.TemporaryDirectory(prefix="vhand-bench-") as tmp:
        config = harness.write_config(tmp)
        with harness.running_serve(sources, topics, config) as (proc, ctx, sub, control):
            one = measure(("right",), control, sub)
            two = measure(("right", "left"), control, sub)
            floor = harness.measure_floor(RATE_HZ, ctx)
            harness.LIMIT.phase("stopping vhand serve")
            control.request("shutdown")
            proc.wait(timeout=30)
    harness.LIMIT.disarm()
    one_lat, floor_lat = one["right"]["latency_ms"], floor["latency_ms"]
    per_hand = {
        hand: {
            **two[hand],
            "median_ratio_to_one_glove": ratio(
                two[hand]["latency_ms"]["median"], one_lat["median"]
            ),
            "p99_ratio_to_one_glove": ratio(two[hand]["latency_ms"]["p99"], one_lat["p99"]),
            "p99_ratio_to_floor": ratio(two[hand]["latency_ms"]["p99"], floor_lat["p99"]),
        }
        for hand in ("right", "left")
    }
    print(
        json.dumps(
            {
                "bench": "two_hands",
                "rate_hz_per_glove": RATE_HZ,
                "path": "two sim gloves (a process each) -> two ptys -> lucidgloves driver per "
                "hand -> calibration -> smoothing -> constraints -> PUB pose/<hand> + hands -> "
                "SUB in another process; twin rendering",
                "gloves": "free-running (no lock-step: firmware force feedback off, driver "
                "reply = false)",
                "two_gloves": per_hand,
                "one_glove": {
                    **one["right"],
                    "p99_ratio_to_floor": ratio(one_lat["p99"], floor_lat["p99"]),
                },
                "hands_messages": {
                    "one_glove": one["hands_messages"],
                    "two_gloves": two["hands_messages"],
                },
                "floor": {
                    **floor,
                    "what": "one glove -> pty -> bare pyserial reader -> PUB -> SUB (each "
                    "message matched to its own line)",
                },
                "load_average_1min": round(os.getloadavg()[0], 2),
                "note": "the machine is shared; numbers taken while other work runs are noisy; "
                "sent counts every line a glove wrote, also those the pty dropped",
            }
        )
    )


if __name__ == "__main__":
    try:
        main()
    except harness.BenchFailed as exc:
        sys.exit(f"two_hands: FAILED: {exc}")
