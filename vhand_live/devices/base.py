"""The device contract: one base class owns the read loop; drivers implement the minimum.

A :class:`Device` runs one reader thread that opens its link, reads with a short blocking
timeout (no sleeping, no batching: a sample is handed on as soon as its last byte arrives),
cuts the bytes into frames with a pure :class:`~vhand_live.devices.framing.Framer`, decodes
each frame into raw channels, stamps it with the time of its first byte and hands it to the
callback (or to an internal queue read by :meth:`Device.samples`). When the link fails it
reports ``"disconnected"``, and reopens it with exponential backoff; a watchdog resets a link
that stays silent (the VRPN serial state machine: RESETTING -> SYNCING -> READING,
glove_protocols.md section 5).

A driver subclass provides:

- the link: :class:`SerialDevice` (pyserial ``serial_for_url``) or its own ``_open_link`` /
  ``_read_link`` / ``_write_link`` / ``_close_link`` (the HID driver);
- ``channel_names`` and ``_make_framer()``;
- ``_decode(frame) -> (channels, flags) | None`` (``None``: a reply that is not a sample;
  raise :class:`~vhand_live.errors.ProtocolError` for a bad frame);
- optionally ``_on_connected()`` (send a start command), ``_after_frame()`` (the LucidGloves
  reply line) and ``_on_idle()`` (re-poll).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import queue
import select
import threading
import time
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
from numpy.typing import NDArray

from vhand_live.devices.framing import Frame, Framer
from vhand_live.devices.options import CheckedOptions, Option, check_options
from vhand_live.errors import ConfigError, DeviceError, DeviceTimeout, ProtocolError
from vhand_live.rate_limited_log import RateLimitedLog

if TYPE_CHECKING:  # the calibration layer sits above the device contract; typing only
    from vhand_live.devices.calibration import Calibration

log = logging.getLogger(__name__)

DeviceState = Literal["connecting", "connected", "disconnected", "stopped"]
# while a link keeps failing to open, remind the log this often (the first failure logs at once)
OPEN_RETRY_LOG_S = 30.0
FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True, eq=False)
class GloveSample:
    """One sample of raw channels from a glove.

    Attributes
    ----------
    t_s : float
        ``time.time()`` when the first byte of the sample arrived (seconds since the epoch).
    channels : (C,) float64
        Raw channel values in device units (counts); NaN for a channel this sample lacks.
    names : tuple of C str
        Channel names, the driver's ``channel_names``.
    flags : dict
        Buttons, gestures and status bits (``bool``), named by the driver.
    raw : bytes
        The frame's bytes as received (without line terminator).
    seq : int
        Per-device sample counter, starting at 0.
    driver : str
        Registry name of the driver that produced it.
    """

    t_s: float
    channels: FloatArray
    names: tuple[str, ...]
    flags: dict[str, bool] = field(default_factory=dict)
    raw: bytes = b""
    seq: int = 0
    driver: str = ""

    def channel(self, name: str) -> float:
        """One channel's value by name."""
        try:
            return float(self.channels[self.names.index(name)])
        except ValueError:
            raise KeyError(f"no channel {name!r}; channels: {', '.join(self.names)}") from None


_CORE_COUNTS = frozenset({"samples", "reconnects", "link_errors", "decode_errors"})
SampleCallback = Callable[[GloveSample], None]
StateCallback = Callable[[DeviceState], None]


class Device(ABC):
    """A glove: a link plus a protocol, read by one thread.

    Parameters
    ----------
    url : str
        Where the device is: a serial URL for pyserial's ``serial_for_url`` (``/dev/ttyUSB0``,
        a pty path, ``loop://``, ``socket://host:port``, ``rfc2217://host:port``) or ``hid://...``
        for HID drivers.
    reconnect : bool
        Reopen the link after a failure (default); ``False`` stops the device instead.
    backoff_initial_s, backoff_max_s : float
        Delay before the first reopen attempt, doubled per failure up to the maximum. The
        maximum bounds the time from a replug to the reconnect.
    watchdog_s : float
        A connected link silent for this long is reset (counted as a reconnect); 0 disables.
    read_timeout_s : float
        Blocking read timeout; bounds how fast :meth:`stop` returns, not the latency.
    queue_size : int
        Samples kept for :meth:`samples` when no callback is given (oldest dropped).
    """

    driver_name: ClassVar[str] = ""

    # ------------------------------------------------------------------ what the glove is
    # A driver class is the one home of its glove's knowledge (issue: one home per piece of
    # knowledge): the options it takes, the channels they give, its default calibration, the
    # USB ids and port names that identify it, and its simulated firmware.
    option_specs: ClassVar[Mapping[str, Option]] = {
        "reconnect": Option(bool, "reopen the link after a failure"),
        "backoff_initial_s": Option(float, "first reopen delay (s)", minimum=1e-3),
        "backoff_max_s": Option(float, "largest reopen delay (s)", minimum=1e-3),
        "watchdog_s": Option(float, "reset a link silent this long (s); 0 disables", minimum=0),
        "read_timeout_s": Option(float, "blocking read timeout (s)", minimum=1e-3),
        "queue_size": Option(int, "samples kept without a callback", minimum=1),
    }
    usb_ids: ClassVar[Mapping[tuple[int, int], str]] = {}
    """(vendor id, product id) of serial bridges this glove uses -> what the id is."""
    port_names: ClassVar[Mapping[str, str]] = {}
    """Lower-case text in a port's description or path that names this glove -> what it is."""
    simulator: ClassVar[str | None] = None
    """``"module:Class"`` of the glove's simulated firmware (a ``SimProtocol``), or None."""

    @classmethod
    def check_options(cls, options: Mapping[str, Any], prefix: str = "") -> CheckedOptions:
        """Validate a configuration's option table and split it by the part that reads it.

        Raises :class:`ConfigError` naming ``prefix + key`` for an unknown key or a bad value.
        """
        return check_options(cls.option_specs, options, driver=cls.driver_name, prefix=prefix)

    @classmethod
    def channel_names_for(cls, options: Mapping[str, Any]) -> tuple[str, ...]:
        """The channels a device of this class sends when configured with ``options``."""
        raise ConfigError(f"driver {cls.driver_name!r} does not list its channels")

    @classmethod
    def default_calibration(cls, options: Mapping[str, Any]) -> Calibration:
        """The calibration used when no profile is configured (``options``: the calibration
        options of :meth:`check_options`)."""
        raise ConfigError(
            f"no default calibration for driver {cls.driver_name!r}; run `vhand calibrate` "
            "to make a profile"
        )

    @classmethod
    def calibration_options_for(cls, channel_names: tuple[str, ...]) -> dict[str, Any]:
        """Calibration options implied by the channels a connected device sends (a glove that
        reports its own sensor count); ``{}`` for drivers whose options fix their channels."""
        return {}

    @classmethod
    def simulator_class(cls) -> type:
        """The simulated firmware of this glove, a ``SimProtocol`` subclass (imported on first
        use)."""
        if cls.simulator is None:
            raise ConfigError(f"driver {cls.driver_name!r} has no simulated glove")
        import importlib

        module_name, _, class_name = cls.simulator.partition(":")
        try:
            return getattr(importlib.import_module(module_name), class_name)
        except (ImportError, AttributeError) as exc:
            raise ConfigError(
                f"driver {cls.driver_name!r}: cannot load its simulator {cls.simulator!r}: {exc}"
            ) from None

    @classmethod
    def recognise_port(cls, vid: int | None, pid: int | None, text: str) -> str | None:
        """Why a serial port is this glove (its USB id or name), or None."""
        if vid is not None and pid is not None and (vid, pid) in cls.usb_ids:
            return cls.usb_ids[(vid, pid)]
        lowered = text.lower()
        return next((why for name, why in cls.port_names.items() if name in lowered), None)

    def __init__(
        self,
        url: str,
        *,
        reconnect: bool = True,
        backoff_initial_s: float = 0.05,
        backoff_max_s: float = 0.4,
        watchdog_s: float = 2.0,
        read_timeout_s: float = 0.05,
        queue_size: int = 1024,
    ) -> None:
        if backoff_initial_s <= 0 or backoff_max_s < backoff_initial_s:
            raise DeviceError(
                f"need 0 < backoff_initial_s <= backoff_max_s, got {backoff_initial_s}, "
                f"{backoff_max_s}"
            )
        self.url = url
        self.reconnect = reconnect
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.watchdog_s = watchdog_s
        self.read_timeout_s = read_timeout_s
        self._queue: queue.Queue[GloveSample] = queue.Queue(maxsize=queue_size)
        self._on_sample: SampleCallback | None = None
        self._on_state: StateCallback | None = None
        self._state: DeviceState = "disconnected"
        self._state_cond = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._write_lock = threading.Lock()
        self._framer: Framer = self._make_framer()
        self._seq = 0
        self._counts = {"samples": 0, "reconnects": 0, "link_errors": 0, "decode_errors": 0}
        self._framer_bad_base = 0
        self._framer_resync_base = 0
        self.last_error: str | None = None
        self.ever_connected = False  # False until the link first opens (status: still waiting)
        # a glove streams at up to 500 samples/s: one report per second per kind of fault
        self._rlog = RateLimitedLog(log, period_s=1.0)
        self._open_failing_since: float | None = None  # monotonic time of the first failure
        self._open_logged_at = 0.0

    # ------------------------------------------------------------------ driver hooks
    @property
    @abstractmethod
    def channel_names(self) -> tuple[str, ...]:
        """Names of the channels every sample carries, in order."""

    @abstractmethod
    def _make_framer(self) -> Framer:
        """A fresh framer for this protocol."""

    @abstractmethod
    def _decode(self, frame: Frame) -> tuple[FloatArray, dict[str, bool]] | None:
        """Channels and flags of one frame; ``None`` for a non-sample reply.

        Raise :class:`ProtocolError` for a malformed frame (it is counted and dropped).
        """

    @abstractmethod
    def _open_link(self) -> None:
        """Open the transport; raise ``OSError``/:class:`DeviceError` when it cannot."""

    @abstractmethod
    def _read_link(self, timeout_s: float) -> bytes:
        """Block up to ``timeout_s`` for bytes; ``b""`` on timeout; raise on a dead link."""

    @abstractmethod
    def _write_link(self, data: bytes) -> None:
        """Write bytes to the open transport."""

    @abstractmethod
    def _close_link(self) -> None:
        """Close the transport (must not raise)."""

    def _on_connected(self) -> None:  # noqa: B027 - optional hook
        """Called on the reader thread after each (re)open: send start commands here."""

    def _after_frame(self, frame: Frame, sample: GloveSample | None) -> None:  # noqa: B027
        """Called after every frame, good or bad (``sample`` is ``None`` for a bad one)."""

    def _on_idle(self) -> None:  # noqa: B027 - optional hook
        """Called when a read timed out with no bytes."""

    # ------------------------------------------------------------------ public API
    @property
    def state(self) -> DeviceState:
        """``"connecting"``, ``"connected"``, ``"disconnected"`` or ``"stopped"``."""
        return self._state

    @property
    def counters(self) -> dict[str, int]:
        """Counters since creation: samples, bad_frames, resyncs, reconnects (and errors)."""
        return {
            "samples": self._counts["samples"],
            "bad_frames": self._framer_bad_base
            + self._framer.bad_frames
            + self._counts["decode_errors"],
            "resyncs": self._framer_resync_base + self._framer.resyncs,
            "reconnects": self._counts["reconnects"],
            "link_errors": self._counts["link_errors"],
            **{k: v for k, v in self._counts.items() if k not in _CORE_COUNTS},
        }

    def _count(self, name: str, n: int = 1) -> None:
        """Add to a driver-specific counter (shown in :attr:`counters`)."""
        self._counts[name] = self._counts.get(name, 0) + n

    def start(
        self, on_sample: SampleCallback | None = None, on_state: StateCallback | None = None
    ) -> Device:
        """Start the reader thread. Without ``on_sample``, read samples with :meth:`samples`.

        ``on_sample`` runs on the reader thread: keep it short (hand the sample to a queue or
        a socket). ``on_state`` is called with each new state.
        """
        if self._thread is not None:
            raise DeviceError(f"{self.driver_name} device {self.url!r} is already started")
        self._on_sample = on_sample
        self._on_state = on_state
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._run, name=f"vhand-{self.driver_name}-reader", daemon=True
        )
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the reader thread and close the link."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        self._set_state("stopped")

    def __enter__(self) -> Device:
        if self._thread is None:
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def wait_state(self, state: DeviceState, timeout_s: float) -> bool:
        """Block until the device reaches ``state``; ``False`` on timeout."""
        with self._state_cond:
            return self._state_cond.wait_for(lambda: self._state == state, timeout_s)

    def read_sample(self, timeout_s: float) -> GloveSample:
        """The next queued sample (only when started without a callback)."""
        try:
            return self._queue.get(timeout=timeout_s)
        except queue.Empty:
            raise DeviceTimeout(
                f"no sample from {self.driver_name} at {self.url!r} within {timeout_s} s "
                f"(state {self._state})"
            ) from None

    def samples(self, timeout_s: float | None = None) -> Iterator[GloveSample]:
        """Iterate over samples until stopped; ``timeout_s`` ends it after a silent gap."""
        while not self._stop.is_set() or not self._queue.empty():
            try:
                yield self._queue.get(timeout=timeout_s if timeout_s is not None else 0.1)
            except queue.Empty:
                if timeout_s is not None:
                    return

    def send(self, data: bytes) -> None:
        """Write raw bytes to the device (thread-safe); :class:`DeviceError` if not connected."""
        if self._state != "connected":
            raise DeviceError(f"{self.driver_name} at {self.url!r} is not connected")
        self._write(data)

    def _write(self, data: bytes) -> None:
        with self._write_lock:
            self._write_link(data)

    # ------------------------------------------------------------------ read loop
    def _set_state(self, state: DeviceState) -> None:
        with self._state_cond:
            if self._state == state:
                return
            self._state = state
            self._state_cond.notify_all()
        # while the link keeps failing to open, the retries are reported by
        # _report_open_failure (at most every OPEN_RETRY_LOG_S), not once per attempt
        retrying = self._open_failing_since is not None and state in ("connecting", "disconnected")
        log.log(
            logging.DEBUG if retrying else logging.INFO,
            "%s %s: %s",
            self.driver_name,
            self.url,
            state,
        )
        if self._on_state is not None:
            try:
                self._on_state(state)
            except Exception:  # a subscriber's bug must not kill the reader
                log.exception("state callback failed")

    def _run(self) -> None:
        backoff = self.backoff_initial_s
        first = True
        while not self._stop.is_set():
            self._set_state("connecting")
            try:
                self._open_link()
            except Exception as exc:  # the reader thread must survive any transport's failure
                known = isinstance(exc, (OSError, DeviceError))
                self.last_error = str(exc) if known else f"{type(exc).__name__}: {exc}"
                self._report_open_failure()
                self._set_state("disconnected")
                if not self.reconnect:
                    break
                self._stop.wait(backoff)
                backoff = min(backoff * 2, self.backoff_max_s)
                continue
            if not first:
                self._counts["reconnects"] += 1
            first = False
            if self._open_failing_since is not None:
                log.warning("%s: %s is open", self.driver_name, self.url)
                self._open_failing_since = None
            self.ever_connected = True
            backoff = self.backoff_initial_s
            self._reset_framer()
            self._set_state("connected")
            try:
                self._on_connected()
                self._read_until_failure()
            except (OSError, DeviceError) as exc:
                self._counts["link_errors"] += 1
                self.last_error = str(exc)
                self._rlog.warning("link", "%s link lost: %s", self.url, exc)
            except Exception:  # a driver bug: log it, count it, reopen rather than die
                self._counts["link_errors"] += 1
                self.last_error = "internal error (see log)"
                log.exception("%s: reader failed", self.url)
            finally:
                with self._write_lock:
                    self._close_link()
            if self._stop.is_set():
                break
            self._set_state("disconnected")
            if not self.reconnect:
                break
            self._stop.wait(backoff)
        self._set_state("stopped" if self._stop.is_set() else "disconnected")

    def _report_open_failure(self) -> None:
        """One clear line when the link first fails to open, then a reminder at most every
        :data:`OPEN_RETRY_LOG_S` while it keeps failing (a lab plugs the glove in later; the
        reader keeps trying at the backoff rate meanwhile)."""
        now = time.monotonic()
        if self._open_failing_since is None:
            self._open_failing_since = self._open_logged_at = now
            log.warning(
                "%s: cannot open %s: %s; waiting for the device (`vhand devices` lists the "
                "gloves and ports it finds)",
                self.driver_name,
                self.url,
                self.last_error,
            )
        elif now - self._open_logged_at >= OPEN_RETRY_LOG_S:
            self._open_logged_at = now
            log.warning(
                "%s: still waiting for %s (%.0f s): %s",
                self.driver_name,
                self.url,
                now - self._open_failing_since,
                self.last_error,
            )

    def _reset_framer(self) -> None:
        self._framer_bad_base += self._framer.bad_frames
        self._framer_resync_base += self._framer.resyncs
        self._framer = self._make_framer()

    def _read_until_failure(self) -> None:
        last_data = time.monotonic()
        while not self._stop.is_set():
            data = self._read_link(self.read_timeout_s)
            if not data:
                if self.watchdog_s and time.monotonic() - last_data > self.watchdog_s:
                    raise DeviceTimeout(f"no data for {self.watchdog_s} s; resetting the link")
                self._on_idle()
                continue
            t_s = time.time()
            last_data = time.monotonic()
            for frame in self._framer.feed(data, t_s):
                self._handle_frame(frame)

    def _handle_frame(self, frame: Frame) -> None:
        try:
            decoded = self._decode(frame)
        except ProtocolError as exc:
            self._counts["decode_errors"] += 1
            self._rlog.warning("decode", "%s: dropped a bad frame: %s", self.driver_name, exc)
            self._after_frame(frame, None)
            return
        sample: GloveSample | None = None
        if decoded is not None:
            channels, flags = decoded
            sample = GloveSample(
                frame.t_s, channels, self.channel_names, flags, frame.data, self._seq,
                self.driver_name,
            )  # fmt: skip
            self._seq += 1
            self._counts["samples"] += 1
        self._after_frame(frame, sample)
        if sample is None:
            return
        if self._on_sample is not None:
            try:
                self._on_sample(sample)
            except Exception:
                log.exception("sample callback failed")
        else:
            while True:
                try:
                    self._queue.put_nowait(sample)
                    break
                except queue.Full:
                    with contextlib.suppress(queue.Empty):
                        self._queue.get_nowait()


# errors of a read that found nothing after all (another reader, a signal): not a dead link
_RETRY_READ = frozenset({errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR})
READ_CHUNK = 4096


class SerialDevice(Device):
    """A device behind a pyserial URL (serial port, pty, ``loop://``, ``socket://``, ...).

    ``baudrate`` defaults to the class's protocol rate; ptys and sockets ignore it.

    A port with a file descriptor (a serial device or a pty) is read directly: one ``poll``
    and one ``read`` of whatever has arrived, where pyserial's ``read(1)``, ``in_waiting``
    and ``read(n)`` cost two ``select`` calls, two reads and an ``ioctl`` per sample (a 241-byte
    line from a pty: ~22 us of the reader thread's CPU against ~8 us). Other URLs go through
    pyserial.
    """

    default_baudrate: ClassVar[int] = 115200
    option_specs: ClassVar[Mapping[str, Option]] = {
        **Device.option_specs,
        "baudrate": Option(int, "serial rate (default: the protocol's)", minimum=1),
    }

    def __init__(self, url: str, *, baudrate: int | None = None, **kwargs: Any) -> None:
        self.baudrate = baudrate or self.default_baudrate
        self._serial: Any = None
        self._fd: int | None = None  # the open port's descriptor, read directly (see above)
        self._poller: select.poll | None = None
        super().__init__(url, **kwargs)

    def _open_link(self) -> None:
        import serial

        # A write must not block the reader forever on a wedged port; rfc2217:// cannot
        # bound writes (pyserial raises NotImplementedError), so it goes without.
        options: dict[str, Any] = {"baudrate": self.baudrate, "timeout": self.read_timeout_s}
        if not self.url.startswith("rfc2217://"):
            options["write_timeout"] = 1.0
        try:
            if options.get("write_timeout") is None:
                with warnings.catch_warnings():
                    # pyserial's rfc2217 client still calls Thread.setDaemon() and setName().
                    warnings.filterwarnings("ignore", "set(Daemon|Name)", DeprecationWarning)
                    self._serial = serial.serial_for_url(self.url, **options)
            else:
                self._serial = serial.serial_for_url(self.url, **options)
        except serial.SerialException as exc:
            raise DeviceError(str(exc)) from None
        fd = getattr(self._serial, "fd", None)  # pyserial's POSIX port; URL handlers have none
        if isinstance(fd, int) and os.name == "posix":
            self._poller = select.poll()
            self._poller.register(fd, select.POLLIN | select.POLLPRI)
            self._fd = fd

    def _read_link(self, timeout_s: float) -> bytes:
        import serial

        if self._fd is not None and self._poller is not None:
            return self._read_fd(self._fd, self._poller, timeout_s)
        ser = self._serial
        try:
            first = ser.read(1)
            if not first:
                return b""
            waiting = ser.in_waiting
            return bytes(first + ser.read(waiting)) if waiting else bytes(first)
        except serial.SerialException as exc:
            raise DeviceError(str(exc)) from None

    @staticmethod
    def _read_fd(fd: int, poller: select.poll, timeout_s: float) -> bytes:
        """What has arrived on ``fd`` within ``timeout_s``; raises :class:`DeviceError` for a
        port that went away (the pty's other end closed: EIO, or ready with nothing to read,
        as pyserial reports it)."""
        try:
            if not poller.poll(max(1, int(timeout_s * 1000))):
                return b""
            data = os.read(fd, READ_CHUNK)
        except OSError as exc:
            if exc.errno in _RETRY_READ:
                return b""
            raise DeviceError(f"read failed: {exc}") from None
        if not data:
            raise DeviceError(
                "device reports readiness to read but returned no data (device disconnected?)"
            )
        return data

    def _write_link(self, data: bytes) -> None:
        import serial

        if self._serial is None:
            raise DeviceError(f"{self.url!r} is not open")
        try:
            self._serial.write(data)
        except serial.SerialException as exc:
            raise DeviceError(str(exc)) from None

    def _close_link(self) -> None:
        ser, self._serial = self._serial, None
        self._fd = self._poller = None
        if ser is not None:
            with contextlib.suppress(Exception):
                ser.close()
