"""Device layer speed: parse throughput per format, and glove-write -> parsed-sample latency.

Throughput: frames/s through framer + decoder (pure code, no I/O), per wire format (the
CyberGlove III 16-bit USB stream included).
Latency: a simulated glove writes at 1,000 lines/s into a real pty; the driver's reader thread
parses each line; latency = callback time - the simulator's write time (same clock). For
LucidGloves this includes the lock-step reply the firmware waits for. Prints one JSON object.
Numbers are noisy on a shared 2-core machine.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from vhand_live.devices import GloveSample, fivedt, open_device
from vhand_live.devices import cyberglove as cg
from vhand_live.devices import lucidgloves as lg
from vhand_live.devices.calibration import Calibration
from vhand_live.devices.framing import FixedPacketFramer, Framer, LineFramer
from vhand_live.devices.sim import SimulatedGlove
from vhand_live.devices.sim.protocols import CyberGloveSim, FiveDTSim, LucidGlovesSim


def _frames(encode: Callable[[np.ndarray], bytes], n: int) -> bytes:
    rng = np.random.default_rng(0)
    poses = rng.uniform(0, 60, (64, 24))
    return b"".join(encode(poses[i % 64]) for i in range(n))


def _throughput(make_framer: Callable[[], Framer], decode: Callable[[bytes], object],
                stream: bytes, n: int, flush: bool = False) -> float:  # fmt: skip
    rates = []
    chunk = 4096
    for _ in range(3):
        framer = make_framer()
        t0 = time.perf_counter()
        count = 0
        for i in range(0, len(stream), chunk):
            for frame in framer.feed(stream[i : i + chunk], 0.0):
                decode(frame.data)
                count += 1
        for frame in framer.flush() if flush else []:  # a last frame held for its tail
            decode(frame.data)
            count += 1
        rates.append(count / (time.perf_counter() - t0))
        assert count == n, (count, n)
    return float(np.median(rates))


def throughput() -> dict[str, float]:
    n = 20_000
    lucid = LucidGlovesSim()
    cyber = CyberGloveSim()
    cyber16 = CyberGloveSim(mode="stream16")
    g5 = FiveDTSim(variant="glove5")
    g16 = FiveDTSim(variant="glove16")
    out = {
        "lucidgloves_alpha": _throughput(
            lambda: LineFramer(lg.MAX_LINE_BYTES), lg.parse_line, _frames(lucid.encode, n), n
        ),
        "cyberglove_22": _throughput(
            lambda: cg.make_framer(22), lambda b: cg.parse_frame(b, 22), _frames(cyber.encode, n), n
        ),
        "cyberglove_iii_usb16": _throughput(
            cg.make_stream16_framer,
            cg.parse_stream16_frame,
            _frames(cyber16.encode, n),
            n,
            flush=True,
        ),
        "5dt_glove5": _throughput(
            lambda: FixedPacketFramer(b"\x80", 9, lambda p: fivedt._sum_ok(p, 0)),
            fivedt.parse_glove5,
            _frames(g5.encode, n),
            n,
        ),
        "5dt_glove16": _throughput(
            lambda: FixedPacketFramer(b"<D", 36, lambda p: fivedt._sum_ok(p, 1)),
            lambda b: fivedt.parse_words(b, "glove16"),
            _frames(g16.encode, n),
            n,
        ),
    }
    cal = Calibration.default_for("lucidgloves")
    raw = np.random.default_rng(1).uniform(0, 4095, len(lg.CHANNEL_NAMES))
    t0 = time.perf_counter()
    for _ in range(20_000):
        cal.to_angles(raw)
    out["lucidgloves_calibration_per_s"] = 20_000 / (time.perf_counter() - t0)
    return {k: round(v) for k, v in out.items()}


def latency(driver: str, rate_hz: float, seconds: float, **options: Any) -> dict[str, float]:
    received: list[tuple[float, float]] = []  # (callback time, sample first-byte time)

    def on_sample(s: GloveSample) -> None:
        received.append((time.time(), s.t_s))

    sim = SimulatedGlove(driver, rate_hz=rate_hz, **options).start()
    dev = open_device(driver, sim.port_path, **options)
    try:
        dev.start(on_sample=on_sample)
        dev.wait_state("connected", 5.0)
        time.sleep(0.3)  # let the stream settle (first line after connect)
        received.clear()
        sent0 = sim.samples_sent
        time.sleep(seconds)
        sent = sim.samples_sent - sent0
        recv = np.array(received)
        writes = np.array(sim.write_times_s)
    finally:
        dev.stop()
        sim.stop()
    # Each sample belongs to the last write at or before its first byte arrived.
    idx = np.searchsorted(writes, recv[:, 1], side="right") - 1
    valid = idx >= 0
    lat_ms = (recv[valid, 0] - writes[idx[valid]]) * 1000.0
    return {
        "rate_hz_asked": rate_hz,
        "lines_per_s": round(sent / seconds, 1),
        "median_ms": round(float(np.median(lat_ms)), 3),
        "p99_ms": round(float(np.percentile(lat_ms, 99)), 3),
        "samples": len(lat_ms),
        "bad_frames": dev.counters["bad_frames"],
    }


def main() -> None:
    result = {
        "bench": "devices",
        "parse_frames_per_s": throughput(),
        "latency_write_to_sample": {
            "lucidgloves_lockstep_1000hz": latency("lucidgloves", 1000, 3.0),
            "cyberglove_stream_1000hz": latency("cyberglove", 1000, 3.0),
            "cyberglove_iii_usb16_1000hz": latency("cyberglove", 1000, 3.0, mode="stream16"),
        },
        "target": {"latency_median_ms_max": 1.0},
        "note": "shared 2-core machine: numbers are noisy",
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
