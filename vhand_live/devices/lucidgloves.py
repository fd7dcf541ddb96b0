"""LucidGloves / OpenGloves serial driver and its pure line codec.

Wire format (glove_protocols.md section 1): 115200 8N1, one ASCII line per sample ending in
``\\n``, integers 0..ANALOG_MAX (4095 on ESP32 boards, 1023 on AVR boards).

- "Alpha" encoding: ``A``..``E`` whole-finger curl (thumb..pinky); ``(xAA)``..``(xAD)``
  per-joint curl of finger x, joint 0..3 (missing joints fall back to the finger's curl; the
  thumb's ``(AAD)`` is unused; which anatomical joint each index is, see
  :data:`JOINTS_PER_DIGIT`); ``(AB)``..``(EB)`` splay; ``F``/``G`` joystick; ``P`` analog
  trigger (reaches ANALOG_MAX + 1); flags ``H``..``O`` without a value.
- Legacy encoding: 13 ``&``-separated integers
  ``thumb&index&middle&ring&pinky&joyX&joyY&joyBtn&trigger&A&B&grab&pinch``.
- Pacing: the firmware waits (up to its 1 s serial timeout) for a host line after each line it
  sends, so the driver answers every received line with its queued command or a bare ``\\n``.
- Host to glove: force feedback ``A<v>B<v>C<v>D<v>E<v>\\n`` with v in 0..1000 (1000 holds the
  finger straight), haptic ``F<freq>G<dur>H<amp>\\n``.

Channels are raw counts; :mod:`vhand_live.devices.calibration` turns them into angles.
"""

from __future__ import annotations

import math
import re
import threading
from collections.abc import Mapping, Sequence
from typing import Any, Final

import numpy as np

from vhand_live.devices.base import FloatArray, SerialDevice
from vhand_live.devices.framing import Frame, Framer, LineFramer
from vhand_live.errors import DeviceError, ProtocolError

DIGIT_NAMES: Final = ("thumb", "index", "middle", "ring", "pinky")
DIGIT_KEYS: Final = "ABCDE"
# Per-joint curl keys. Sourced (glove_protocols.md section 1): (xAA)..(xAD) are the curls of
# joints 0..3 of digit x = A..E (thumb..pinky); a joint the line lacks falls back to the digit's
# whole curl; the thumb's (AAD) is unused, so the thumb has joints 0..2 and the fingers 0..3.
# Channel j<k> is joint k. Not sourced, a choice [I]: which anatomical joint k is. We count from
# the base of the digit outward: thumb j0..j2 = CMC, MCP, IP; finger j0 = the metacarpal's own
# (carpometacarpal) bend, which the hand model has no DOF for, and j1..j3 = MCP, PIP, DIP. This
# is the numbering under which the thumb has one joint fewer than a finger, as (AAD) being
# unused says; the default calibration (defaults.py) and the simulated glove (sim/sensors.py)
# follow it.
JOINTS_PER_DIGIT: Final = (3, 4, 4, 4, 4)

CURL_CHANNELS: Final = tuple(f"{d}_curl" for d in DIGIT_NAMES)
JOINT_CHANNELS: Final = tuple(
    f"{d}_j{j}" for d, n in zip(DIGIT_NAMES, JOINTS_PER_DIGIT, strict=True) for j in range(n)
)
SPLAY_CHANNELS: Final = tuple(f"{d}_splay" for d in DIGIT_NAMES)
CHANNEL_NAMES: Final[tuple[str, ...]] = (
    *CURL_CHANNELS,
    *JOINT_CHANNELS,
    *SPLAY_CHANNELS,
    "joy_x",
    "joy_y",
    "trigger",
)
CHANNEL_INDEX: Final = {n: i for i, n in enumerate(CHANNEL_NAMES)}
_JOY_X, _JOY_Y, _TRIGGER = (CHANNEL_INDEX[n] for n in ("joy_x", "joy_y", "trigger"))
_JOINT_START: Final = len(CURL_CHANNELS)
_SPLAY_START: Final = _JOINT_START + len(JOINT_CHANNELS)
_JOINT_OFFSET: Final = tuple(
    _JOINT_START + sum(JOINTS_PER_DIGIT[:d]) for d in range(len(DIGIT_NAMES))
)

# Flag letters (present = pressed/active) and their names in GloveSample.flags.
FLAG_KEYS: Final[dict[str, str]] = {
    "H": "joystick_click",
    "I": "trigger_button",
    "J": "a_button",
    "K": "b_button",
    "L": "grab",
    "M": "pinch",
    "N": "menu",
    "O": "calibrate",
}
FLAG_NAMES: Final = tuple(FLAG_KEYS.values())
# Legacy field order after the 7 analog values: joyBtn, trigger, A, B, grab, pinch.
LEGACY_FLAGS: Final = ("joystick_click", "trigger_button", "a_button", "b_button", "grab", "pinch")
# A line with every per-joint and splay key is ~250 characters; longer is noise.
MAX_LINE_BYTES: Final = 512

# Key -> channel column (-1: a key the format defines that maps to no channel, the thumb's
# unused fourth joint). Flags map to FLAG_KEYS instead.
_KEY_COLUMN: Final[dict[bytes, int]] = {
    **{k.encode(): i for i, k in enumerate(DIGIT_KEYS)},
    b"F": _JOY_X,
    b"G": _JOY_Y,
    b"P": _TRIGGER,
    **{f"({k}B)".encode(): _SPLAY_START + d for d, k in enumerate(DIGIT_KEYS)},
    **{
        f"({k}A{'ABCD'[j]})".encode(): (_JOINT_OFFSET[d] + j if j < JOINTS_PER_DIGIT[d] else -1)
        for d, k in enumerate(DIGIT_KEYS)
        for j in range(4)
    },
}
_FLAG_KEY: Final[dict[bytes, str]] = {k.encode(): v for k, v in FLAG_KEYS.items()}
_KEY = rb"(?:\([A-E](?:A[A-D]|B)\)|[A-P])"
_TOKEN = re.compile(rb"(" + _KEY + rb")(\d*)")
_LINE = re.compile(rb"(?:" + _KEY + rb"\d*)*")
_REQUIRED: Final = frozenset(k.encode() for k in DIGIT_KEYS)


def _first_bad_byte(line: bytes) -> int:
    pos = 0
    while (m := _TOKEN.match(line, pos)) is not None and m.end() > pos:
        pos = m.end()
    return pos


def parse_alpha(line: bytes, analog_max: int = 4095) -> tuple[FloatArray, dict[str, bool]]:
    """Channels (counts, :data:`CHANNEL_NAMES` order) and flags of one alpha-encoded line.

    Raises :class:`ProtocolError` for unknown characters, a repeated key, a missing value, a
    value above ``analog_max + 1`` or a line without all five curls ``A``..``E``.
    """
    if _LINE.fullmatch(line) is None:
        pos = _first_bad_byte(line)
        raise ProtocolError(f"unexpected byte {line[pos : pos + 1]!r} at {pos} in {line[:80]!r}")
    pairs = _TOKEN.findall(line)
    keys = [k for k, _ in pairs]
    if len(set(keys)) != len(keys):
        repeated = next(k for k in keys if keys.count(k) > 1)
        raise ProtocolError(f"key {repeated.decode()!r} repeated in {line[:80]!r}")
    if not _REQUIRED.issubset(keys):
        missing = sorted(k.decode() for k in _REQUIRED.difference(keys))
        raise ProtocolError(f"line lacks curl key(s) {', '.join(missing)}: {line[:80]!r}")
    values = [math.nan] * len(CHANNEL_NAMES)
    flags = dict.fromkeys(FLAG_NAMES, False)
    limit = analog_max + 1  # the analog trigger P = (index - max/2) * 2 reaches max + 1
    for key, digits in pairs:
        column = _KEY_COLUMN.get(key)
        if column is None:
            flags[_FLAG_KEY[key]] = True
            continue
        if not digits or len(digits) > 6:
            got = "none" if not digits else f"{digits[:8]!r}..."
            raise ProtocolError(
                f"key {key.decode()!r} needs a value of at most 6 digits, got {got}"
            )
        value = int(digits)
        if value > limit:
            raise ProtocolError(
                f"key {key.decode()!r} value {value} above {limit}; for a 12-bit (ESP32) glove "
                "set analog_max=4095, for a 10-bit (AVR) glove analog_max=1023"
            )
        if column >= 0:
            values[column] = value
    channels = np.array(values)
    _fill_joints(channels)
    return channels, flags


_JOINT_COLUMNS: Final = np.arange(_JOINT_START, _SPLAY_START)
_CURL_OF_JOINT: Final = np.repeat(np.arange(len(DIGIT_NAMES)), JOINTS_PER_DIGIT)


def _fill_joints(channels: FloatArray) -> None:
    """Per-joint curls the glove did not send fall back to the finger's whole curl."""
    joints = channels[_JOINT_COLUMNS]
    missing = np.isnan(joints)
    if missing.any():
        channels[_JOINT_COLUMNS[missing]] = channels[_CURL_OF_JOINT[missing]]


def parse_legacy(line: bytes, analog_max: int = 4095) -> tuple[FloatArray, dict[str, bool]]:
    """Channels and flags of one legacy ``&``-separated line (13 integer fields)."""
    fields = line.split(b"&")
    if len(fields) != 13:
        raise ProtocolError(f"legacy line needs 13 '&'-separated fields, got {len(fields)}")
    values: list[int] = []
    for i, text in enumerate(fields):
        if not text.isdigit() or len(text) > 6:
            raise ProtocolError(f"legacy field {i} must be an integer, got {text[:8]!r}")
        values.append(int(text))
    for i, v in enumerate(values[:7]):
        if v > analog_max + 1:
            raise ProtocolError(f"legacy field {i} value {v} above analog_max {analog_max}")
    for i, v in enumerate(values[7:], start=7):
        if v > 1:
            raise ProtocolError(f"legacy field {i} is a flag (0 or 1), got {v}")
    channels = np.full(len(CHANNEL_NAMES), np.nan)
    channels[:5] = values[:5]
    channels[_JOY_X] = values[5]
    channels[_JOY_Y] = values[6]
    _fill_joints(channels)
    flags = dict.fromkeys(FLAG_NAMES, False)
    for name, v in zip(LEGACY_FLAGS, values[7:], strict=True):
        flags[name] = bool(v)
    return channels, flags


def parse_line(line: bytes, analog_max: int = 4095) -> tuple[FloatArray, dict[str, bool]]:
    """Either encoding, chosen per line (``&`` marks the legacy one)."""
    if b"&" in line:
        return parse_legacy(line, analog_max)
    return parse_alpha(line, analog_max)


def format_alpha(
    curls: Sequence[int],
    *,
    joints: Sequence[Sequence[int]] | None = None,
    splay: Sequence[int] | None = None,
    joystick: tuple[int, int] | None = None,
    trigger: int | None = None,
    flags: Mapping[str, bool] | None = None,
) -> bytes:
    """One alpha line in the firmware's emit order (``A B C D E F G P``, flags, extras).

    ``joints[d]`` holds the per-joint curls of digit ``d`` (3 for the thumb, 4 for fingers).
    """
    parts = [f"{k}{int(v)}" for k, v in zip(DIGIT_KEYS, curls, strict=True)]
    if joystick is not None:
        parts.append(f"F{int(joystick[0])}G{int(joystick[1])}")
    if trigger is not None:
        parts.append(f"P{int(trigger)}")
    active = flags or {}
    parts.extend(k for k, name in FLAG_KEYS.items() if active.get(name))
    if joints is not None:
        for d, values in enumerate(joints):
            parts.extend(f"({DIGIT_KEYS[d]}A{'ABCD'[j]}){int(v)}" for j, v in enumerate(values))
    if splay is not None:
        parts.extend(f"({DIGIT_KEYS[d]}B){int(v)}" for d, v in enumerate(splay))
    return ("".join(parts) + "\n").encode("ascii")


def format_legacy(
    curls: Sequence[int], joystick: tuple[int, int], flags: Mapping[str, bool]
) -> bytes:
    """One legacy ``&`` line."""
    fields = [int(v) for v in curls] + [int(joystick[0]), int(joystick[1])]
    fields += [int(bool(flags.get(name))) for name in LEGACY_FLAGS]
    return ("&".join(map(str, fields)) + "\n").encode("ascii")


def format_force_feedback(values: Sequence[int]) -> bytes:
    """The host's force-feedback line: five values 0..1000 (thumb..pinky), 1000 = hold straight."""
    if len(values) != 5:
        raise ProtocolError(f"force feedback needs 5 values (thumb..pinky), got {len(values)}")
    for v in values:
        if not 0 <= int(v) <= 1000:
            raise ProtocolError(f"force feedback values must be 0..1000, got {v}")
    return (
        "".join(f"{k}{int(v)}" for k, v in zip(DIGIT_KEYS, values, strict=True)) + "\n"
    ).encode()


def format_haptic(frequency: float, duration: float, amplitude: float) -> bytes:
    """The host's haptic line ``F<freq>G<dur>H<amp>`` (current firmware ignores it)."""
    return f"F{frequency:g}G{duration:g}H{amplitude:g}\n".encode()


def parse_host_line(line: bytes) -> dict[str, int] | None:
    """The force-feedback values of a host line (``None`` for a bare reply or haptic line)."""
    m = re.fullmatch(rb"A(\d+)B(\d+)C(\d+)D(\d+)E(\d+)", line.strip())
    if m is None:
        return None
    return {d: int(v) for d, v in zip(DIGIT_NAMES, m.groups(), strict=True)}


class LucidGloves(SerialDevice):
    """LucidGloves / OpenGloves glove over USB serial or Bluetooth SPP.

    Parameters
    ----------
    url : str
        Serial URL (``/dev/ttyUSB0``, ``/dev/rfcomm0``, a pty, ``socket://...``).
    analog_max : int
        4095 for ESP32 boards (default), 1023 for AVR boards.
    reply : bool
        Answer every received line (default); without it the firmware stalls to ~1 line/s.
    **kwargs
        :class:`~vhand_live.devices.base.Device` options.
    """

    driver_name = "lucidgloves"
    default_baudrate = 115200

    def __init__(
        self, url: str, *, analog_max: int = 4095, reply: bool = True, **kwargs: Any
    ) -> None:
        if analog_max not in (1023, 4095):
            raise DeviceError(f"analog_max must be 1023 or 4095, got {analog_max}")
        self.analog_max = analog_max
        self.reply = reply
        self._pending: bytes | None = None
        self._pending_lock = threading.Lock()
        super().__init__(url, **kwargs)

    @property
    def channel_names(self) -> tuple[str, ...]:
        return CHANNEL_NAMES

    def _make_framer(self) -> Framer:
        return LineFramer(MAX_LINE_BYTES)

    def _decode(self, frame: Frame) -> tuple[FloatArray, dict[str, bool]]:
        return parse_line(frame.data, self.analog_max)

    def _on_connected(self) -> None:
        # A glove that sent its line while the port was closed is waiting for our answer and
        # would stall up to its 1 s serial timeout; an empty line releases it at once.
        if self.reply:
            self._write(b"\n")

    def _after_frame(self, frame: Frame, sample: object) -> None:
        if not self.reply:
            return
        with self._pending_lock:
            out, self._pending = self._pending, None
        self._write(out or b"\n")

    def set_force_feedback(self, values: Sequence[int]) -> None:
        """Queue force feedback (thumb..pinky, 0..1000), sent as the reply to the next line."""
        line = format_force_feedback(values)
        with self._pending_lock:
            self._pending = line

    def set_haptic(self, frequency: float, duration: float, amplitude: float) -> None:
        """Queue a haptic command, sent as the reply to the next line."""
        with self._pending_lock:
            self._pending = format_haptic(frequency, duration, amplitude)
