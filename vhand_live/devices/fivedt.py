"""5DT Data Glove serial driver (Glove 5, Glove 16, Ultra) and its pure packet codecs.

Wire formats (glove_protocols.md section 3):

- Glove 5, 19200 8N1: ``A`` -> ``0x55``; ``G`` -> 32-byte info block (``BR``, byte 4 bit 0 =
  right hand, byte 5 bit 4 = pitch/roll present, name from byte 16); ``C`` one sample; ``D``
  start streaming. Sample: 9 bytes ``0x80 thumb index middle ring little pitch roll checksum``,
  some units append ``0x55``.
- Glove 16, 19200: ``'<' 'D'`` + 16 x uint16 big-endian + checksum + ``'>'`` (36 bytes).
- Ultra serial, 115200: ``0x3C`` type version, 16 values, checksum, ``0x3E``.

Not in the reference, chosen here and marked [I]: the checksum is the low byte of the sum of
the bytes before it (VRPN never checks it; ``checksum=False`` turns verification off for units
that compute it differently), and the Ultra's 16 values are 12-bit values in big-endian 16-bit
words (type ``'D'``), the layout of the Glove 16 packet.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Final, Literal

import numpy as np

from vhand_live.devices.base import FloatArray, SerialDevice
from vhand_live.devices.defaults import FIVEDT_5, FIVEDT_16
from vhand_live.devices.framing import FixedPacketFramer, Frame, Framer
from vhand_live.errors import DeviceError, ProtocolError

Variant = Literal["glove5", "glove16", "ultra"]
GLOVE5_HEADER: Final = b"\x80"
GLOVE5_LENGTH: Final = 9
GLOVE16_HEADER: Final = b"<D"
GLOVE16_LENGTH: Final = 36
ULTRA_HEADER: Final = b"<D"
ULTRA_VERSION: Final = 1
ULTRA_LENGTH: Final = 37
END_MARK: Final = ord(">")


def checksum(data: bytes) -> int:
    """Low byte of the byte sum [I]."""
    return sum(data) & 0xFF


def format_glove5(values: Sequence[int]) -> bytes:
    """A Glove 5 sample: seven bytes (thumb, index, middle, ring, little, pitch, roll)."""
    if len(values) != 7:
        raise ProtocolError(f"Glove 5 sample needs 7 values, got {len(values)}")
    body = GLOVE5_HEADER + bytes(int(v) & 0xFF for v in values)
    return body + bytes([checksum(body)])


def format_glove5_info(*, right_hand: bool, pitch_roll: bool, name: str = "5DT Glove 5") -> bytes:
    """The 32-byte answer to ``G``."""
    block = bytearray(32)
    block[0:2] = b"BR"
    block[4] = 0x01 if right_hand else 0x00
    block[5] = 0x10 if pitch_roll else 0x00
    raw = name.encode("ascii", "replace")[:16]
    block[16 : 16 + len(raw)] = raw
    return bytes(block)


def parse_glove5_info(block: bytes) -> dict[str, Any]:
    """Hand, pitch/roll presence and name from the 32-byte info block."""
    if len(block) != 32 or block[:2] != b"BR":
        raise ProtocolError(f"5DT info block must be 32 bytes starting 'BR', got {block[:4]!r}")
    return {
        "right_hand": bool(block[4] & 0x01),
        "pitch_roll": bool(block[5] & 0x10),
        "name": block[16:].split(b"\x00", 1)[0].decode("ascii", "replace"),
    }


def _format_words(header: bytes, values: Sequence[int], version: int | None) -> bytes:
    if len(values) != 16:
        raise ProtocolError(f"5DT 16-sensor packet needs 16 values, got {len(values)}")
    words = np.clip(np.asarray(values, dtype=np.int64), 0, 0xFFFF).astype(">u2").tobytes()
    body = header + (bytes([version]) if version is not None else b"") + words
    return body + bytes([checksum(body), END_MARK])


def format_glove16(values: Sequence[int]) -> bytes:
    """A Glove 16 data packet (36 bytes)."""
    return _format_words(GLOVE16_HEADER, values, None)


def format_ultra(values: Sequence[int]) -> bytes:
    """An Ultra serial data packet (37 bytes)."""
    return _format_words(ULTRA_HEADER, values, ULTRA_VERSION)


def _sum_ok(packet: bytes, trailer: int) -> bool:
    return packet[-trailer - 1] == checksum(packet[: -trailer - 1])


def parse_glove5(packet: bytes, verify: bool = True) -> FloatArray:
    """Seven raw byte values (0..255) of a 9-byte Glove 5 packet."""
    if len(packet) != GLOVE5_LENGTH or packet[:1] != GLOVE5_HEADER:
        raise ProtocolError(f"Glove 5 packet must be 9 bytes starting 0x80, got {packet[:2]!r}")
    if verify and not _sum_ok(packet, 0):
        raise ProtocolError("Glove 5 packet checksum mismatch")
    return np.frombuffer(packet[1:8], dtype=np.uint8).astype(np.float64)


def parse_words(packet: bytes, variant: Variant, verify: bool = True) -> FloatArray:
    """Sixteen raw values of a Glove 16 or Ultra packet."""
    length = GLOVE16_LENGTH if variant == "glove16" else ULTRA_LENGTH
    if len(packet) != length or packet[:2] != b"<D" or packet[-1] != END_MARK:
        raise ProtocolError(
            f"5DT {variant} packet must be {length} bytes '<D' ... '>', got {len(packet)} bytes"
        )
    if verify and not _sum_ok(packet, 1):
        raise ProtocolError(f"5DT {variant} packet checksum mismatch")
    start = 2 if variant == "glove16" else 3
    return np.frombuffer(packet[start : start + 32], dtype=">u2").astype(np.float64)


class FiveDTSerial(SerialDevice):
    """5DT Data Glove over serial.

    Parameters
    ----------
    url : str
        Serial URL.
    variant : ``"glove5"``, ``"glove16"`` or ``"ultra"``
        The glove family (sets the packet format and the default baud rate).
    checksum : bool
        Verify packet checksums (default); see the module docstring.
    **kwargs
        :class:`~vhand_live.devices.base.Device` options (and ``baudrate``).
    """

    driver_name = "5dt"

    def __init__(
        self, url: str, *, variant: Variant = "glove5", checksum: bool = True, **kwargs: Any
    ) -> None:
        if variant not in ("glove5", "glove16", "ultra"):
            raise DeviceError(f"5DT variant must be glove5, glove16 or ultra, got {variant!r}")
        self.variant: Variant = variant
        self.verify = checksum
        kwargs.setdefault("baudrate", 115200 if variant == "ultra" else 19200)
        super().__init__(url, **kwargs)

    @property
    def channel_names(self) -> tuple[str, ...]:
        return FIVEDT_5 if self.variant == "glove5" else FIVEDT_16

    def _make_framer(self) -> Framer:
        verify = self.verify
        if self.variant == "glove5":
            check = (lambda p: _sum_ok(p, 0)) if verify else None
            return FixedPacketFramer(GLOVE5_HEADER, GLOVE5_LENGTH, check, optional_trailer=b"\x55")
        length = GLOVE16_LENGTH if self.variant == "glove16" else ULTRA_LENGTH

        def check_words(p: bytes) -> bool:
            return p[-1] == END_MARK and (not verify or _sum_ok(p, 1))

        return FixedPacketFramer(b"<D", length, check_words)

    def _decode(self, frame: Frame) -> tuple[FloatArray, dict[str, bool]]:
        if self.variant == "glove5":
            return parse_glove5(frame.data, self.verify), {}
        return parse_words(frame.data, self.variant, self.verify), {}

    def _on_connected(self) -> None:
        if self.variant == "glove5":
            self._write(b"D")  # start streaming
