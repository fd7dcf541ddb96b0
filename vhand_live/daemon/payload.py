"""``vhand.pose/1`` payloads for the hot path, filled into a pre-built byte template.

Most of a pose message never changes shape: the 24 angle names, the root map and the 21
keypoint triples are the same msgpack bytes every time apart from 94 float64 values. The
template holds those bytes once; each message writes the 94 big-endian doubles into their
slots with one vectorised assignment and packs only the small changing fields (``seq``, the
stamps, ``source``, ``corrections_deg``). The result is byte for byte what
:func:`vhand_live.wire.pose_payload` packs -- that function stays the definition, and the tests
hold the two equal -- at about a third of its cost.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Mapping

import msgpack
import numpy as np
from numpy.typing import NDArray

from vhand_live.model.dofs import DOF_NAMES, NUM_DOFS
from vhand_live.model.pose import Hand
from vhand_live.wire import POSE_SCHEMA

FloatArray = NDArray[np.float64]
NUM_KEYPOINTS = 21
FLOAT64 = 0xCB  # msgpack's float 64 marker, then 8 big-endian bytes
_DOUBLE = struct.Struct(">d")


class PosePayloadEncoder:
    """Packs ``vhand.pose/1`` payloads; one per publisher (it reuses its buffers: one thread)."""

    def __init__(self) -> None:
        packer = msgpack.Packer(use_bin_type=True)
        body = bytearray()
        slots: list[int] = []

        def floats(n: int) -> None:
            for _ in range(n):
                body.append(FLOAT64)
                slots.append(len(body))
                body.extend(bytes(8))

        body += packer.pack("angles_deg") + packer.pack_map_header(NUM_DOFS)
        for name in DOF_NAMES:
            body += packer.pack(name)
            floats(1)
        body += packer.pack("root") + packer.pack_map_header(2)
        body += packer.pack("position_m") + packer.pack_array_header(3)
        floats(3)
        body += packer.pack("quaternion_wxyz") + packer.pack_array_header(4)
        floats(4)
        body += packer.pack("keypoints_m") + packer.pack_array_header(NUM_KEYPOINTS)
        for _ in range(NUM_KEYPOINTS):
            body += packer.pack_array_header(3)
            floats(3)
        self._body = np.frombuffer(bytes(body), dtype=np.uint8).copy()
        # (94 * 8,) byte positions of the doubles, in angles, position, quaternion, keypoints order
        self._slot_bytes = (np.asarray(slots)[:, None] + np.arange(8)).ravel()
        self._values = np.empty(len(slots), dtype=">f8")
        self._heads = {
            stale: packer.pack_map_header(11 if stale else 10)
            + packer.pack("schema")
            + packer.pack(POSE_SCHEMA)
            + packer.pack("seq")
            for stale in (False, True)
        }
        self._stamp_key = packer.pack("stamp") + bytes([FLOAT64])
        self._published_key = packer.pack("published") + bytes([FLOAT64])
        self._source_key = packer.pack("source")
        self._hand_key = packer.pack("hand")
        self._corrections_key = packer.pack("corrections_deg")
        self._stale_tail = packer.pack("stale") + packer.pack(True)
        self._packed: dict[str, bytes] = {}
        self._packer = packer

    def _string(self, text: str) -> bytes:
        """Packed ``text``, cached (sources and hands repeat)."""
        packed = self._packed.get(text)
        if packed is None:
            packed = self._packed[text] = self._packer.pack(text)
        return packed

    def encode(
        self,
        angles_deg: FloatArray,
        root_position_m: FloatArray,
        root_quaternion_wxyz: FloatArray,
        keypoints_m: FloatArray,
        *,
        hand: Hand,
        seq: int,
        stamp: float,
        source: str,
        corrections_deg: Mapping[str, float],
        published: float | None = None,
        stale: bool = False,
    ) -> bytes:
        """The payload :func:`vhand_live.wire.pose_payload` gives for the same arguments.

        Parameters
        ----------
        angles_deg : (24,) DOF order; root_position_m : (3,); root_quaternion_wxyz : (4,);
        keypoints_m : (21, 3). All finite float64 (a validated pose and its keypoints).
        """
        values = self._values
        values[:NUM_DOFS] = angles_deg
        values[NUM_DOFS : NUM_DOFS + 3] = root_position_m
        values[NUM_DOFS + 3 : NUM_DOFS + 7] = root_quaternion_wxyz
        values[NUM_DOFS + 7 :] = keypoints_m.ravel()
        body = self._body
        body[self._slot_bytes] = values.view(np.uint8)
        parts = [
            self._heads[stale],
            self._packer.pack(int(seq)),
            self._stamp_key,
            _DOUBLE.pack(float(stamp)),
            self._published_key,
            _DOUBLE.pack(time.time() if published is None else float(published)),
            self._source_key,
            self._string(source),
            self._hand_key,
            self._string(hand),
            body.tobytes(),
            self._corrections_key,
            self._packer.pack(dict(corrections_deg)),
        ]
        if stale:
            parts.append(self._stale_tail)
        return b"".join(parts)
