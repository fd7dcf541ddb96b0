"""Daemon latency: the byte written by a simulated glove -> the pose received by a subscriber.

Three processes, as in use: this one runs the simulated LucidGloves glove behind a real
pseudo-terminal and the subscriber; ``vhand serve`` reads the pty with the real serial driver
(calibration -> smoothing -> constraints -> PUB) and renders the live twin offscreen in its own
process at the same time. For each rate (100 and 1,000 samples/s) the glove streams for a few
seconds; every received pose is matched to its own line of the glove (:func:`line_latencies`),
which gives the latency from the write to the receive.

The glove runs in a process of its own (:class:`GloveProcess`, which ``bench/two_hands.py``
uses too) and free: LucidGloves firmware with force feedback off sends a line per loop without
waiting for the host's answer, and the daemon's driver then sends none (``reply = false``). In
the firmware's default lock-step the next line waits for the answer to the last
(glove_protocols.md section 1, pacing), so the rate is the round trip's: "1,000 samples/s" ran
at ~190 lines/s. Each run prints the achieved rate (``achieved_rate_hz``), so a machine too busy
to write 1,000 lines/s shows as such instead of passing for it.

The floor, measured in the same run with the same kind of glove and pty: a bare reader process
(pyserial, as the driver) that forwards each line over the same PUB -> SUB with its first-byte
time and a sequence number and does nothing else; its messages are matched to their lines the
same way. Ours minus the floor is what the daemon's stages add.

Prints one JSON object: median and p99 latency per rate for ours and the floor, the added
median (ours - floor) and the p99 ratio (ours / floor), samples sent/published/lost, the
daemon's mean CPU time per pipeline stage, CPU per process, RSS, the load average. Targets at
1,000 samples/s with the twin rendering: added median <= 0.3 ms, p99 ratio <= 2, none lost,
RSS <= 300 MB.
"""

from __future__ import annotations

import contextlib
import faulthandler
import json
import multiprocessing as mp
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Iterator, Sequence
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np
import zmq

from vhand_live import wire
from vhand_live.client import ControlClient
from vhand_live.daemon.motion import open_close_motion
from vhand_live.devices.sim import SimulatedGlove

RATES_HZ = (100, 1000)  # or the rates given as arguments: ``python bench/pipeline.py 1000``
WARMUP_S = 1.5
MEASURE_S = 4.0
TAIL_S = 0.3  # after the measured window: the last lines' messages are still in flight
FLOOR_START_S = 60.0
# ``vhand serve`` answers once its kernels are compiled and its twin once its mesh is built:
# seconds with a warm numba cache, minutes with a cold one (the first run after a change)
SERVE_START_S = 300.0
# a glove process (a Python start and an import of the device layer) starts and stops in this
GLOVE_START_S = 60.0
GLOVE_STOP_S = 20.0
# the whole run's limit beyond the start-up: one rate takes ~20 s (two gloves, the floor's
# reader process, warm-ups and windows); past this the run fails naming what it waited for
PER_RATE_S = 120.0
CLK_TCK = os.sysconf("SC_CLK_TCK")
# the simulated firmware and the daemon's driver without lock-step (see the module docstring)
GLOVE_OPTIONS: dict[str, Any] = {"lockstep": False}
DAEMON_CONFIG = "[source.options]\nreply = false\n"


def glove_process(rate_hz: float, conn: Connection) -> None:
    """One simulated free-running glove: sends its port, streams until told to stop, then sends
    its write times (``time.time()``, one clock with the subscriber's) and its dropped writes."""
    sim = SimulatedGlove(
        "lucidgloves",
        # its angles: a HandPose per line (checked on construction) cost ~40 us of the glove
        pose_source=open_close_motion(period_s=2.0).angles_at,
        rate_hz=rate_hz,
        **GLOVE_OPTIONS,
    ).start()
    try:
        conn.send(sim.port_path)
        conn.recv()
    finally:
        sim.stop()
    conn.send((list(sim.write_times_s), sim.dropped_writes, sim.schedule_restarts))
    conn.close()


class BenchFailed(RuntimeError):
    """A part of the bench did not do what it should within its time (the message says which)."""


class RunLimit:
    """The bench's own watchdog: each wait names itself (:meth:`phase`), and a run still going
    after its limit prints what it was waiting for (and every thread's stack) and exits with
    status 2, after killing the processes it started. So the bench finishes or fails with a
    message; it never hangs until an outer timeout kills it silently."""

    def __init__(self) -> None:
        self.current = "starting"
        self.children: list[Any] = []  # subprocess.Popen or multiprocessing.Process
        self._timer: threading.Timer | None = None

    def phase(self, what: str) -> None:
        self.current = what
        print(f"{Path(sys.argv[0]).stem}: {what}", file=sys.stderr, flush=True)

    def arm(self, seconds: float) -> None:
        self.disarm()
        self._timer = threading.Timer(seconds, self._expired, args=(seconds,))
        self._timer.daemon = True
        self._timer.start()

    def disarm(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _expired(self, seconds: float) -> None:
        print(
            f"{Path(sys.argv[0]).stem}: FAILED: still {self.current} after the run's limit of "
            f"{seconds:.0f} s; the threads' stacks follow",
            file=sys.stderr,
            flush=True,
        )
        faulthandler.dump_traceback(file=sys.stderr)
        for child in self.children:
            with contextlib.suppress(Exception):
                end_process(child)
        os._exit(2)


LIMIT = RunLimit()


def end_process(proc: Any, grace_s: float = 10.0) -> None:
    """SIGTERM (the daemon then stops its twin and closes its sockets), SIGKILL after
    ``grace_s``; ``proc`` a ``subprocess.Popen`` or a ``multiprocessing.Process``."""
    if isinstance(proc, subprocess.Popen):
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    elif proc.is_alive():
        proc.terminate()
        proc.join(grace_s)
        if proc.is_alive():
            proc.kill()


class GloveProcess:
    """The handle on a :func:`glove_process`: a glove is a piece of hardware of its own, and in
    the subscriber's process the glove's thread shares the interpreter lock with the receive
    loop and falls behind its schedule."""

    def __init__(self, rate_hz: float) -> None:
        self._conn, child = mp.get_context("spawn").Pipe()
        self._proc = mp.get_context("spawn").Process(
            target=glove_process, args=(rate_hz, child), daemon=True
        )
        self._proc.start()
        LIMIT.children.append(self._proc)
        child.close()
        if not self._conn.poll(GLOVE_START_S):
            self._proc.kill()
            raise BenchFailed(f"the simulated glove process did not start in {GLOVE_START_S} s")
        self.port_path: str = self._conn.recv()
        self.schedule_restarts = 0

    def stop(self) -> tuple[np.ndarray, int]:
        """Stops the glove: its write times and the writes its pty dropped (its schedule
        restarts in :attr:`schedule_restarts`)."""
        try:
            self._conn.send("stop")
            if not self._conn.poll(GLOVE_STOP_S):
                raise BenchFailed(f"the simulated glove did not stop in {GLOVE_STOP_S} s")
            writes, dropped, self.schedule_restarts = self._conn.recv()
        except (OSError, EOFError) as exc:
            raise BenchFailed(
                f"lost the simulated glove process (exit code {self._proc.exitcode}): {exc}"
            ) from None
        finally:
            self._proc.join(timeout=10)
            if self._proc.is_alive():
                self._proc.kill()
        return np.array(writes), int(dropped)


Received = list[tuple[float, list[bytes]]]


def receive(sub: zmq.Socket[bytes], seconds: float, into: Received | None = None) -> Received:
    """Every message ``sub`` gets in the next ``seconds``, however fast they come, each with
    its arrival time (``time.time()``) taken before anything looks at it; ``into`` None
    discards them (a warm-up). Decoding is left to the caller, after the window: this process
    does as little as it can while it measures."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if sub.poll(10):
            frames = sub.recv_multipart()
            if into is not None:
                into.append((time.time(), frames))
    return into if into is not None else []


def drain(sub: zmq.Socket[bytes], seconds: float) -> None:
    """Receive and discard for ``seconds`` (a warm-up)."""
    receive(sub, seconds)


def receive_window(sub: zmq.Socket[bytes], seconds: float) -> tuple[Received, float, float]:
    """The measured window: ``(messages, t0, t1)``, the lines written in ``[t0, t1)`` being the
    ones measured; the messages of the last of them, still in flight at ``t1``, are collected
    for :data:`TAIL_S` more."""
    raw: Received = []
    t0 = time.time()
    receive(sub, seconds, raw)
    t1 = time.time()
    receive(sub, TAIL_S, raw)
    return raw, t0, t1


def free_endpoint() -> str:
    with contextlib.closing(socket.socket()) as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp://127.0.0.1:{s.getsockname()[1]}"


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def process_name(pid: int, daemon_pid: int) -> str:
    """``daemon``, ``twin`` or ``resource-tracker`` (the daemon's multiprocessing helper)."""
    if pid == daemon_pid:
        return "daemon"
    cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    return "resource-tracker" if b"resource_tracker" in cmdline else "twin"


def children(pid: int) -> list[int]:
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(OSError):
            out += [int(c) for c in (task / "children").read_text().split()]
    return out


def floor_forwarder(port: str, pub: str) -> None:
    """The floor's reader: each line of the pty -> ``[b"pose", msgpack {stamp, seq}]`` on PUB
    (the stamp is the arrival of the read that held the line's first byte, as the driver's).
    It answers nothing, as the driver with ``reply = false`` (the glove runs free)."""
    import msgpack
    import serial

    ctx: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    out = ctx.socket(zmq.PUB)
    out.setsockopt(zmq.LINGER, 0)
    out.setsockopt(zmq.SNDHWM, 100_000)
    out.bind(pub)
    link = serial.Serial(port, timeout=0.1)
    pending = b""
    first_byte_s = 0.0
    seq = 0
    while True:
        data = link.read(max(1, link.in_waiting))
        now = time.time()
        if not data:
            continue
        if not pending:
            first_byte_s = now
        pending += data
        while b"\n" in pending:
            _line, pending = pending.split(b"\n", 1)
            seq += 1
            out.send_multipart(
                [wire.POSE_TOPIC, msgpack.packb({"stamp": first_byte_s, "seq": seq})]
            )
            first_byte_s = now


def start_floor(port: str) -> tuple[subprocess.Popen[bytes], str]:
    pub = free_endpoint()
    code = f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import pipeline; "
    code += f"pipeline.floor_forwarder({port!r}, {pub!r})"
    return subprocess.Popen([sys.executable, "-c", code]), pub


def measure_floor(rate_hz: int, ctx: zmq.Context[zmq.Socket[bytes]]) -> dict[str, Any]:
    """The same kind of free-running glove (:class:`GloveProcess`) and pty read by the bare
    forwarder: the path's floor latency."""
    import msgpack

    glove = GloveProcess(rate_hz)
    writes = np.empty(0)
    dropped = 0
    forwarder, pub = start_floor(glove.port_path)
    LIMIT.children.append(forwarder)
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.setsockopt(zmq.RCVHWM, 100_000)
    sub.setsockopt(zmq.SUBSCRIBE, wire.POSE_TOPIC)
    sub.connect(pub)
    try:
        # the reader's process starts Python first (seconds on a loaded machine): the warm-up
        # begins at its first message, so that no measured line waits for it to open the pty
        LIMIT.phase(f"{rate_hz}/s: waiting for the floor's reader")
        started = time.monotonic() + FLOOR_START_S
        while not sub.poll(50):
            if time.monotonic() > started or forwarder.poll() is not None:
                raise BenchFailed(
                    f"the floor's reader did not forward a line in {FLOOR_START_S} s (exit "
                    f"code {forwarder.poll()})"
                )
        LIMIT.phase(f"{rate_hz}/s: measuring the floor")
        drain(sub, WARMUP_S)
        raw, t0, t1 = receive_window(sub, MEASURE_S)
    finally:
        forwarder.kill()
        forwarder.wait()
        sub.close(0)
        writes, dropped = glove.stop()
    if not raw:
        raise BenchFailed("the floor's subscriber received nothing in the measured window")
    messages = [msgpack.unpackb(frames[1]) for _, frames in raw]
    recv = np.array([(t, m["stamp"], m["seq"]) for (t, _), m in zip(raw, messages, strict=True)])
    result = line_latencies(recv[:, 0], recv[:, 1], recv[:, 2].astype(np.int64), writes, t0, t1)
    result["dropped_writes"] = dropped
    result["glove_schedule_restarts"] = glove.schedule_restarts
    return result


def line_latencies(
    received_s: np.ndarray,
    stamps_s: np.ndarray,
    seqs: np.ndarray,
    writes: np.ndarray,
    t0: float,
    t1: float,
) -> dict[str, Any]:
    """Each published message matched to its own line, over the lines written in ``[t0, t1)``:
    latency, lines sent, published and lost, ``seq`` gaps, the achieved write rate.

    A reader stamps a sample with the arrival of the read that held its first byte, and under
    load one read holds several lines, so matching a message to "the write just before its
    stamp" would give all of them the last line's write time (too short a latency, and the
    others counted lost). A glove's lines are published in order (consecutive ``seq``), so each
    message is given the latest line that is written before its stamp and before the next
    message's line: with no line lost that is its own line exactly; lines that were lost get no
    message, and the latency of the messages around them is then a lower bound.

    ``received_s``, ``stamps_s``, ``seqs`` : (N,) per message; ``writes`` : the glove's write
    times, ascending, on the receiver's clock (``time.time()``).
    """
    order = np.argsort(seqs)
    received_s, stamps_s, seqs = received_s[order], stamps_s[order], seqs[order]
    latest = np.searchsorted(writes, stamps_s, side="right") - 1  # the last line before stamp
    k = np.arange(latest.size)
    # line[k] = min over j >= k of latest[j] - (j - k): before its stamp and before the next
    line = np.minimum.accumulate((latest - k)[::-1])[::-1] + k
    first, last = np.searchsorted(writes, [t0, t1])
    in_window = (line >= first) & (line < last)
    latency_ms = (received_s[in_window] - writes[line[in_window]]) * 1000.0
    sent = int(last - first)
    return {
        "sent": sent,
        "published": int(in_window.sum()),
        "lost": sent - int(in_window.sum()),
        "seq_gaps": int(np.sum(np.diff(seqs) != 1)),
        "latency_ms": {
            "median": round(float(np.median(latency_ms)), 3),
            "p90": round(float(np.percentile(latency_ms, 90)), 3),
            "p99": round(float(np.percentile(latency_ms, 99)), 3),
            "max": round(float(latency_ms.max()), 3),
        },
        "achieved_rate_hz": round(sent / (t1 - t0), 1),
    }


def measure(
    rate_hz: int, daemon_pid: int, control: ControlClient, sub: zmq.Socket[bytes]
) -> dict[str, Any]:
    LIMIT.phase(f"{rate_hz}/s: starting the glove for the daemon")
    glove = GloveProcess(rate_hz)
    writes = np.empty(0)
    dropped = 0
    try:
        reply = control.request("set_source", source=f"lucidgloves:{glove.port_path}")
        if not reply["ok"]:
            raise BenchFailed(f"the daemon refused the glove: {reply.get('error')}")
        LIMIT.phase(f"{rate_hz}/s: measuring the daemon")
        drain(sub, WARMUP_S)
        procs = [daemon_pid, *children(daemon_pid)]
        frames0 = control.request("status")["twin"].get("frames", 0)
        cpu0 = [cpu_s(p) for p in procs]
        raw, t0, t1 = receive_window(sub, MEASURE_S)
        cpu1 = [cpu_s(p) for p in procs]
        status = control.request("status")
        window_s = time.time() - t0
    finally:
        writes, dropped = glove.stop()
        control.request("set_source", source="none")
    if not raw:
        raise BenchFailed(
            f"the subscriber received no pose in the measured window; daemon status: "
            f"{status['source']}"
        )
    decoded = [(t, wire.decode_pose(frames)) for t, frames in raw]
    recv = np.array([(t, m.stamp, m.seq) for t, m in decoded])
    return {
        "rate_hz": rate_hz,
        **line_latencies(recv[:, 0], recv[:, 1], recv[:, 2].astype(np.int64), writes, t0, t1),
        "dropped_writes": dropped,
        "glove_schedule_restarts": glove.schedule_restarts,
        "daemon_latency_ms": status["stats"]["latency_ms"],
        "stage_cpu_us": status["stats"]["stage_cpu_us"],
        "cpu_percent": {
            process_name(p, daemon_pid): round(100.0 * (c1 - c0) / MEASURE_S, 1)
            for p, c0, c1 in zip(procs, cpu0, cpu1, strict=True)
        },
        "twin_frames": status["twin"].get("frames"),
        # the twin renders every frame at twin.fps (30): what it achieved in the window
        "twin_fps": round((status["twin"].get("frames", 0) - frames0) / window_s, 1),
        "twin_priority": status["twin"].get("priority"),
        "twin_render_threads": status["twin"].get("render_threads"),
        "device": status["source"].get("device", {}),
    }


def write_config(directory: str) -> str:
    """A ``vhand.toml`` in ``directory`` with :data:`DAEMON_CONFIG`; its path."""
    config = Path(directory) / "vhand.toml"
    config.write_text(DAEMON_CONFIG, encoding="utf-8")
    return str(config)


class StderrTail:
    """Reads a child's stderr on a thread and keeps its last lines: an unread pipe fills (64 KB)
    and then blocks the daemon and its twin on their next log line, and the last lines say why
    a daemon that failed to start did not."""

    def __init__(self, stream: Any, lines: int = 30) -> None:
        self.lines: deque[str] = deque(maxlen=lines)
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream: Any) -> None:
        for raw in iter(stream.readline, b""):
            self.lines.append(raw.decode(errors="replace").rstrip())

    def text(self) -> str:
        return " | ".join(self.lines) or "(nothing on its stderr)"


@contextlib.contextmanager
def running_serve(
    sources: Sequence[str], topics: Sequence[bytes], config: str | None = None
) -> Iterator[
    tuple[subprocess.Popen[bytes], zmq.Context[zmq.Socket[bytes]], zmq.Socket[bytes], ControlClient]
]:
    """A headless ``vhand serve`` with ``--source`` each of ``sources`` (and ``--config
    config``), once its twin renders; yields (process, context, a SUB on ``topics``, a control
    client) and closes them all. :class:`BenchFailed` (with the daemon's last log lines) when it
    does not answer, or its twin does not render, within :data:`SERVE_START_S`.

    The SUB is a bare socket, not :class:`vhand_live.client.PoseStream`: the benches stamp each
    message's arrival before decoding it, and decode after the measured window."""
    endpoints = {name: free_endpoint() for name in ("pub", "observe", "control")}
    tmp = tempfile.mkdtemp(prefix="vhand-bench-")
    LIMIT.phase("starting vhand serve (a cold numba cache compiles for minutes)")
    proc = subprocess.Popen(
        [
            sys.executable, "-m", "vhand_live.cli", "serve",
            *(a for source in sources for a in ("--source", source)), "--headless",
            *(("--config", config) if config else ()),
            "--database", str(Path(tmp) / "bench.sqlite"),
            *(a for name, ep in endpoints.items() for a in (f"--{name}", ep)),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )  # fmt: skip
    LIMIT.children.append(proc)
    log_tail = StderrTail(proc.stderr)
    ctx: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.setsockopt(zmq.RCVHWM, 100_000)
    for topic in topics:
        sub.setsockopt(zmq.SUBSCRIBE, topic)
    sub.connect(endpoints["pub"])
    control = ControlClient(endpoints["control"], context=ctx, timeout_s=2.0)

    def failed(what: str) -> BenchFailed:
        code = proc.poll()
        state = "running" if code is None else f"exit code {code}"
        return BenchFailed(
            f"vhand serve {what} ({state}; with a cold numba cache its start compiles for "
            f"minutes: `vhand warmup` compiles ahead); its last log lines: {log_tail.text()}"
        )

    try:
        started = time.monotonic()
        deadline = started + SERVE_START_S
        next_note = started + 30.0
        status: dict[str, Any] = {}
        while not status.get("ok"):
            if time.monotonic() > next_note:  # a cold start is slow, not hung: say so
                LIMIT.phase(f"still waiting for vhand serve ({time.monotonic() - started:.0f} s)")
                next_note += 30.0
            if proc.poll() is not None:
                raise failed("ended while starting")
            if time.monotonic() > deadline:
                raise failed(f"did not answer status within {SERVE_START_S:.0f} s")
            with contextlib.suppress(TimeoutError):
                status = control.request("status")
        # the twin process needs a few seconds to build its mesh before it renders
        LIMIT.phase("waiting for the daemon's twin to render")
        while (twin := status.get("twin") or {}).get("state") not in ("offscreen", "window"):
            if twin.get("state") == "failed" or proc.poll() is not None:
                raise failed(f"has no rendering twin: {twin}")
            if time.monotonic() > deadline:
                raise failed(f"has no rendering twin within {SERVE_START_S:.0f} s: {twin}")
            time.sleep(0.2)
            status = control.request("status")
        yield proc, ctx, sub, control
    finally:
        control.close()
        sub.close(linger=0)
        ctx.term()
        end_process(proc)


def main() -> None:
    rates = [int(arg) for arg in sys.argv[1:]] or RATES_HZ
    LIMIT.arm(SERVE_START_S + PER_RATE_S * len(rates))
    with (
        tempfile.TemporaryDirectory(prefix="vhand-bench-") as tmp,
        running_serve(["none"], [wire.POSE_TOPIC], write_config(tmp)) as (proc, ctx, sub, control),
    ):
        results = []
        for rate in rates:
            ours = measure(rate, proc.pid, control, sub)
            floor = measure_floor(rate, ctx)
            ours["floor"] = floor
            ours["added_median_ms"] = round(
                ours["latency_ms"]["median"] - floor["latency_ms"]["median"], 3
            )
            ours["p99_ratio_to_floor"] = round(
                ours["latency_ms"]["p99"] / floor["latency_ms"]["p99"], 2
            )
            results.append(ours)
        rss = {
            process_name(p, proc.pid): round(rss_mb(p), 1) for p in [proc.pid, *children(proc.pid)]
        }
        LIMIT.phase("stopping vhand serve")
        control.request("shutdown")
        proc.wait(timeout=30)
    LIMIT.disarm()
    print(
        json.dumps(
            {
                "bench": "pipeline",
                "path": "sim glove write -> pty -> lucidgloves driver -> calibration -> "
                "smoothing -> constraints -> PUB -> SUB in another process; twin rendering",
                "results": {str(r["rate_hz"]): r for r in results},
                "rss_mb": rss,
                "gloves": "free-running, a process each (no lock-step: firmware force feedback "
                "off, driver reply = false)",
                "floor": "the same kind of glove and pty -> a bare pyserial reader -> PUB -> SUB; "
                "each message matched to its own line",
                "load_average_1min": round(os.getloadavg()[0], 2),
                "targets": {
                    "added_median_ms_at_1000": 0.3,
                    "p99_ratio_to_floor_at_1000": 2.0,
                    "lost_at_1000": 0,
                    "rss_mb": 300,
                },
                "note": "the machine is shared; numbers taken while other work runs are noisy",
            }
        )
    )


if __name__ == "__main__":
    try:
        main()
    except BenchFailed as exc:
        sys.exit(f"pipeline: FAILED: {exc}")
