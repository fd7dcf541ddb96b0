"""Glove-side wire behaviour of the simulated gloves: what each firmware sends and answers.

A protocol turns joint angles into the exact bytes of its format (through the sensor models of
:mod:`vhand_live.devices.sim.sensors`), answers host commands, and makes realistic faults.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable
from typing import Literal

import numpy as np
from numpy.typing import NDArray

import vhand_live.devices.cyberglove as cg
import vhand_live.devices.fivedt as fivedt
import vhand_live.devices.lucidgloves as lg
import vhand_live.devices.sim.sensors as sensors
from vhand_live.errors import ConfigError

FloatArray = NDArray[np.float64]
AnglesNow = Callable[[], FloatArray]


def _check_span(span: tuple[float, float]) -> tuple[float, float]:
    lo, hi = float(span[0]), float(span[1])
    if not 0.0 <= lo < hi <= 1.0:
        raise ConfigError(f"span must satisfy 0 <= lo < hi <= 1, got {span}")
    return lo, hi


def _in_span(u: FloatArray, span: tuple[float, float]) -> FloatArray:
    """Normalised readings squeezed into the part ``span`` of the range the sensors use."""
    lo, hi = span
    return lo + np.asarray(u, dtype=np.float64) * (hi - lo)


class SimProtocol:
    """Base: a streaming glove that ignores the host."""

    default_rate_hz = 100.0
    lockstep = False

    def __init__(self) -> None:
        self.streaming = True
        self.host_lines: list[bytes] = []

    def encode(self, angles_deg: FloatArray) -> bytes:
        """The bytes of one sample for a pose ``(24,)``."""
        raise NotImplementedError

    def on_host(self, data: bytes, angles_now: AnglesNow) -> tuple[bytes, int]:
        """React to host bytes: (bytes to send at once, number of host lines completed)."""
        return b"", 0

    def garbage(self, rng: random.Random) -> bytes:
        """Line noise: bytes that are no valid frame (ending where the format resyncs)."""
        return bytes(rng.randrange(0x80, 0x100) for _ in range(rng.randrange(5, 40)))

    def truncated(self, frame: bytes) -> bytes:
        """A frame cut short (the rest lost), without its terminator."""
        return frame[: max(1, len(frame) // 2)]


class LucidGlovesSim(SimProtocol):
    """LucidGloves firmware: one alpha (or legacy) line per loop, lock-step with the host."""

    default_rate_hz = 200.0

    def __init__(
        self,
        *,
        analog_max: int = 4095,
        encoding: str = "alpha",
        per_joint: bool = True,
        splay: bool = True,
        lockstep: bool = True,
        span: tuple[float, float] = (0.0, 1.0),
    ) -> None:
        super().__init__()
        if not 0.0 <= span[0] < span[1] <= 1.0:
            raise ConfigError(f"span must satisfy 0 <= lo < hi <= 1, got {span}")
        if encoding not in ("alpha", "legacy"):
            raise ConfigError(f"encoding must be 'alpha' or 'legacy', got {encoding!r}")
        self.analog_max = analog_max
        self.encoding = encoding
        self.per_joint = per_joint
        self.splay = splay
        self.lockstep = lockstep
        self.span = span  # the fraction of the ADC range the sensors use (no firmware ranging)
        self.force_feedback: dict[str, int] | None = None  # the servo values last written
        self.haptics: list[tuple[float, float, float]] = []
        self._host_buf = bytearray()

    def counts(self, angles_deg: FloatArray) -> dict[str, object]:
        """The integer readings for a pose (curls, joints, splay, trigger, flags)."""
        m = self.analog_max
        lo, hi = self.span
        v = sensors.lucidgloves_values(angles_deg)
        # every reading in one array (a line per loop at up to 1,000/s): round half to even,
        # as Python's round, to an ADC count
        readings = np.concatenate([v["curls"], *v["joints"], v["splay"]])
        counts = np.round((lo + readings * (hi - lo)) * m).astype(np.int64).tolist()
        curls, splay = counts[:5], counts[-5:]
        joints, at = [], 5
        for j in v["joints"]:
            joints.append(counts[at : at + len(j)])
            at += len(j)
        half = m // 2
        index = curls[1]
        # Firmware gestures (glove_protocols.md section 1): trigger = index > max/2,
        # grab = mean(index..pinky) > max/2, pinch = mean(thumb, index) > max/2;
        # P = (index - max/2) * 2, which reaches max + 1.
        flags = {
            "trigger_button": index > half,
            "grab": sum(curls[1:]) / 4 > half,
            "pinch": (curls[0] + curls[1]) / 2 > half,
        }
        trigger = max(0, (index - half) * 2)
        return {
            "curls": curls,
            "joints": joints,
            "splay": splay,
            "trigger": trigger,
            "flags": flags,
            "joystick": (half, half),
        }

    def encode(self, angles_deg: FloatArray) -> bytes:
        c = self.counts(angles_deg)
        if self.encoding == "legacy":
            return lg.format_legacy(c["curls"], c["joystick"], c["flags"])  # type: ignore[arg-type]
        return lg.format_alpha(
            c["curls"],  # type: ignore[arg-type]
            joints=c["joints"] if self.per_joint else None,  # type: ignore[arg-type]
            splay=c["splay"] if self.splay else None,  # type: ignore[arg-type]
            joystick=c["joystick"],  # type: ignore[arg-type]
            trigger=c["trigger"],  # type: ignore[arg-type]
            flags=c["flags"],  # type: ignore[arg-type]
        )

    def on_host(self, data: bytes, angles_now: AnglesNow) -> tuple[bytes, int]:
        self._host_buf += data
        lines = 0
        while (nl := self._host_buf.find(b"\n")) >= 0:
            line = bytes(self._host_buf[:nl])
            del self._host_buf[: nl + 1]
            lines += 1
            if line.strip():
                self.host_lines.append(line)
                self._host_command(line)
        if len(self._host_buf) > 1024:
            self._host_buf.clear()
        return b"", lines

    def _host_command(self, line: bytes) -> None:
        """Apply one host command line as the firmware does: it writes every servo from each
        command line, so a line without servo values releases them all."""
        ff = lg.parse_host_line(line)
        released = dict.fromkeys(lg.DIGIT_NAMES, 0)
        if self.encoding == "legacy":
            # the legacy firmware reads its host line as '&'-separated integers: an alpha
            # line reads as all zeros
            self.force_feedback = ff if ff is not None and b"&" in line else released
            return
        haptic = lg.parse_host_haptic(line)
        if ff is not None or haptic is not None:
            self.force_feedback = ff or released
        if haptic is not None:
            self.haptics.append(haptic)

    def garbage(self, rng: random.Random) -> bytes:
        noise = bytes(rng.choice(b"#$%@!?\x7f\x1b~QRSTUVWXYZ") for _ in range(rng.randrange(4, 30)))
        return noise + b"\n"


class CyberGloveSim(SimProtocol):
    """CyberGlove: answers ``G`` with one sample and ``?S`` with its sensor count, streams
    8-bit frames after ``S``, or (``mode="stream16"``, a CyberGlove III) 16-bit USB frames after
    ``1eu`` then ``1S``, until ``^c`` (the two ASCII characters; a 0x03 byte is no command).
    ``N<n>`` sets the number of sensors it samples (echo ``N 00``).

    ``reported_sensors`` is the count it answers to ``?S`` (default: its own; ``None``: it does
    not answer, like a glove without the query). ``enabled_sensors`` is how many it samples
    until an ``N`` command (default: all; fewer, the first ones in sensor order, is a glove left
    so by an earlier session). ``span`` is the part of the sensor range the sensors use (a
    glove that needs calibrating). ``prefix``: bytes put between the sync and the timestamp of
    16-bit frames (``b"1S"`` or ``b"e1S"``, as seen on real gloves).
    """

    default_rate_hz = 100.0
    # Host commands, longest first where one is a prefix of another (N takes one more byte).
    COMMANDS = (b"1eu", b"1S", b"?S", b"^c", b"G", b"S", b"N")

    def __init__(
        self,
        *,
        sensors: int = 22,
        status: bool = True,
        mode: str = "stream",
        reported_sensors: int | Literal["own"] | None = "own",
        enabled_sensors: int | None = None,
        span: tuple[float, float] = (0.0, 1.0),
        prefix: bytes = b"",
    ) -> None:
        super().__init__()
        self.span = _check_span(span)  # the fraction of the sensor range the sensors use
        if sensors not in (18, 22):
            raise ConfigError(f"CyberGlove has 18 or 22 sensors, got {sensors}")
        if mode not in ("stream", "poll", "stream16"):
            raise ConfigError(
                f"simulated CyberGlove mode must be stream, poll or stream16, got {mode!r}"
            )
        if mode == "stream16" and sensors != 22:
            raise ConfigError("the CyberGlove III USB stream carries 22 sensors")
        self.sensors = sensors
        self.status = status
        self.mode = mode
        self.reported_sensors = sensors if reported_sensors == "own" else reported_sensors
        self.enabled_sensors = sensors if enabled_sensors is None else enabled_sensors
        if not 1 <= self.enabled_sensors <= sensors:
            raise ConfigError(f"enabled_sensors must be 1..{sensors}, got {enabled_sensors}")
        self.prefix = prefix
        self.streaming = False
        self.usb_enabled = False
        self.wrist_switch = False
        self._host_buf = bytearray()
        self._frames16 = 0

    def _body(self, angles_deg: FloatArray) -> bytes:
        u = _in_span(sensors.cyberglove_values(angles_deg, self.sensors), self.span)
        return cg.format_sensor_bytes(u[: self.enabled_sensors])

    def _frame(self, header: bytes, angles_deg: FloatArray) -> bytes:
        status = None
        if self.status:
            status = cg.STATUS_PLUGGED | (cg.STATUS_WRIST_SWITCH if self.wrist_switch else 0)
        return cg.format_frame(header, self._body(angles_deg), status=status)

    def _frame16(self, angles_deg: FloatArray) -> bytes:
        u = _in_span(sensors.cyberglove_values(angles_deg, 22), self.span)
        values = cg.format_stream16_values(u)
        self._frames16 += 1
        return cg.format_stream16_frame(
            values, cg.format_stream16_timestamp(time.time(), self._frames16), self.prefix
        )

    def encode(self, angles_deg: FloatArray) -> bytes:
        if self.mode == "stream16":
            return self._frame16(angles_deg)
        return self._frame(b"S", angles_deg)

    def _command(self, command: bytes, angles_now: AnglesNow) -> bytes:
        if command == b"G":
            return self._frame(b"G", angles_now())
        if command == b"S":
            self.streaming = self.mode == "stream"
        elif command == b"^c":  # stops the stream
            self.streaming = False
        elif command == b"?S":
            if self.reported_sensors is not None:
                return cg.SENSOR_QUERY + bytes([self.reported_sensors]) + b"\x00"
        elif command == b"1eu":  # USB output on
            self.usb_enabled = True
        elif command == b"1S":
            self.streaming = self.mode == "stream16" and self.usb_enabled
        return b""

    def on_host(self, data: bytes, angles_now: AnglesNow) -> tuple[bytes, int]:
        out = bytearray()
        buf = self._host_buf
        buf += data
        while buf:
            command = next((c for c in self.COMMANDS if buf.startswith(c)), None)
            if command is None:
                if any(c.startswith(bytes(buf)) for c in self.COMMANDS):
                    break  # the rest of a command is on its way
                del buf[:1]
                continue
            if command == cg.SET_SENSORS:
                if len(buf) < 2:
                    break  # its value byte is on its way
                count = buf[1]
                del buf[:2]
                self.host_lines.append(cg.SET_SENSORS + bytes([count]))
                if 1 <= count <= self.sensors:
                    self.enabled_sensors = count
                out += cg.SET_SENSORS + b"\x00"
                continue
            del buf[: len(command)]
            self.host_lines.append(command)
            out += self._command(command, angles_now)
        return bytes(out), 0

    def error_frame(self, angles_deg: FloatArray, kind: str = "s") -> bytes:
        """A data frame that ends in the error pair ``e s`` / ``e g`` before its terminator."""
        return self._frame(b"S", angles_deg)[:-1] + b"e" + kind.encode() + b"\x00"

    def error_reply(self, kind: str = "g") -> bytes:
        """The ``e g`` (glove unplugged) or ``e s`` (sample error) reply."""
        return b"Se" + kind.encode() + b"\x00"

    def garbage(self, rng: random.Random) -> bytes:
        return bytes(rng.randrange(0x60, 0x100) for _ in range(rng.randrange(3, 12))) + b"\x00"


class FiveDTSim(SimProtocol):
    """5DT gloves: Glove 5 (commands ``A``/``G``/``C``/``D``), Glove 16 and Ultra (streaming)."""

    def __init__(
        self, *, variant: str = "glove5", trailer: bool = False, span: tuple[float, float] = (0, 1)
    ) -> None:
        super().__init__()
        self.span = _check_span(span)
        if variant not in ("glove5", "glove16", "ultra"):
            raise ConfigError(f"5DT variant must be glove5, glove16 or ultra, got {variant!r}")
        self.variant = variant
        self.trailer = trailer
        self.streaming = variant != "glove5"
        self.default_rate_hz = 75.0 if variant == "ultra" else 100.0

    def encode(self, angles_deg: FloatArray) -> bytes:
        if self.variant == "glove5":
            u = _in_span(sensors.fivedt5_values(angles_deg), self.span)
            packet = fivedt.format_glove5([round(float(x) * 255) for x in u])
            return packet + (b"\x55" if self.trailer else b"")
        u = _in_span(sensors.fivedt16_values(angles_deg), self.span)
        values = [round(float(x) * 4095) for x in u]
        if self.variant == "glove16":
            return fivedt.format_glove16(values)
        return fivedt.format_ultra(values)

    def on_host(self, data: bytes, angles_now: AnglesNow) -> tuple[bytes, int]:
        out = bytearray()
        if self.variant != "glove5":
            return b"", 0
        for c in data:
            if c == ord("A"):
                out += b"\x55"
            elif c == ord("G"):
                out += fivedt.format_glove5_info(right_hand=True, pitch_roll=True)
            elif c == ord("C"):
                out += self.encode(angles_now())
            elif c == ord("D"):
                self.streaming = True
        return bytes(out), 0


def make_protocol(driver: str, **options: object) -> SimProtocol:
    """The simulated firmware of a driver (its class's ``simulator``), with the protocol's
    keyword options."""
    from vhand_live.devices import driver_class

    protocol = driver_class(driver).simulator_class()
    try:
        return protocol(**options)
    except TypeError as exc:
        raise ConfigError(f"bad options for the simulated {driver!r} glove: {exc}") from None
