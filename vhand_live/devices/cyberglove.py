"""CyberGlove I/II/III serial driver (8-bit poll and stream modes) and its pure frame codec.

Wire format (glove_protocols.md section 2): 115200 8N1, raw. ``G`` polls one sample, answered
by ``'G'``, N sensor bytes, an optional 5-byte timestamp, an optional status byte and the
terminator ``0x00``; ``S`` starts streaming the same frames with header ``'S'``; ``^C`` (0x03)
stops. Sensor bytes are 1..255, never 0; normalised as (v - 1) / 254. Error replies ``e s``
(sample error) and ``e g`` (glove unplugged) can precede the terminator. Status byte bits:
0 glove plugged in, 1 wrist switch, 2 light.

The parser infers the optional parts from the frame length (N, N + 1, N + 5 or N + 6 bytes
after the header), so it works whichever the glove was configured with.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Final, Literal

import numpy as np

from vhand_live.devices.base import FloatArray, SerialDevice
from vhand_live.devices.defaults import CYBERGLOVE_18, CYBERGLOVE_22
from vhand_live.devices.framing import Frame, Framer, TerminatedPacketFramer
from vhand_live.errors import DeviceError, ProtocolError

STATUS_PLUGGED: Final = 0x01
STATUS_WRIST_SWITCH: Final = 0x02
STATUS_LIGHT: Final = 0x04
STOP_STREAM: Final = b"\x03"
TIMESTAMP_BYTES: Final = 5
FLAG_NAMES: Final = (
    "glove_plugged", "wrist_switch", "light", "has_status", "sample_error", "glove_unplugged",
)  # fmt: skip


def format_sensor_bytes(u: Sequence[float] | FloatArray) -> bytes:
    """Sensor bytes for normalised readings in [0, 1] (1..255, never the terminator 0)."""
    arr = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
    return bytes((1 + np.rint(arr * 254)).astype(np.uint8).tolist())


def format_frame(
    header: bytes, sensor_bytes: bytes, *, timestamp: bytes | None = None, status: int | None = None
) -> bytes:
    """One frame: header, sensors, [timestamp], [status], terminator."""
    status_byte = bytes([status]) if status is not None else b""
    return header + sensor_bytes + (timestamp or b"") + status_byte + b"\x00"


def _is_error_reply(unit: bytes) -> bool:
    body = unit[1:].replace(b" ", b"") if unit[:1] in b"SG" else unit.replace(b" ", b"")
    return body in (b"es", b"eg")


def parse_frame(frame: bytes, sensors: int) -> tuple[FloatArray, dict[str, bool]]:
    """Raw sensor bytes (1..255) and flags of one terminated frame (terminator removed).

    Raises :class:`ProtocolError` for a wrong length, a wrong header or a zero byte.
    Error replies give NaN channels with ``sample_error`` / ``glove_unplugged`` set.
    """
    flags = dict.fromkeys(FLAG_NAMES, False)
    if _is_error_reply(frame):
        kind = frame.replace(b" ", b"")[-1:]
        flags["sample_error" if kind == b"s" else "glove_unplugged"] = True
        return np.full(sensors, np.nan), flags
    if frame[:1] not in (b"S", b"G"):
        raise ProtocolError(f"CyberGlove frame must start with 'S' or 'G', got {frame[:1]!r}")
    extra = len(frame) - 1 - sensors
    if extra not in (0, 1, TIMESTAMP_BYTES, TIMESTAMP_BYTES + 1):
        raise ProtocolError(
            f"CyberGlove frame for {sensors} sensors must have {sensors}, {sensors + 1}, "
            f"{sensors + 5} or {sensors + 6} bytes after the header, got {len(frame) - 1}"
        )
    body = frame[1 : 1 + sensors]
    if 0 in body:
        raise ProtocolError("CyberGlove sensor bytes are 1..255; got a 0 inside a frame")
    if extra in (1, TIMESTAMP_BYTES + 1):
        status = frame[-1]
        flags["has_status"] = True
        flags["glove_plugged"] = bool(status & STATUS_PLUGGED)
        flags["wrist_switch"] = bool(status & STATUS_WRIST_SWITCH)
        flags["light"] = bool(status & STATUS_LIGHT)
    return np.frombuffer(body, dtype=np.uint8).astype(np.float64), flags


def make_framer(sensors: int) -> TerminatedPacketFramer:
    """The framer for a glove of ``sensors`` sensors (all optional-part combinations)."""
    lengths = tuple(1 + sensors + extra for extra in (0, 1, TIMESTAMP_BYTES, TIMESTAMP_BYTES + 1))
    return TerminatedPacketFramer(b"SG", lengths, accept_short=_is_error_reply)


class CyberGlove(SerialDevice):
    """CyberGlove with 18 or 22 sensors, streaming (``S``) or polled (``G``).

    Parameters
    ----------
    url : str
        Serial URL.
    sensors : int
        18 or 22.
    mode : ``"stream"`` or ``"poll"``
        Stream: send ``^C`` then ``S`` on connect. Poll: send ``G`` and a new ``G`` after each
        reply (and again when a reply is overdue).
    **kwargs
        :class:`~vhand_live.devices.base.Device` options.
    """

    driver_name = "cyberglove"
    default_baudrate = 115200

    def __init__(
        self,
        url: str,
        *,
        sensors: int = 22,
        mode: Literal["stream", "poll"] = "stream",
        **kwargs: Any,
    ) -> None:
        if sensors not in (18, 22):
            raise DeviceError(f"CyberGlove has 18 or 22 sensors, got {sensors}")
        if mode not in ("stream", "poll"):
            raise DeviceError(f"CyberGlove mode must be 'stream' or 'poll', got {mode!r}")
        self.sensors = sensors
        self.mode = mode
        self._names = CYBERGLOVE_18 if sensors == 18 else CYBERGLOVE_22
        super().__init__(url, **kwargs)

    @property
    def channel_names(self) -> tuple[str, ...]:
        return self._names

    def _make_framer(self) -> Framer:
        return make_framer(self.sensors)

    def _decode(self, frame: Frame) -> tuple[FloatArray, dict[str, bool]] | None:
        if _is_error_reply(frame.data):
            # Not a sample: count it, so that a glove unplugged from its box is visible.
            self._count("device_errors")
            self._rlog.warning("error", "CyberGlove error reply %r", frame.data)
            return None
        return parse_frame(frame.data, self.sensors)

    def _on_connected(self) -> None:
        self._write(STOP_STREAM)
        self._write(b"S" if self.mode == "stream" else b"G")

    def _after_frame(self, frame: Frame, sample: object) -> None:
        if self.mode == "poll":
            self._write(b"G")

    def _on_idle(self) -> None:
        # A poll reply lost to line noise would stall the poll loop: ask again.
        if self.mode == "poll":
            self._write(b"G")

    def stop_stream(self) -> None:
        """Send ``^C`` (the device keeps reading; useful before issuing queries)."""
        self.send(STOP_STREAM)
