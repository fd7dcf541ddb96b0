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
from dataclasses import dataclass
from typing import Any, ClassVar, Final

import numpy as np

from vhand_live.checks import check_int, check_number, raising
from vhand_live.devices.base import FloatArray, SerialDevice
from vhand_live.devices.calibration import Calibration, ChannelMap, DofMap, range_dof
from vhand_live.devices.framing import Frame, Framer, LineFramer
from vhand_live.devices.options import Option
from vhand_live.devices.ranges import ABD_RANGES_DEG, FINGERS, FLEX_RANGES_DEG
from vhand_live.errors import DeviceError, ProtocolError

DIGIT_NAMES: Final = ("thumb", "index", "middle", "ring", "pinky")
_PROTOCOL_ERROR: Final = raising(ProtocolError)
DIGIT_KEYS: Final = "ABCDE"
# Per-joint curl keys. Sourced (glove_protocols.md section 1): (xAA)..(xAD) are the curls of
# joints 0..3 of digit x = A..E (thumb..pinky); a joint the line lacks falls back to the digit's
# whole curl; the thumb's (AAD) is unused, so the thumb has joints 0..2 and the fingers 0..3.
# Channel j<k> is joint k. Not sourced, a choice [I]: which anatomical joint k is. We count from
# the base of the digit outward: thumb j0..j2 = CMC, MCP, IP; finger j0 = the metacarpal's own
# (carpometacarpal) bend, which the hand model has no DOF for, and j1..j3 = MCP, PIP, DIP. This
# is the numbering under which the thumb has one joint fewer than a finger, as (AAD) being
# unused says; the default calibration (below) and the simulated glove (sim/sensors.py)
# follow it.
JOINTS_PER_DIGIT: Final = (3, 4, 4, 4, 4)
# The DOFs of the per-joint channels under that numbering (finger j0 has none).
THUMB_JOINT_DOFS: Final = ("thumb_cmc_flex", "thumb_mcp_flex", "thumb_ip_flex")
FINGER_JOINT_DOFS: Final = {f: (f"{f}_mcp_flex", f"{f}_pip_flex", f"{f}_dip_flex") for f in FINGERS}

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
# Any key-shaped token (known or not) with its digits, or one byte that is no token at all.
_ANY_TOKEN = re.compile(rb"(\([A-Za-z]{1,4}\)|[A-Za-z])(\d*)|(.)", re.DOTALL)
_MAX_DIGITS: Final = 6


@dataclass(frozen=True, slots=True)
class AlphaLine:
    """One decoded alpha line: channels (counts, NaN where absent), flags, and the keys that
    were dropped (unknown, repeated, without a value or out of range), each with the reason."""

    channels: FloatArray
    flags: dict[str, bool]
    bad_keys: tuple[str, ...]


def decode_alpha(line: bytes, analog_max: int = 4095) -> AlphaLine:
    """Decode an alpha line key by key, keeping every valid key.

    As the OpenGloves driver does, a bad key costs only itself: an unknown key, a flag with a
    value, an analog key without a value or above ``analog_max + 1`` (the analog trigger
    ``P = (index - max/2) * 2`` reaches max + 1) is dropped and reported in
    :attr:`AlphaLine.bad_keys`; its channel reads NaN, so the DOFs it feeds are left to the
    constraints. Not a sample (:class:`ProtocolError`): a line with a repeated key (a line that
    lost its terminator merged with the next: two samples' values) and a line with none of the
    curls ``A``..``E``.
    """
    fast = _decode_well_formed(line, analog_max)
    return fast if fast is not None else _decode_key_by_key(line, analog_max)


_KNOWN_KEY = rb"(?:\([A-E](?:A[A-D]|B)\)|[A-P])"
_KNOWN_TOKEN = re.compile(rb"(" + _KNOWN_KEY + rb")(\d*)")
_KNOWN_LINE = re.compile(rb"(?:" + _KNOWN_KEY + rb"\d*)*")
_NO_BAD_KEYS: Final[tuple[str, ...]] = ()


def _decode_well_formed(line: bytes, analog_max: int) -> AlphaLine | None:
    """The fast path for the common line (known keys only, each once, values in range);
    None when the line needs the key-by-key look of :func:`_decode_key_by_key`."""
    if _KNOWN_LINE.fullmatch(line) is None:
        return None
    pairs = _KNOWN_TOKEN.findall(line)
    if len({k for k, _ in pairs}) != len(pairs):
        return None
    values = [math.nan] * len(CHANNEL_NAMES)
    flags = dict.fromkeys(FLAG_NAMES, False)
    limit = analog_max + 1
    for key, digits in pairs:
        column = _KEY_COLUMN.get(key)
        if column is None:
            if digits:
                return None
            flags[_FLAG_KEY[key]] = True
        elif not digits or len(digits) > _MAX_DIGITS or int(digits) > limit:
            return None
        elif column >= 0:
            values[column] = int(digits)
    if all(math.isnan(v) for v in values[: len(DIGIT_KEYS)]):
        return None
    channels = np.array(values)
    _fill_joints(channels)
    return AlphaLine(channels, flags, _NO_BAD_KEYS)


# A glove's lines keep their keys from one line to the next (the firmware's emit order; only a
# flag that comes or goes changes them): a decoder remembers this many recent key sequences.
RECENT_SHAPES: Final = 4
_BLANK_CHANNELS: Final = np.full(len(CHANNEL_NAMES), math.nan)
_SHAPE_VALUE = rb"(\d{1,%d})" % _MAX_DIGITS


class _LineShape:
    """The keys of a well-formed line, in order: one regex (each key literally, each value a
    group of 1 to ``_MAX_DIGITS`` digits) matches exactly the well-formed lines with these keys,
    and the channel column of every value and the flags are known in advance."""

    __slots__ = ("columns", "fill_from", "fill_to", "flags", "kept", "regex")

    def __init__(self, pairs: list[tuple[bytes, bytes]]) -> None:
        self.regex = re.compile(
            b"".join(re.escape(key) + (_SHAPE_VALUE if digits else b"") for key, digits in pairs)
        )
        columns = [_KEY_COLUMN[key] for key, digits in pairs if digits]
        # None when every value has a channel (the thumb's unused (AAD) has none)
        self.kept = None if min(columns) >= 0 else np.flatnonzero(np.array(columns) >= 0)
        self.columns = np.array([c for c in columns if c >= 0], dtype=np.intp)
        sent = np.zeros(len(CHANNEL_NAMES), dtype=bool)
        sent[self.columns] = True
        missing = ~sent[_JOINT_COLUMNS]  # joints this shape lacks read their finger's curl
        self.fill_to = _JOINT_COLUMNS[missing]
        self.fill_from = _CURL_OF_JOINT[missing]
        self.flags = dict.fromkeys(FLAG_NAMES, False)
        for key, digits in pairs:
            if not digits:
                self.flags[_FLAG_KEY[key]] = True

    def decode(self, line: bytes, limit: int) -> AlphaLine | None:
        """The line decoded, or None when it is not a well-formed line of this shape."""
        m = self.regex.fullmatch(line)
        if m is None:
            return None
        values = np.array(list(map(int, m.groups())), dtype=np.float64)
        if values.max() > limit:
            return None
        channels = _BLANK_CHANNELS.copy()
        channels[self.columns] = values if self.kept is None else values[self.kept]
        if self.fill_to.size:
            channels[self.fill_to] = channels[self.fill_from]
        return AlphaLine(channels, dict(self.flags), _NO_BAD_KEYS)


class AlphaDecoder:
    """:func:`decode_alpha` for one glove's stream, with the same results, faster.

    A well-formed line is decoded by one match against the shape (the keys in order) of a
    recent line, instead of key by key; any other line goes through :func:`decode_alpha`
    (whose well-formed lines teach the decoder their shape). One decoder per reader thread.
    """

    def __init__(self, analog_max: int = 4095) -> None:
        self.analog_max = analog_max
        self._limit = analog_max + 1  # the analog trigger reaches max + 1 (decode_alpha)
        self._shapes: list[_LineShape] = []

    def decode(self, line: bytes) -> AlphaLine:
        shapes = self._shapes
        for i, shape in enumerate(shapes):
            decoded = shape.decode(line, self._limit)
            if decoded is not None:
                if i:
                    shapes.insert(0, shapes.pop(i))
                return decoded
        well_formed = _decode_well_formed(line, self.analog_max)
        if well_formed is None:
            return _decode_key_by_key(line, self.analog_max)
        shapes.insert(0, _LineShape(_KNOWN_TOKEN.findall(line)))
        del shapes[RECENT_SHAPES:]
        return well_formed


def _decode_key_by_key(line: bytes, analog_max: int) -> AlphaLine:
    values = [math.nan] * len(CHANNEL_NAMES)
    flags = dict.fromkeys(FLAG_NAMES, False)
    limit = analog_max + 1
    seen: set[bytes] = set()
    bad: list[str] = []
    stray = 0
    for m in _ANY_TOKEN.finditer(line):
        key, digits = m.group(1), m.group(2)
        if key is None:
            stray += 1
            continue
        text = key.decode("ascii")
        if key in seen:
            # a line that lost its terminator ran into the next one: two samples, not one
            raise ProtocolError(f"key {text!r} repeated (two lines merged?) in {line[:80]!r}")
        seen.add(key)
        column = _KEY_COLUMN.get(key)
        if column is None:
            if key in _FLAG_KEY and not digits:
                flags[_FLAG_KEY[key]] = True
            elif key in _FLAG_KEY:
                bad.append(f"{text}: a flag takes no value, got {digits[:8].decode()}")
            else:
                bad.append(f"{text}: unknown key")
            continue
        if not digits or len(digits) > _MAX_DIGITS:
            got = "none" if not digits else f"{digits[:8].decode()}..."
            bad.append(f"{text}: needs a value of at most {_MAX_DIGITS} digits, got {got}")
            continue
        value = int(digits)
        if value > limit:
            bad.append(
                f"{text}: value {value} above {limit} (a 12-bit (ESP32) glove needs "
                "analog_max=4095, a 10-bit (AVR) glove analog_max=1023)"
            )
            continue
        if column >= 0:
            values[column] = value
    if stray:
        bad.append(f"{stray} byte(s) outside any key")
    if all(math.isnan(v) for v in values[: len(DIGIT_KEYS)]):
        problem = f"; dropped {'; '.join(bad)}" if bad else ""
        raise ProtocolError(f"line has none of the curl keys A..E: {line[:80]!r}{problem}")
    channels = np.array(values)
    _fill_joints(channels)
    return AlphaLine(channels, flags, tuple(bad))


def parse_alpha(line: bytes, analog_max: int = 4095) -> tuple[FloatArray, dict[str, bool]]:
    """Channels (counts, :data:`CHANNEL_NAMES` order) and flags of one well-formed alpha line.

    The strict form of :func:`decode_alpha`: any dropped key, or a missing curl ``A``..``E``,
    raises :class:`ProtocolError` (the driver reads lines with :func:`decode_alpha`).
    """
    decoded = decode_alpha(line, analog_max)
    if decoded.bad_keys:
        raise ProtocolError(f"bad key in {line[:80]!r}: {decoded.bad_keys[0]}")
    missing = [k for i, k in enumerate(DIGIT_KEYS) if math.isnan(decoded.channels[i])]
    if missing:
        raise ProtocolError(f"line lacks curl key(s) {', '.join(missing)}: {line[:80]!r}")
    return decoded.channels, decoded.flags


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
    """Either encoding, chosen per line (``&`` marks the legacy one), strictly."""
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


FORCE_FEEDBACK_MAX: Final = 1000


def check_force_feedback(values: Sequence[int]) -> tuple[int, ...]:
    """Five servo values 0..1000 (thumb..pinky), or :class:`ProtocolError` saying why not."""
    if isinstance(values, (str, bytes)) or len(values) != len(DIGIT_KEYS):
        raise ProtocolError(f"force feedback needs 5 values (thumb..pinky), got {values!r}"[:200])
    # the firmware's servo range 0..1000; 1000 holds the finger straight
    return tuple(
        check_int(v, f"force feedback {digit}", 0, FORCE_FEEDBACK_MAX, error=_PROTOCOL_ERROR)
        for digit, v in zip(DIGIT_NAMES, values, strict=True)
    )


def format_force_feedback(values: Sequence[int], encoding: str = "alpha") -> bytes:
    """The host's force-feedback line: five values 0..1000 (thumb..pinky), 1000 = hold straight.

    ``alpha``: ``A<v>B<v>C<v>D<v>E<v>``; ``legacy``: ``v&v&v&v&v`` (the older firmware reads
    its host line as ``&``-separated integers, so an alpha line would read as all zeros there).
    """
    checked = check_force_feedback(values)
    if encoding == "legacy":
        return ("&".join(map(str, checked)) + "\n").encode()
    return ("".join(f"{k}{v}" for k, v in zip(DIGIT_KEYS, checked, strict=True)) + "\n").encode()


def format_haptic(
    frequency: float,
    duration: float,
    amplitude: float,
    force_feedback: Sequence[int] | None = None,
) -> bytes:
    """The host's haptic line ``F<freq>G<dur>H<amp>`` (alpha encoding only).

    The firmware writes every servo from each host command line, so a haptic line without the
    servo values releases fingers held by force feedback: pass the held values as
    ``force_feedback`` to repeat them in front (``A..E`` then ``F G H``).
    """
    for name, v in (("frequency", frequency), ("duration", duration), ("amplitude", amplitude)):
        check_number(v, f"haptic {name}", 0.0, error=_PROTOCOL_ERROR)
    servos = format_force_feedback(force_feedback)[:-1].decode() if force_feedback else ""
    return f"{servos}F{frequency:g}G{duration:g}H{amplitude:g}\n".encode()


_HOST_ALPHA = re.compile(rb"A(\d+)B(\d+)C(\d+)D(\d+)E(\d+)(?:F([\d.]+)G([\d.]+)H([\d.]+))?")
_HOST_HAPTIC = re.compile(rb"F([\d.]+)G([\d.]+)H([\d.]+)")
_HOST_LEGACY = re.compile(rb"(\d+)&(\d+)&(\d+)&(\d+)&(\d+)")


def parse_host_line(line: bytes) -> dict[str, int] | None:
    """The force-feedback values of a host line, either encoding (``None`` for a bare reply or
    a haptic line without servo values)."""
    text = line.strip()
    m = _HOST_ALPHA.fullmatch(text) or _HOST_LEGACY.fullmatch(text)
    if m is None:
        return None
    return {d: int(v) for d, v in zip(DIGIT_NAMES, m.groups()[:5], strict=True)}


def parse_host_haptic(line: bytes) -> tuple[float, float, float] | None:
    """``(frequency, duration, amplitude)`` of a host line that carries a haptic command."""
    text = line.strip()
    m = _HOST_ALPHA.fullmatch(text)
    groups = m.groups()[5:] if m is not None and m.group(6) is not None else None
    if groups is None and (h := _HOST_HAPTIC.fullmatch(text)) is not None:
        groups = h.groups()
    if groups is None:
        return None
    freq, dur, amp = (float(g) for g in groups)
    return freq, dur, amp


# ------------------------------------------------------------------ default calibration
# A curl sensor measures flexion from the straight digit, and the OpenGloves driver maps a
# curl v to v / max and a splay to (v / max - 0.5) * 2, linear through the centre
# (glove_protocols.md section 1): an open hand (all curls 0) is the neutral hand, and a centred
# splay is the neutral digit. So a curl spans 0 .. the joint's flexion limit (never the
# hyperextension side), and a splay of +-1 is +-the larger of the digit's two abduction
# limits: for the thumb (-30..70) +-70, so the adduction side reaches its -30 limit at 2/7 of
# the counts and the constraints hold anything beyond it there. (A piecewise map would reach
# both limits exactly but needs a table channel, ten times slower per sample.)
def _curl_span(dof: str) -> tuple[float, float]:
    lo, hi = FLEX_RANGES_DEG[dof]
    return max(lo, 0.0), hi


CURL_RANGES_DEG: Final[dict[str, tuple[float, float]]] = {
    dof: _curl_span(dof) for dofs in (THUMB_JOINT_DOFS, *FINGER_JOINT_DOFS.values()) for dof in dofs
}
SPLAY_DOFS: Final = ("thumb_cmc_abd", *(f"{f}_mcp_abd" for f in FINGERS))
SPLAY_HALF_SPANS_DEG: Final[dict[str, float]] = {
    dof: max(-ABD_RANGES_DEG[dof][0], ABD_RANGES_DEG[dof][1]) for dof in SPLAY_DOFS
}


def splay_u(angle_deg: float, dof: str) -> float:
    """The normalised splay reading (0..1, centre 0.5) of an abduction angle within the
    digit's limits: the inverse of the default calibration's splay map (the simulated glove)."""
    lo, hi = ABD_RANGES_DEG[dof]
    return 0.5 + min(max(angle_deg, lo), hi) / (2.0 * SPLAY_HALF_SPANS_DEG[dof])


def lucidgloves_calibration(analog_max: int = 4095, auto_range: bool = False) -> Calibration:
    """The default LucidGloves calibration (see :meth:`LucidGloves.default_calibration`)."""
    if auto_range:
        nan = float("nan")
        channels = {n: ChannelMap("minmax", nan, nan, auto=True) for n in CHANNEL_NAMES}
    else:
        channels = {n: ChannelMap("minmax", 0.0, float(analog_max)) for n in CHANNEL_NAMES}
    dofs: dict[str, DofMap] = {}
    # Per-joint curls, by the joint numbering of JOINTS_PER_DIGIT [I]: thumb j0..j2 = CMC, MCP,
    # IP; finger j0 = metacarpal (no DOF in the model, unmapped), j1..j3 = MCP, PIP, DIP.
    for j, dof in enumerate(THUMB_JOINT_DOFS):
        dofs[dof] = range_dof(f"thumb_j{j}", CURL_RANGES_DEG[dof])
    for f, joint_dofs in FINGER_JOINT_DOFS.items():
        for j, dof in enumerate(joint_dofs, start=1):
            dofs[dof] = range_dof(f"{f}_j{j}", CURL_RANGES_DEG[dof])
    for dof, ch in zip(SPLAY_DOFS, SPLAY_CHANNELS, strict=True):
        half = SPLAY_HALF_SPANS_DEG[dof]
        # auto-ranging: the running range has no centre to hold, its ends are the limits
        dofs[dof] = range_dof(ch, ABD_RANGES_DEG[dof] if auto_range else (-half, half))
    # The whole-finger curls map to nothing: the driver folds them into the joint channels
    # (a joint the glove does not send reads its finger's curl).
    return Calibration("lucidgloves", CHANNEL_NAMES, channels, dofs)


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

    A line with a bad key keeps its valid keys (counted under ``bad_keys``); the encoding of
    the host lines (force feedback) follows the encoding the glove sends.
    """

    driver_name = "lucidgloves"
    default_baudrate = 115200
    option_specs: ClassVar[Mapping[str, Option]] = {
        **SerialDevice.option_specs,
        "analog_max": Option(
            int, "ADC maximum: 4095 (ESP32) or 1023 (AVR)", choices=(1023, 4095),
            calibration=True, simulator=True,
        ),
        "auto_range": Option(
            bool, "calibrate by the running min/max per channel", driver=False, calibration=True
        ),
        "reply": Option(bool, "answer every line (the firmware waits for it)"),
    }  # fmt: skip
    # glove_protocols.md section 1: the driver's discovery finds these USB-serial bridges, and
    # the Bluetooth SPP devices are named lucidgloves-left / lucidgloves-right.
    usb_ids: ClassVar[Mapping[tuple[int, int], str]] = {
        (0x10C4, 0xEA60): "CP2102 USB-serial bridge (LucidGloves ESP32 boards)",
        (0x1A86, 0x7523): "CH340 USB-serial bridge (LucidGloves boards)",
    }
    port_names: ClassVar[Mapping[str, str]] = {"lucidgloves": "LucidGloves Bluetooth serial port"}
    simulator = "vhand_live.devices.sim.protocols:LucidGlovesSim"

    def __init__(
        self, url: str, *, analog_max: int = 4095, reply: bool = True, **kwargs: Any
    ) -> None:
        if analog_max not in (1023, 4095):
            raise DeviceError(f"analog_max must be 1023 or 4095, got {analog_max}")
        self.analog_max = analog_max
        self.reply = reply
        self.encoding = "alpha"  # of the last line received; host lines follow it
        self.force_feedback: tuple[int, ...] | None = None  # the held servo values
        self._pending: bytes | None = None
        self._pending_lock = threading.Lock()
        self._alpha = AlphaDecoder(analog_max)  # used by the reader thread only
        super().__init__(url, **kwargs)

    @classmethod
    def channel_names_for(cls, options: Mapping[str, Any]) -> tuple[str, ...]:
        return CHANNEL_NAMES

    @classmethod
    def default_calibration(cls, options: Mapping[str, Any]) -> Calibration:
        """Counts 0..``analog_max`` to angles: a curl spans 0 deg (open) to the joint's
        flexion limit; a splay's centre is the neutral digit, its ends the abduction limits.
        ``auto_range=True``: running min/max per channel, as the firmware's own calibration
        does (glove_protocols.md section 1); angles read 0 until each sensor has moved."""
        return lucidgloves_calibration(**options)

    @property
    def channel_names(self) -> tuple[str, ...]:
        return CHANNEL_NAMES

    def _make_framer(self) -> Framer:
        return LineFramer(MAX_LINE_BYTES)

    def _decode(self, frame: Frame) -> tuple[FloatArray, dict[str, bool]]:
        if b"&" in frame.data:
            self.encoding = "legacy"
            return parse_legacy(frame.data, self.analog_max)
        self.encoding = "alpha"
        decoded = self._alpha.decode(frame.data)
        if decoded.bad_keys:
            self._count("bad_keys", len(decoded.bad_keys))
            self._rlog.warning(
                "bad_key", "%s: kept the valid keys of a line; dropped %s",
                self.driver_name, "; ".join(decoded.bad_keys),
            )  # fmt: skip
        return decoded.channels, decoded.flags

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
        if out is not None and self.encoding == "legacy" and b"&" not in out:
            # queued before the first line showed the glove's encoding: say it the glove's way
            if self.force_feedback is None or b"F" in out:
                self._rlog.warning(
                    "haptic", "%s: a legacy-encoding glove takes no haptic commands; dropped",
                    self.driver_name,
                )  # fmt: skip
                out = None
            else:
                out = format_force_feedback(self.force_feedback, "legacy")
        self._write(out or b"\n")

    def _send_host_line(self, line: bytes) -> None:
        if self.reply:
            with self._pending_lock:
                self._pending = line
        else:  # no lock-step: nobody answers lines, so send at once
            self.send(line)

    def set_force_feedback(self, values: Sequence[int]) -> bytes:
        """Hold fingers: five servo values (thumb..pinky, 0..1000, 1000 = straight), sent as
        the reply to the next line in the glove's encoding (the encoding of the lines it sends;
        a line queued before the first one arrived is re-encoded then). Returns the line
        queued."""
        checked = check_force_feedback(values)
        line = format_force_feedback(checked, self.encoding)
        self.force_feedback = checked
        self._send_host_line(line)
        return line

    def set_haptic(self, frequency: float, duration: float, amplitude: float) -> bytes:
        """Queue a haptic command (alpha encoding), sent as the reply to the next line.

        The held force-feedback values are repeated in front of it: the firmware writes every
        servo from each host line, so a bare haptic line would release the held fingers.
        Returns the line queued.
        """
        if self.encoding == "legacy":
            raise DeviceError("a glove on the legacy '&' encoding takes no haptic commands")
        line = format_haptic(frequency, duration, amplitude, self.force_feedback)
        self._send_host_line(line)
        return line
