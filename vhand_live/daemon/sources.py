"""Sources of the daemon: where measurements come from. One is active at a time.

- :class:`ObservationSource`: the ``vhand.observation/1`` ZeroMQ stream (a SUB socket bound at
  ``endpoints.observe``).
- :class:`DeviceSource`: a glove driver; samples are calibrated to angles on the driver's reader
  thread and handed straight to the pipeline.
- :class:`SimulatedSource`: a simulated glove behind a pseudo-terminal, read by the real driver
  through a :class:`DeviceSource` (what ``vhand demo`` runs).
- :class:`PlaybackSource`: a sequence of poses (a database gesture or animation) played in real
  time; a two-hand one feeds both hands' pipelines from one clock.

Each source runs its own thread and calls ``Pipeline.submit_*`` there; ``state`` is one of
``starting``, ``connected``, ``waiting`` (no data yet), ``waiting for device`` (a glove whose
port has not opened yet), ``disconnected``, ``finished``, ``stopped``.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Mapping
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import zmq
from numpy.typing import NDArray

from vhand_live.daemon.pipeline import Pipeline
from vhand_live.daemon.sample_kernel import as_kernel_array
from vhand_live.daemon.sockets import HARD_CAP_FACTOR, SocketFactory
from vhand_live.daemon.status import DaemonStats, stage_clock
from vhand_live.errors import ConfigError, VHandError
from vhand_live.model.pose import HANDS, Hand, HandPose
from vhand_live.rate_limited_log import RateLimitedLog
from vhand_live.wire import (
    KIND_OVERSIZED,
    OBSERVATION_TOPIC,
    Observation,
    WireError,
    decode_observation,
)

if TYPE_CHECKING:  # the device layer is imported when a glove source starts (below)
    from vhand_live.devices import Device
    from vhand_live.devices.calibration import Calibration
    from vhand_live.devices.sim import SimulatedGlove

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
# a larger forward jump of ``seq`` is a sender that restarted, not messages lost on the way
MAX_COUNTED_GAP = 1_000_000
# drop kind of an observation whose stamp is too far from the daemon's clock
KIND_CLOCK = "clock"


@contextlib.contextmanager
def _part(module: str) -> Iterator[None]:
    """Around the import of another part of the package, done when a source of that kind
    starts: a part that cannot be imported is a clean ConfigError."""
    try:
        yield
    except ImportError as exc:
        raise ConfigError(f"this source needs {module}, which is not available: {exc}") from None


def internal_error(stats: DaemonStats, rlog: RateLimitedLog, label: str, exc: Exception) -> None:
    """Count and log (rate-limited, with the traceback) an unexpected error on the hot path."""
    stats.drop("internal")
    if rlog.warning("internal", f"{label}: unexpected {type(exc).__name__}: {exc}"):
        log.debug("traceback of the unexpected error", exc_info=exc)


class Source(ABC):
    """A running producer of measurements for the pipeline."""

    label: str = ""

    def __init__(self) -> None:
        self.state = "starting"
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def prepare(self) -> None:  # noqa: B027 - optional hook
        """Check what can be checked without starting (options; no thread, no socket), so that
        a source that cannot run is refused before the current one stops; raises
        :class:`VHandError`."""

    @abstractmethod
    def start(self, pipeline: Pipeline) -> None:
        """Begin producing; raises :class:`VHandError` when the source cannot be opened."""

    def stop(self) -> None:
        """Stop producing and release the source; returns within about 0.1 s."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            if self._thread.is_alive():  # busy with one measurement: it ends after it
                log.warning("%s: still busy after 2 s; it stops after that measurement", self.label)
            self._thread = None
        self.state = "stopped"

    def describe(self) -> dict[str, Any]:
        """The ``source`` map of the status reply."""
        return {"name": self.label, "state": self.state}


# ------------------------------------------------------------------------------------ observation
class ObservationSink(Protocol):
    """What the observation stream feeds: a :class:`Pipeline`, or the two-hand router
    (:class:`vhand_live.daemon.hands.ObservationRouter`)."""

    def warm_up_fitter(self) -> None: ...

    def submit_observation(
        self, obs: Observation, received: float, source: str = "observation"
    ) -> bool: ...


class ObservationSource(Source):
    """The ZeroMQ observation stream: bind SUB, decode, hand each message to the pipeline.

    Every message is checked at this boundary (size, msgpack, schema, shapes, NaN, DOF names,
    hand); a bad one is counted under its kind, logged once per period, and dropped.
    """

    label = "observation"

    def __init__(
        self,
        factory: SocketFactory,
        stats: DaemonStats,
        rlog: RateLimitedLog,
        *,
        max_clock_skew_s: float = 0.0,
        retry_in_use_s: float = 0.0,
    ) -> None:
        super().__init__()
        self.factory = factory
        self.stats = stats
        self.rlog = rlog
        self.max_bytes = factory.endpoints.max_message_bytes
        self.max_clock_skew_s = max_clock_skew_s
        self.retry_in_use_s = retry_in_use_s
        self.endpoint = ""
        self.received = 0
        self.disconnects = 0
        self._last_seq: int | None = None
        self._sock: zmq.Socket[bytes] | None = None
        self._monitor: zmq.Socket[bytes] | None = None

    def start(self, pipeline: ObservationSink) -> None:
        sock = self.factory.socket(zmq.SUB)
        # A hard cap far above the checked limit: libzmq refuses giant frames before allocating
        # them (it drops the sender's connection: counted from the monitor below), while
        # oversized ones up to the cap reach us to be counted by their size.
        sock.setsockopt(zmq.MAXMSGSIZE, HARD_CAP_FACTOR * self.max_bytes)
        sock.setsockopt(zmq.RCVHWM, 10_000)
        sock.setsockopt(zmq.SUBSCRIBE, OBSERVATION_TOPIC)
        # bound before the warm-up below: a port in use fails at once
        self.endpoint = self.factory.bind(
            sock,
            self.factory.endpoints.observe,
            "endpoints.observe",
            retry_in_use_s=self.retry_in_use_s,
        )
        monitor: zmq.Socket[bytes] = sock.get_monitor_socket(zmq.EVENT_DISCONNECTED)
        monitor.setsockopt(zmq.LINGER, 0)
        self._sock, self._monitor = sock, monitor
        try:
            # vision systems send keypoints: compile the fitter now, not on the first frame
            pipeline.warm_up_fitter()
        except BaseException:
            self._close_sockets()
            raise
        self.state = "waiting"
        self._thread = threading.Thread(
            target=self._run, args=(pipeline,), name="vhand-observation", daemon=True
        )
        self._thread.start()

    def _close_sockets(self) -> None:
        sock, monitor = self._sock, self._monitor
        self._sock = self._monitor = None
        if sock is None:
            return
        # Step by step, whatever fails: when a stop timed out (this thread was busy with one
        # observation's fit) the daemon's close has already begun terminating the context,
        # which refuses disable_monitor, and a socket left open would hold that term forever.
        with contextlib.suppress(zmq.ZMQError):
            sock.disable_monitor()
        if monitor is not None:
            monitor.close(linger=0)
        sock.close(linger=0)

    def restart_sequence(self) -> None:
        """Forget the last ``seq`` seen (the source was selected again: a new stream)."""
        self._last_seq = None

    def _run(self, pipeline: ObservationSink) -> None:
        sock, monitor = self._sock, self._monitor
        assert sock is not None and monitor is not None
        poller = zmq.Poller()
        poller.register(sock, zmq.POLLIN)
        poller.register(monitor, zmq.POLLIN)
        try:
            while not self._stop.is_set():
                ready = dict(poller.poll(50))
                if monitor in ready:
                    self._drain_monitor(monitor)
                if sock not in ready:
                    continue
                while True:
                    try:
                        # copied: cheaper than zero-copy frames for the ~1.5 KB observations,
                        # and the hard cap bounds the copy of an oversized one
                        frames = sock.recv_multipart(flags=zmq.NOBLOCK)
                    except zmq.Again:
                        break
                    self._handle(frames, pipeline)
        except zmq.ContextTerminated:
            pass  # the daemon closed while this thread finished its last observation
        finally:
            self._close_sockets()

    def _drain_monitor(self, monitor: zmq.Socket[bytes]) -> None:
        """Count senders whose connection ended: libzmq cuts one that sent a message over the
        hard cap (the message never reaches us), and a sender that went away looks the same."""
        while True:
            try:
                monitor.recv_multipart(flags=zmq.NOBLOCK)
            except zmq.Again:
                return
            self.disconnects += 1
            self.stats.observation_disconnects += 1
            self.rlog.warning(
                "disconnect",
                "an observation sender's connection ended (it went away, or sent a message "
                f"over {HARD_CAP_FACTOR * self.max_bytes} bytes, which ZeroMQ refuses)",
            )

    def _handle(self, frames: list[bytes], pipeline: ObservationSink) -> None:
        received = time.time()
        self.received += 1
        if len(frames) == 2 and len(frames[1]) > self.max_bytes:
            # checked before anything parses the payload
            self.stats.drop(KIND_OVERSIZED)
            self.rlog.warning(KIND_OVERSIZED, f"observation of {len(frames[1])} bytes dropped")
            return
        try:
            obs = decode_observation(frames, max_bytes=self.max_bytes)
        except WireError as exc:
            self.stats.drop(exc.kind)
            self.rlog.warning(exc.kind, f"observation dropped: {exc}")
            return
        skew = self.max_clock_skew_s
        if skew and abs(obs.stamp - received) > skew:
            # one stamp decades ahead would otherwise become the filter's "now"
            self.stats.drop(KIND_CLOCK)
            self.rlog.warning(
                KIND_CLOCK,
                f"observation stamped {obs.stamp - received:+.3f} s from the daemon's clock "
                f"(more than source.max_clock_skew_s = {skew:g}) dropped",
            )
            return
        self._count_sequence(obs.seq)
        self.state = "connected"  # a well-formed message: the stream is alive
        try:
            pipeline.submit_observation(obs, received)
        except Exception as exc:  # a bug on one message must not stop the stream
            internal_error(self.stats, self.rlog, self.label, exc)

    def _count_sequence(self, seq: int) -> None:
        """Count the messages a gap in ``seq`` says we never saw. A step back, or a jump too
        large to be messages lost in a queue, is a sender that started again (counted apart):
        the count stays a count of messages, and stays bounded."""
        last = self._last_seq
        self._last_seq = seq
        if last is None or seq == last + 1:
            return
        gap = seq - last - 1
        if 0 < gap <= MAX_COUNTED_GAP:
            self.stats.observations_missed += gap
        elif gap != -1:  # -1: the same seq again (a resend), nothing to count
            self.stats.observation_restarts += 1


# ------------------------------------------------------------------------------------ gloves
class DeviceSource(Source):
    """A glove driver at a URL, calibrated on its reader thread, fed straight to the pipeline.

    The device layer reconnects an unplugged glove with exponential backoff (its own defaults
    unless ``backoff_*_s`` are given); this source mirrors its state (``connected`` /
    ``disconnected``) for the status reply, and the daemon's watchdog marks the held pose stale
    while no samples arrive.

    Parameters
    ----------
    options : driver options (``[source.options]``), checked here against the driver class's
        option specs (before any thread starts) and split by the part that reads each: the
        driver, its default calibration, its simulated glove.
    calibration_file : a ``vhand calibrate`` profile to use instead of the default calibration.
    """

    def __init__(
        self,
        driver: str,
        url: str,
        *,
        stats: DaemonStats,
        rlog: RateLimitedLog,
        backoff_initial_s: float | None = None,
        backoff_max_s: float | None = None,
        options: Mapping[str, Any] | None = None,
        calibration_file: str = "",
        label: str | None = None,
    ) -> None:
        super().__init__()
        self.driver = driver
        self.url = url
        self.stats = stats
        self.rlog = rlog
        self.label = label or f"{driver}:{url}"
        backoff = {"backoff_initial_s": backoff_initial_s, "backoff_max_s": backoff_max_s}
        self._backoff = {k: v for k, v in backoff.items() if v is not None}
        with _part("vhand_live.devices"):
            from vhand_live.devices import driver_class
        self._driver_class = driver_class(driver)
        self._options = self._driver_class.check_options(options or {}, "source.options.")
        self._calibration_file = calibration_file
        self.device: Device | None = None
        self.calibration: Calibration | None = None
        self.calibration_error = ""  # why samples are not calibrated (status), "" when they are
        # the calibration's to_angles, bound once by _use_calibration before the device starts
        self._to_angles: Callable[[FloatArray], tuple[FloatArray, BoolArray]]
        self._calibrated_names: tuple[str, ...] = ()
        self._rejected_names: tuple[str, ...] | None = None
        self._prepared: Device | None = None  # the driver made by prepare(), not started

    def _calibration(self, names: tuple[str, ...] | None = None) -> Calibration:
        """The configured profile, or the driver's default calibration for ``names`` (the
        device's channels: a CyberGlove reads as many sensors as the glove reports)."""
        with _part("vhand_live.devices.calibration"):
            from vhand_live.devices.calibration import load_profile
        if self._calibration_file:
            return load_profile(self._calibration_file)
        options = dict(self._options.calibration)
        if names is not None:
            options.update(self._driver_class.calibration_options_for(names))
        return self._driver_class.default_calibration(options)

    def _use_calibration(self, calibration: Calibration) -> None:
        self.calibration = calibration
        self._to_angles = calibration.to_angles
        self._calibrated_names = tuple(calibration.channel_names)

    def _follow_channels(self, names: tuple[str, ...]) -> bool:
        """The device now sends ``names`` (first sample, or the glove reported another sensor
        count on a reconnect): rebuild the default calibration for them; a configured profile
        must name the same channels. False (with :attr:`calibration_error` set) when the
        samples cannot be calibrated."""
        if names == self._calibrated_names:
            self.calibration_error = ""
            self._calibrated_names = names  # the device's own tuple: identity checks from now
            return True
        if names == self._rejected_names:
            return False
        if self._calibration_file:
            error = (
                f"calibration profile {self._calibration_file} is for "
                f"{len(self._calibrated_names)} channels ({', '.join(self._calibrated_names)}); "
                f"the device sends {len(names)} ({', '.join(names)}): make a profile for this "
                "glove with `vhand calibrate`"
            )
        else:
            try:
                rebuilt = self._calibration(names)
            except VHandError as exc:
                rebuilt, error = None, f"no default calibration for the device's channels: {exc}"
            if rebuilt is not None and tuple(rebuilt.channel_names) == names:
                log.info("%s: calibration rebuilt for %d channels", self.label, len(names))
                self._use_calibration(rebuilt)
                self._calibrated_names = names
                self.calibration_error = ""
                return True
            if rebuilt is not None:
                error = (
                    f"the default {self.driver} calibration has channels "
                    f"{', '.join(rebuilt.channel_names)}; the device sends {', '.join(names)}"
                )
        self.calibration_error = error
        self._rejected_names = names
        log.error("%s: %s", self.label, error)
        return False

    def _open(self) -> Device:
        """The driver at :attr:`url` and its calibration, not started: every option was checked
        against the driver's specs in ``__init__``; opening the driver and building the
        calibration happen here, before any thread runs (a bad one is a clean ConfigError)."""
        with _part("vhand_live.devices"):
            from vhand_live.devices import open_device
        device = open_device(self.driver, self.url, **self._options.driver, **self._backoff)
        self._use_calibration(self._calibration(tuple(device.channel_names)))
        return device

    def prepare(self) -> None:
        if self._prepared is None:
            self._prepared = self._open()

    def start(self, pipeline: Pipeline) -> None:
        self.prepare()
        device, self._prepared = self._prepared, None
        self._start_device(device, pipeline)

    def _start_device(self, device: Any, pipeline: Pipeline) -> None:
        label = self.label
        stats, rlog = self.stats, self.rlog

        def on_sample(sample: Any) -> None:
            # runs on the driver's reader thread: calibration -> pipeline, no hand-off
            if sample.names is not self._calibrated_names and not self._follow_channels(
                sample.names
            ):
                stats.drop("calibration")
                rlog.warning(
                    "calibration", f"{label}: sample not calibrated: {self.calibration_error}"
                )
                return
            # a driver's own calibration class may have no affine form
            affine = getattr(self.calibration, "affine", None)
            values = (
                None if affine is None else as_kernel_array(sample.channels, affine[0].shape[0])
            )
            if affine is not None and values is not None:
                # the common case: calibration runs in the pipeline's sample kernel
                try:
                    pipeline.submit_channels(sample.t_s, values, label, affine, self._to_angles)
                except Exception as exc:  # a bug on one sample must not stop the glove
                    internal_error(stats, rlog, label, exc)
                return
            t0 = stage_clock()  # this path's own calibration stage (the kernel times its own)
            try:
                angles, mask = self._to_angles(sample.channels)
            except VHandError as exc:
                stats.drop("calibration")
                rlog.warning("calibration", f"{label}: sample not calibrated: {exc}")
                return
            stats.stage("calibration", stage_clock() - t0)
            try:
                pipeline.submit_angles(sample.t_s, angles, label, mask=mask)
            except Exception as exc:  # a bug on one sample must not stop the glove
                internal_error(stats, rlog, label, exc)

        def on_state(state: str) -> None:
            word = device_state(device)
            if word != self.state:  # not once per reopen attempt while waiting for the glove
                log.info("%s: %s", label, word)
            self.state = word

        self.device = device
        device.start(on_sample=on_sample, on_state=on_state)
        self.state = device_state(device)

    def stop(self) -> None:
        if self.device is not None:
            self.device.stop()
        super().stop()

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        if self.device is not None:
            out["state"] = device_state(self.device)
            out["device"] = {"driver": self.driver, "url": self.url, **self.device.counters}
            if self.device.last_error and self.device.state != "connected":
                out["device"]["error"] = self.device.last_error
        if self.calibration is not None:
            out["calibration"] = {
                "profile": self._calibration_file or "default",
                "channels": len(self._calibrated_names),
                "error": self.calibration_error or None,
            }
        return out


def device_state(device: Device) -> str:
    """The status word of a glove: the device's state, except that a glove that has never
    answered (its port is missing or cannot be opened) is ``waiting for device``."""
    state: str = device.state
    if state in ("connecting", "disconnected") and not device.ever_connected:
        return "waiting for device"
    return state


class SimulatedSource(DeviceSource):
    """A simulated glove (``vhand_live.devices.sim``) behind a pty, read by the real driver.

    Parameters
    ----------
    pose_at : callable ``t_s -> HandPose`` giving the pose the simulated hand makes at time
        ``t_s`` (seconds since the simulation started).
    """

    def __init__(
        self,
        driver: str,
        pose_at: Callable[[float], HandPose],
        *,
        rate_hz: float,
        stats: DaemonStats,
        rlog: RateLimitedLog,
        **kwargs: Any,
    ) -> None:
        super().__init__(driver, "", stats=stats, rlog=rlog, label=f"sim:{driver}", **kwargs)
        self.pose_at = pose_at
        self.rate_hz = rate_hz
        self.sim: SimulatedGlove | None = None

    def prepare(self) -> None:
        if self.sim is None:
            with _part("vhand_live.devices.sim"):
                from vhand_live.devices.sim import SimulatedGlove
            # the simulated firmware speaks the data format the driver is told to read
            self.sim = SimulatedGlove(
                self.driver,
                pose_source=self.pose_at,
                rate_hz=self.rate_hz,
                **self._options.simulator,
            )
            self.url = self.sim.port_path  # known before the glove is plugged in
        try:
            # the driver checks the options before the simulator's thread sends a byte
            super().prepare()
        except BaseException:
            self.sim.stop()
            self.sim = None
            raise

    def start(self, pipeline: Pipeline) -> None:
        self.prepare()
        assert self.sim is not None
        device, self._prepared = self._prepared, None
        try:
            self.sim.start()
            self._start_device(device, pipeline)
        except BaseException:
            self.sim.stop()
            raise

    def stop(self) -> None:
        super().stop()
        if self.sim is not None:
            self.sim.stop()

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        out["simulated"] = True
        return out


# ------------------------------------------------------------------------------------ playback
class PlaybackSource(Source):
    """Poses played in real time: frame ``i`` is submitted at ``times_s[i] / speed``.

    A two-hand playback (``poses`` a ``{"right": batch, "left": batch}`` map) plays both hands
    from one clock: :meth:`start_hands` gives it a pipeline per hand, and each frame goes to
    both with the same stamp, the right first, so a subscriber sees the two poses of one
    instant (and the ``hands`` message after the second carries both). Started with one
    pipeline (:meth:`start`) it plays that pipeline's hand of the pair.

    Parameters
    ----------
    times_s : (N,) increasing frame times, seconds from the start.
    poses : N poses, or a map of one or two hands to N poses each.
    loop : start again after the last frame (a single pose is then held at ``hold_fps``).
    """

    def __init__(
        self,
        name: str,
        times_s: FloatArray,
        poses: HandPose | Mapping[Hand, HandPose],
        *,
        loop: bool = True,
        speed: float = 1.0,
        hold_fps: float = 30.0,
    ) -> None:
        super().__init__()
        hand_poses = dict(poses) if isinstance(poses, Mapping) else {poses.hand: poses}
        if not hand_poses or not set(hand_poses) <= set(HANDS):
            raise ConfigError(
                f"playback {name}: poses of the right and/or left hand, got {sorted(hand_poses)}"
            )
        times = np.asarray(times_s, dtype=np.float64)
        for batch in hand_poses.values():
            if times.ndim != 1 or times.shape[0] != len(batch) or times.shape[0] == 0:
                raise ConfigError(
                    f"playback {name}: need one time per pose, got {times.shape} times for "
                    f"{len(batch)} poses"
                )
        if np.any(np.diff(times) < 0):
            raise ConfigError(f"playback {name}: frame times must not decrease")
        if speed <= 0:
            raise ConfigError(f"playback {name}: speed must be > 0, got {speed}")
        self.label = f"playback:{name}"
        self.times_s = times - times[0]
        self.hand_poses: dict[Hand, HandPose] = {h: hand_poses[h] for h in HANDS if h in hand_poses}
        self.poses = next(iter(self.hand_poses.values()))  # the first hand's (right of a pair)
        self.loop = loop
        self.speed = speed
        self.hold_period_s = 1.0 / hold_fps
        self.frames_played = 0
        # pipeline -> the poses it is given; replaced whole (never mutated) so that the playing
        # thread reads one consistent set while a hand is detached
        self._targets: tuple[tuple[Pipeline, HandPose], ...] = ()

    @property
    def hands(self) -> tuple[Hand, ...]:
        """The hands this playback holds: one, or ``("right", "left")``."""
        return tuple(self.hand_poses)

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1]) / self.speed

    @property
    def playing_hands(self) -> tuple[Hand, ...]:
        """The hands of the pipelines it feeds."""
        return tuple(pipeline.hand for pipeline, _ in self._targets)

    def start(self, pipeline: Pipeline) -> None:
        self.start_hands({pipeline.hand: pipeline})

    def start_hands(self, pipelines: Mapping[Hand, Pipeline]) -> None:
        """Play into one pipeline per hand from one clock: each hand its own poses (one hand's
        poses alone go to the one pipeline, mirrored to its hand if need be)."""
        if len(pipelines) > 1 and set(pipelines) != set(self.hand_poses):
            raise ConfigError(
                f"{self.label} holds the {' and '.join(self.hand_poses)} hand; it cannot play "
                f"into the {' and '.join(pipelines)} hands"
            )
        targets = []
        for hand, pipeline in pipelines.items():
            poses = self.hand_poses.get(hand, self.poses)
            targets.append((pipeline, poses))
        self._targets = tuple(targets)
        self.state = "connected"
        self._thread = threading.Thread(target=self._run, name="vhand-playback", daemon=True)
        self._thread.start()

    def detach(self, hand: Hand) -> None:
        """Stop feeding ``hand``'s pipeline (another source takes that hand over); the other
        hand plays on."""
        self._targets = tuple(t for t in self._targets if t[0].hand != hand)

    def _run(self) -> None:
        n = len(self.times_s)
        # a single pose or a zero-length animation is held: resubmitted at hold_fps
        period = self.duration_s + self.hold_period_s if n > 1 else self.hold_period_s
        t_start = time.monotonic()
        cycle = 0
        while not self._stop.is_set():
            for i in range(n):
                due = t_start + cycle * period + float(self.times_s[i]) / self.speed
                if self._stop.wait(max(0.0, due - time.monotonic())):
                    return
                stamp = time.time()  # one instant for every hand of the frame
                for pipeline, poses in self._targets:
                    try:
                        pipeline.submit_pose(stamp, poses[i], self.label)
                    except Exception as exc:  # a bug on one frame must not stop the playback
                        internal_error(pipeline.stats, pipeline.rlog, self.label, exc)
                self.frames_played += 1
            if not self.loop:
                self.state = "finished"
                return
            cycle += 1

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        out.update(frames=len(self.times_s), played=self.frames_played, loop=self.loop)
        if len(self.hand_poses) > 1:
            out["hands"] = list(self.playing_hands)
        return out
