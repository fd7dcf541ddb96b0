"""A simulated serial glove behind a real pseudo-terminal.

``SimulatedGlove("lucidgloves", pose_source=...)`` runs the glove's firmware behaviour on a
thread: at ``rate_hz`` it samples the pose source, encodes the pose in the exact wire format
and writes it to the pty master; it answers host commands (CyberGlove polls, 5DT commands) and,
for LucidGloves, waits after each line for the host's reply line as the firmware does. Faults
are injected on request. The driver opens :attr:`SimulatedGlove.port_path`.

Its timing is a firmware loop's (:class:`SendSchedule`): a line is due every ``1 / rate_hz``;
a loop that ran late (the thread waited for a core) sends the lines it owes back to back and
then keeps the schedule, as long as it is at most :data:`CATCH_UP_S` behind. Further behind
(a ``pause`` or ``unplug`` fault, a lock-step wait for the host, a process stopped for longer),
the owed lines are not sent: the schedule restarts from that moment (counted in
:attr:`SimulatedGlove.schedule_restarts`), so a stall reads as a gap in the stream, never as a
burst of stale lines.
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import random
import select
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vhand_live.devices.sim.protocols import SimProtocol, make_protocol
from vhand_live.devices.sim.pty import PtyPort
from vhand_live.errors import ConfigError
from vhand_live.model.dofs import NUM_DOFS
from vhand_live.model.pose import HandPose, angles_from_mapping

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
PoseLike = HandPose | Mapping[str, float] | FloatArray
PoseSource = Callable[[float], PoseLike] | Iterable[PoseLike] | PoseLike | None
FAULTS = ("garbage", "truncate", "pause", "unplug", "replug", "error", "frame_error")
# How far behind its schedule a simulated glove still sends the lines it owes (back to back);
# behind by more, it restarts the schedule. 20 ms covers a thread that waited for a core on a
# loaded machine (a few scheduler periods) while a real stall still shows as a gap.
CATCH_UP_S = 0.02


class SendSchedule:
    """When a free-running firmware loop sends its lines (see the module docstring).

    ``due(now)`` says whether a line is due at ``now`` (restarting the schedule first when it
    is more than ``catch_up_s`` behind); ``sent()`` books the line; ``wait_s(now)`` is the time
    to the next one. Times are ``time.monotonic()`` seconds.
    """

    def __init__(self, rate_hz: float, now: float, catch_up_s: float = CATCH_UP_S) -> None:
        self.period_s = 1.0 / rate_hz
        self.catch_up_s = catch_up_s
        self.next_s = now
        self.restarts = 0
        self.caught_up = 0  # lines sent late, back to back, to keep the schedule

    def restart(self, now: float) -> None:
        """The next line is due at ``now`` (after a pause or an unplug: nothing is owed)."""
        self.next_s = now

    def due(self, now: float) -> bool:
        behind = now - self.next_s
        if behind < 0:
            return False
        if behind > self.catch_up_s:  # a stall: the owed lines are gone, start again from now
            self.restarts += 1
            self.next_s = now
        elif behind >= self.period_s:
            self.caught_up += 1
        return True

    def sent(self) -> None:
        self.next_s += self.period_s

    def wait_s(self, now: float) -> float:
        return max(0.0, self.next_s - now)


def pose_angles(value: PoseLike) -> FloatArray:
    """``(24,)`` angles of a pose-like value (a HandPose's first pose, a mapping, an array)."""
    if isinstance(value, HandPose):
        return np.asarray(value.angles_deg[0], dtype=np.float64)
    if isinstance(value, Mapping):
        return angles_from_mapping(value)
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (NUM_DOFS,):
        raise ConfigError(f"a pose source must give 24 angles, got shape {arr.shape}")
    return arr


def _pose_function(source: PoseSource) -> Callable[[float], FloatArray]:
    if source is None:
        rest = np.zeros(NUM_DOFS)
        return lambda t: rest
    if callable(source):
        fn = source
        return lambda t: pose_angles(fn(t))
    if isinstance(source, (HandPose, Mapping, np.ndarray)):
        fixed = pose_angles(source)
        return lambda t: fixed
    iterator: Iterator[PoseLike] = iter(source)
    last = [np.zeros(NUM_DOFS)]

    def next_pose(t: float) -> FloatArray:
        with contextlib.suppress(StopIteration):
            last[0] = pose_angles(next(iterator))
        return last[0]

    return next_pose


class SimulatedGlove:
    """A glove's firmware behind a pty.

    Parameters
    ----------
    driver : str
        A driver with a simulated glove (its class's ``simulator``): ``"lucidgloves"``,
        ``"cyberglove"``, ``"5dt"`` or a third-party driver's.
    pose_source : callable, iterable, pose or None
        ``t_s -> pose`` (seconds since start), an iterable of poses (one per sample; the last
        is held), or a fixed pose. A pose is a :class:`HandPose`, a DOF-name mapping or 24
        angles. ``None`` = rest.
    rate_hz : float, optional
        Samples per second (default: the glove's typical rate).
    seed : int
        Seed of the fault generator.
    reply_timeout_s : float
        LucidGloves lock-step: how long the firmware waits for the host line (1 s default).
    **protocol_options
        Format options of the simulator: LucidGloves ``analog_max``, ``encoding``
        ("alpha"/"legacy"), ``per_joint``, ``splay``, ``lockstep``; CyberGlove ``sensors``,
        ``status``, ``mode`` ("stream"/"poll"/"stream16"), ``reported_sensors``,
        ``enabled_sensors``, ``prefix``, ``span``; 5DT ``variant`` ("glove5"/"glove16"/"ultra"),
        ``trailer``, ``span``.
    """

    def __init__(
        self,
        driver: str,
        pose_source: PoseSource = None,
        rate_hz: float | None = None,
        *,
        seed: int = 0,
        reply_timeout_s: float = 1.0,
        **protocol_options: Any,
    ) -> None:
        self.driver = driver
        self.protocol: SimProtocol = make_protocol(driver, **protocol_options)
        self.rate_hz = float(rate_hz or self.protocol.default_rate_hz)
        if not 0 < self.rate_hz <= 5000:
            raise ConfigError(f"rate_hz must be in (0, 5000], got {self.rate_hz}")
        self.reply_timeout_s = reply_timeout_s
        self._pose_at = _pose_function(pose_source)
        self._rng = random.Random(seed)
        self._port = PtyPort(driver)
        self._faults: queue.Queue[tuple[str, float, threading.Event]] = queue.Queue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = 0.0
        self._pause_until = 0.0
        self._truncate_next = False
        self.samples_sent = 0
        self.replies_received = 0
        self.reply_timeouts = 0
        self.dropped_writes = 0
        self._schedule = SendSchedule(self.rate_hz, time.monotonic())
        self.last_angles_deg: FloatArray = np.zeros(NUM_DOFS)
        self.write_times_s: deque[float] = deque(maxlen=200_000)

    # ------------------------------------------------------------------ public API
    @property
    def port_path(self) -> str:
        """The stable path the driver opens (a symlink to the current pty slave)."""
        return self._port.path

    @property
    def plugged(self) -> bool:
        return self._port.plugged

    @property
    def schedule_restarts(self) -> int:
        """Times the glove fell more than :data:`CATCH_UP_S` behind and dropped the lines it
        owed (pauses and unplugs do not count: nothing is owed while they last)."""
        return self._schedule.restarts

    @property
    def caught_up_lines(self) -> int:
        """Lines sent late, back to back, to keep the schedule."""
        return self._schedule.caught_up

    def start(self) -> SimulatedGlove:
        """Plug in and start sending."""
        if self._thread is not None:
            return self
        self._port.plug()
        self._t0 = time.monotonic()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="vhand-sim-glove", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop sending, unplug and remove the temp folder."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        self._port.close()

    def __enter__(self) -> SimulatedGlove:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def inject(self, fault: str, seconds: float = 0.5, wait: bool = True) -> None:
        """Inject a fault; waits until the glove thread applied it (``wait=True``).

        ``garbage``: a burst of noise bytes; ``truncate``: the next frame cut short;
        ``pause``: stop sending for ``seconds``; ``unplug``: close the pty and remove the
        port path; ``replug``: a new pty under the same path; ``error``: a CyberGlove error
        reply (``e g``); ``frame_error``: a CyberGlove data frame ending in ``e s``.
        """
        if fault not in FAULTS:
            raise ConfigError(f"unknown fault {fault!r}; expected one of {', '.join(FAULTS)}")
        if self._thread is None:
            raise ConfigError("start the simulated glove before injecting faults")
        done = threading.Event()
        self._faults.put((fault, seconds, done))
        if wait and not done.wait(5.0):
            raise ConfigError(f"the simulated glove did not apply {fault!r} within 5 s")

    # ------------------------------------------------------------------ glove thread
    def _write(self, data: bytes) -> None:
        fd = self._port.master_fd
        if fd is None:
            return
        try:
            os.write(fd, data)
        except BlockingIOError:  # nobody reads the port: the bytes are lost, as on a wire
            self.dropped_writes += 1
        except OSError as exc:
            log.debug("simulated glove write failed: %s", exc)

    def _apply_fault(self, fault: str, seconds: float) -> None:
        if fault == "garbage":
            self._write(self.protocol.garbage(self._rng))
        elif fault == "truncate":
            self._truncate_next = True
        elif fault == "pause":
            self._pause_until = time.monotonic() + seconds
        elif fault == "unplug":
            self._port.unplug()
        elif fault == "replug":
            self._port.plug()
        elif fault == "error":
            error_reply = getattr(self.protocol, "error_reply", None)
            if error_reply is not None:
                self._write(error_reply())
        elif fault == "frame_error":
            error_frame = getattr(self.protocol, "error_frame", None)
            if error_frame is not None:
                self._write(error_frame(self._pose_at(self._now())))

    def _handle_host(self, data: bytes) -> int:
        response, lines = self.protocol.on_host(data, lambda: self._pose_at(self._now()))
        if response:
            self._write(response)
        self.replies_received += lines
        return lines

    def _now(self) -> float:
        return time.monotonic() - self._t0

    def _read_host(self, timeout_s: float) -> int:
        """Wait up to ``timeout_s`` for host bytes and handle them; host lines completed."""
        fd = self._port.master_fd
        if fd is None:
            self._stop.wait(timeout_s)
            return 0
        try:
            ready, _, _ = select.select([fd], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return 0
        if not ready:
            return 0
        try:
            data = os.read(fd, 4096)
        except (BlockingIOError, OSError):
            return 0
        return self._handle_host(data) if data else 0

    def _wait_reply(self) -> None:
        deadline = time.monotonic() + self.reply_timeout_s
        while not self._stop.is_set() and self._port.plugged and self._faults.empty():
            left = deadline - time.monotonic()
            if left <= 0:
                self.reply_timeouts += 1
                return
            if self._read_host(left) > 0:
                return

    def _send_sample(self) -> None:
        angles = self._pose_at(self._now())
        frame = self.protocol.encode(angles)
        if self._truncate_next:
            self._truncate_next = False
            frame = self.protocol.truncated(frame)
        self.last_angles_deg = angles
        self.write_times_s.append(time.time())
        self._write(frame)
        self.samples_sent += 1

    def _run(self) -> None:
        schedule = self._schedule = SendSchedule(self.rate_hz, time.monotonic())
        while not self._stop.is_set():
            while not self._faults.empty():
                fault, seconds, done = self._faults.get_nowait()
                self._apply_fault(fault, seconds)
                done.set()
            now = time.monotonic()
            if not self._port.plugged or now < self._pause_until:
                self._read_host(min(0.01, max(0.0, self._pause_until - now)) or 0.01)
                schedule.restart(time.monotonic())
                continue
            if not self.protocol.streaming:  # polled, or not started: nothing is owed
                self._read_host(0.01)
                schedule.restart(time.monotonic())
                continue
            if not schedule.due(now):
                self._read_host(min(schedule.wait_s(now), 0.01))
                continue
            self._send_sample()
            schedule.sent()
            if self.protocol.lockstep:
                self._wait_reply()
