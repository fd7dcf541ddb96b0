"""The built-in handshapes as joint angles: the ASL manual alphabet, numbers, basic gestures.

One entry per handshape, with the description it was built from quoted beside the numbers
(``hand_reference.yaml``, ``asl`` section: letters from "The Manual Alphabet" and the Wikipedia
"American manual alphabet" mirror, numbers from helenkeller.org / netplaces / UT Austin; see
the yaml's ``asl.sources``). Angles are degrees in the public DOF convention:

- ``thumb = (cmc_flex, cmc_abd, mcp_flex, mcp_abd, ip_flex)``: ``cmc_flex`` sweeps the thumb
  across the palm toward the little finger, ``cmc_abd`` lifts it out of the palm plane
  (palmar abduction, toward opposition);
- each finger ``= (mcp_flex, pip_flex, dip_flex, mcp_abd)``;
- ``wrist = (flex, dev, rot)``.

Thumb placements (tip beside the index for A, across the middle phalanges for S, under the
fingers to the little/ring knuckle for M/N, between index and middle for T, touching a
fingertip for D/F/O/6-9, ...) were solved with the forward kinematics of the male-p50 hand
inside the constraint engine's limits, then rounded to whole degrees; contacts (A's thumb on the
side of the index, S's across the fingers, T's under the index, E's fingertips on the thumb) were
solved on the skinned mesh, where a touch is a gap of about 1 mm between the two surfaces. The
tests check the placements again with the FK and the skin, and that every handshape is feasible.

Some numbers share a letter's handshape, as in the manual alphabet itself: 0 = O, 6 = W,
9 = F, and 2 = V with the palm toward the signer; their entries share the angles.

``orientation`` names the root rotation (``world_from_root``) from :data:`ORIENTATIONS`.
The world is the camera rig's: camera 0 looks along ``-z`` from ``+z`` with ``+y`` up, so a
right hand at the identity root faces camera 0 with its palm, fingers up, thumb on the
viewer's right ("palm forward" toward the person the signer talks to).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from vhand_live.model.pose import Hand, HandPose
from vhand_live.model.rotations import matrix_to_quat, rot_y

FloatArray = NDArray[np.float64]


def _quat(m: FloatArray) -> tuple[float, float, float, float]:
    q = matrix_to_quat(np.asarray(m, dtype=np.float64))
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _columns(x_axis: tuple[float, ...], y_axis: tuple[float, ...]) -> FloatArray:
    """``world_from_root`` with the hand's +x (radial) and +y (distal) at these world axes."""
    x, y = np.array(x_axis, dtype=np.float64), np.array(y_axis, dtype=np.float64)
    x, y = x / np.linalg.norm(x), y / np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)], axis=1)


_C20, _S20 = math.cos(math.radians(20)), math.sin(math.radians(20))
# Root rotations, world_from_root, as [w, x, y, z].
ORIENTATIONS: Final[dict[str, tuple[float, float, float, float]]] = {
    # palm toward camera 0 (the addressee), fingers up
    "palm-forward": (1.0, 0.0, 0.0, 0.0),
    # palm toward the signer (numbers 1-5 "palm toward signer")
    "palm-in": _quat(rot_y(math.pi)),
    # palm to the signer's left (+x), thumb toward the signer: C and O seen in profile
    "palm-side": _quat(rot_y(math.pi / 2)),
    # fingers pointing to the signer's left (+x), palm toward the signer, thumb up: G, H
    "horizontal": _quat(_columns((0, 1, 0), (1, 0, 0))),
    # palm toward the signer and 30 deg to the side: where the J's forearm twist ends
    "palm-in-side": _quat(rot_y(math.radians(150))),
    # forearm across the body toward the signer's left (+x), 20 deg below horizontal, palm
    # down, thumb toward the signer: P and Q, whose fingers then point down by wrist flexion
    # (a signer bends the wrist for them; turning the whole forearm down looks wrong)
    "forearm-across-palm-down": _quat(_columns((0, 0, -1), (_C20, -_S20, 0))),
}


@dataclass(frozen=True)
class Handshape:
    """One built-in handshape: its description, joint angles and root orientation."""

    summary: str
    described: tuple[str, ...]
    thumb: tuple[float, float, float, float, float]
    index: tuple[float, float, float, float]
    middle: tuple[float, float, float, float]
    ring: tuple[float, float, float, float]
    pinky: tuple[float, float, float, float]
    orientation: str = "palm-forward"
    wrist: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def angles(self) -> dict[str, float]:
        """The 24 angles by DOF name."""
        out = dict(
            zip(
                ("thumb_cmc_flex", "thumb_cmc_abd", "thumb_mcp_flex", "thumb_mcp_abd"),
                map(float, self.thumb[:4]),
                strict=True,
            )
        )
        out["thumb_ip_flex"] = float(self.thumb[4])
        for name, (mcp, pip, dip, abd) in (
            ("index", self.index),
            ("middle", self.middle),
            ("ring", self.ring),
            ("pinky", self.pinky),
        ):
            out[f"{name}_mcp_flex"] = float(mcp)
            out[f"{name}_pip_flex"] = float(pip)
            out[f"{name}_dip_flex"] = float(dip)
            out[f"{name}_mcp_abd"] = float(abd)
        out["wrist_flex"], out["wrist_dev"], out["wrist_rot"] = map(float, self.wrist)
        return out

    def pose(self, hand: Hand = "right") -> HandPose:
        """The handshape as a single pose at the origin (a left hand is its mirror image)."""
        return HandPose.from_angles(
            self.angles(), quaternion_wxyz=ORIENTATIONS[self.orientation], hand=hand
        )

    def notes(self, kind: str) -> str:
        """Gesture notes: what it is and the description it was built from."""
        lines = [f"{kind}: {self.summary}", *self.described]
        return "\n".join(lines)


# Folded fingers of a closed fist: MCP and PIP at their static limits (90 / 110 deg, the engine's
# DEFAULT_LIMITS_DEG from hand_reference.yaml) and DIP near 2/3 PIP, so the fingertips reach the
# palm (the skinned mesh's fingertip-to-palm gap is <= 7 mm; tests/db/test_builtins.py measures it).
_FIST: Final = (90, 110, 70, 0)


LETTERS: Final[dict[str, Handshape]] = {
    "A": Handshape(
        "fist; thumb rests against the side of the index",
        (
            "thumb: extended, adducted alongside radial side of index (thumb up)",
            "index/middle/ring/little: flexed",
            "palm: palm forward",
        ),
        thumb=(-17, 9, 59, -7, 10),
        index=_FIST,
        middle=_FIST,
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-forward",
    ),
    "B": Handshape(
        "four fingers straight and together (adducted), thumb folded into palm",
        (
            "thumb: flexed across the palm (tucked)",
            "index/middle/ring/little: extended",
            "palm: palm forward",
        ),
        thumb=(2, -5, 75, 5, 63),
        index=(0, 0, 0, 0),
        middle=(0, 0, 0, 0),
        ring=(0, 0, 0, 0),
        pinky=(0, 0, 0, 0),
        orientation="palm-forward",
    ),
    "C": Handshape(
        "all fingers curved, hand forms a C; fingers do not touch thumb",
        (
            "thumb: curved, opposed to fingers, not touching",
            "index/middle/ring/little: curved",
            "palm: palm to the side (facing left for right hand)",
        ),
        thumb=(-21, 53, 20, -10, 77),
        index=(30, 40, 27, 0),
        middle=(30, 40, 27, 0),
        ring=(30, 40, 27, 0),
        pinky=(30, 40, 27, 0),
        orientation="palm-side",
    ),
    "D": Handshape(
        "index up; middle/ring/little curl to meet the thumb forming a circle",
        (
            "thumb: opposed; tip touches the middle finger tip",
            "index: extended",
            "middle/ring/little: curved to thumb",
            "palm: palm forward",
        ),
        thumb=(-11, 46, 41, -8, 72),
        index=(0, 0, 0, 0),
        middle=(60, 75, 50, 0),
        ring=(65, 75, 50, 0),
        pinky=(70, 75, 50, 0),
        orientation="palm-forward",
    ),
    "E": Handshape(
        "fingers bent at PIP/DIP with tips resting on/above the thumb",
        (
            "thumb: flexed across palm under fingertips",
            "index/middle/ring/little: hooked",
            "palm: palm forward",
        ),
        thumb=(33, 37, 80, -10, 80),
        index=(70, 105, 75, 0),
        middle=(70, 105, 75, 0),
        ring=(70, 105, 75, 0),
        pinky=(75, 105, 75, 0),
        orientation="palm-forward",
    ),
    "F": Handshape(
        "thumb-index circle; middle, ring, little up and spread",
        (
            "thumb: opposed; tip touches index tip (circle)",
            "index: flexed to thumb",
            "middle/ring/little: extended",
            "palm: palm forward",
        ),
        thumb=(-6, 31, 32, -9, 36),
        index=(50, 60, 40, 0),
        middle=(0, 0, 0, -3),
        ring=(0, 0, 0, 8),
        pinky=(0, 0, 0, 16),
        orientation="palm-forward",
    ),
    "G": Handshape(
        "index and thumb horizontal and parallel",
        (
            "thumb: extended parallel to index",
            "index: extended (points sideways)",
            "middle/ring/little: flexed",
            "palm: palm facing signer/side; index horizontal",
        ),
        thumb=(19, 0, 0, 0, 0),
        index=(0, 0, 0, 0),
        middle=_FIST,
        ring=_FIST,
        pinky=_FIST,
        orientation="horizontal",
    ),
    "H": Handshape(
        "index+middle together pointing sideways",
        (
            "thumb: rests across / between",
            "index: extended (sideways)",
            "middle: extended (sideways), together with index",
            "ring/little: flexed",
            "palm: palm facing signer; fingers horizontal",
        ),
        thumb=(4, 43, 52, -1, 58),
        index=(0, 0, 0, 0),
        middle=(0, 0, 0, 0),
        ring=_FIST,
        pinky=_FIST,
        orientation="horizontal",
    ),
    "I": Handshape(
        "little finger up, others in fist, thumb over fingers",
        (
            "thumb: flexed over index/middle",
            "index/middle/ring: flexed",
            "little: extended",
            "palm: palm forward",
        ),
        thumb=(-8, 41, 44, -6, 59),
        index=_FIST,
        middle=_FIST,
        ring=_FIST,
        pinky=(0, 0, 0, 5),
        orientation="palm-forward",
    ),
    "J": Handshape(
        "dynamic letter (this gesture: the handshape where the J motion ends)",
        (
            "thumb: flexed over index/middle",
            "index/middle/ring: flexed",
            "little: extended",
            "palm: starts palm forward, ends palm toward signer",
            "motion: I handshape; wrist/forearm twist while moving down-in-up so the "
            "little fingertip draws a J",
        ),
        thumb=(-8, 41, 44, -6, 59),
        index=_FIST,
        middle=_FIST,
        ring=_FIST,
        pinky=(0, 0, 0, 5),
        orientation="palm-in-side",  # the end of the J twist, turned by the forearm
    ),
    "K": Handshape(
        "index up, middle out, thumb at middle finger",
        (
            "thumb: extended; tip between index and middle (touches middle)",
            "index: extended up",
            "middle: extended forward/out (angled)",
            "ring/little: flexed",
            "palm: palm forward/side",
        ),
        thumb=(17, 10, 28, -3, 9),
        index=(0, 0, 0, 0),
        middle=(50, 10, 5, 0),
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-forward",
    ),
    "L": Handshape(
        "L shape",
        (
            "thumb: extended/abducted away from index (L)",
            "index: extended up",
            "middle/ring/little: flexed",
            "palm: palm forward",
        ),
        thumb=(-20, 5, 0, -5, -5),
        index=(0, 0, 0, 0),
        middle=_FIST,
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-forward",
    ),
    "M": Handshape(
        "three fingers drape over thumb",
        (
            "thumb: under index, middle, ring; tip at little-finger knuckle",
            "index/middle/ring: flexed over thumb",
            "little: flexed",
            "palm: palm forward",
        ),
        thumb=(11, 42, 67, 10, 68),
        index=(78, 88, 58, 0),
        middle=(78, 88, 58, 0),
        ring=(78, 88, 58, 0),
        pinky=_FIST,
        orientation="palm-forward",
    ),
    "N": Handshape(
        "two fingers drape over thumb",
        (
            "thumb: under index and middle; tip at ring knuckle",
            "index/middle: flexed over thumb",
            "ring/little: flexed",
            "palm: palm forward",
        ),
        thumb=(-22, 55, 75, 10, 80),
        index=(80, 90, 60, 0),
        middle=(80, 90, 60, 0),
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-forward",
    ),
    "O": Handshape(
        "all fingertips meet thumb tip forming O",
        (
            "thumb: opposed; tip touches fingertips",
            "index/middle/ring/little: curved to thumb",
            "palm: palm to the side/forward",
        ),
        thumb=(4, 32, 29, -5, 27),
        index=(45, 60, 40, 0),
        middle=(45, 65, 43, 0),
        ring=(45, 70, 46, 0),
        pinky=(45, 75, 50, 0),
        orientation="palm-side",
    ),
    "P": Handshape(
        "K handshape with palm down",
        (
            "thumb: extended; tip touches middle (as K)",
            "index: extended",
            "middle: extended, pointing down/out",
            "ring/little: flexed",
            "palm: palm down; hand rotated so middle points to floor",
        ),
        thumb=(17, 10, 28, -3, 9),
        index=(0, 0, 0, 0),
        middle=(50, 10, 5, 0),
        ring=_FIST,
        pinky=_FIST,
        orientation="forearm-across-palm-down",
        wrist=(20, 0, 0),  # the wrist bends the hand down, not the forearm
    ),
    "Q": Handshape(
        "G handshape pointing down",
        (
            "thumb: extended parallel to index, pointing down (as G)",
            "index: extended, pointing down",
            "middle/ring/little: flexed",
            "palm: palm down",
        ),
        thumb=(19, 0, 0, 0, 0),
        index=(0, 0, 0, 0),
        middle=_FIST,
        ring=_FIST,
        pinky=_FIST,
        orientation="forearm-across-palm-down",
        wrist=(70, 0, 0),  # the wrist bends the hand down, not the forearm
    ),
    "R": Handshape(
        "index and middle crossed",
        (
            "thumb: flexed onto ring-finger knuckle",
            "index: extended, crossed with middle",
            "middle: extended, crossed over/behind index",
            "ring/little: flexed",
            "palm: palm forward",
        ),
        thumb=(5, 41, 52, 0, 55),
        index=(10, 0, 0, -15),
        middle=(0, 0, 0, 5),
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-forward",
    ),
    "S": Handshape(
        "fist with thumb across the fingers",
        (
            "thumb: flexed across front of index and middle (over the middle phalanges)",
            "index/middle/ring/little: flexed",
            "palm: palm forward",
        ),
        thumb=(-6, 44, 56, -1, 45),
        index=_FIST,
        middle=_FIST,
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-forward",
    ),
    "T": Handshape(
        "thumb pokes up between index and middle",
        (
            "thumb: tip inserted between index and middle",
            "index: flexed/curved over thumb",
            "middle/ring/little: flexed",
            "palm: palm forward",
        ),
        thumb=(-6, 8, 51, 9, 43),
        index=(45, 103, 69, 0),
        middle=_FIST,
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-forward",
    ),
    "U": Handshape(
        "index+middle up together",
        (
            "thumb: flexed onto ring knuckle",
            "index: extended up",
            "middle: extended up, together with index",
            "ring/little: flexed",
            "palm: palm forward",
        ),
        thumb=(5, 41, 52, 0, 55),
        index=(0, 0, 0, 0),
        middle=(0, 0, 0, 0),
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-forward",
    ),
    "V": Handshape(
        "V",
        (
            "thumb: flexed onto ring knuckle",
            "index/middle: extended up, spread",
            "ring/little: flexed",
            "palm: palm forward",
        ),
        thumb=(5, 41, 52, 0, 55),
        index=(0, 0, 0, 15),
        middle=(0, 0, 0, -5),
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-forward",
    ),
    "W": Handshape(
        "three fingers up and apart",
        (
            "thumb: opposed onto little fingernail",
            "index/middle/ring: extended spread",
            "little: flexed",
            "palm: palm forward",
        ),
        thumb=(25, 19, 80, 9, 53),
        index=(0, 0, 0, 15),
        middle=(0, 0, 0, -2),
        ring=(0, 0, 0, 12),
        pinky=(75, 90, 60, 0),
        orientation="palm-forward",
    ),
    "X": Handshape(
        "index raised and bent like a hook",
        (
            "thumb: flexed onto middle finger",
            "index: hooked (MCP ~ext, PIP/DIP flexed)",
            "middle/ring/little: flexed",
            "palm: palm forward/side",
        ),
        thumb=(-9, 42, 44, -7, 63),
        index=(15, 90, 65, 0),
        middle=_FIST,
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-forward",
    ),
    "Y": Handshape(
        "thumb and little out",
        (
            "thumb: extended/abducted",
            "index/middle/ring: flexed",
            "little: extended",
            "palm: palm forward",
        ),
        thumb=(-20, 5, 0, -5, -5),
        index=_FIST,
        middle=_FIST,
        ring=_FIST,
        pinky=(0, 0, 0, 12),
        orientation="palm-forward",
    ),
    "Z": Handshape(
        "dynamic letter (this gesture: the handshape that draws the Z)",
        (
            "thumb: flexed onto middle finger",
            "index: extended pointing forward",
            "middle/ring/little: flexed",
            "palm: palm forward/down",
            "motion: index traces Z in the air: out, diagonally down-back, out again",
        ),
        thumb=(-9, 42, 44, -7, 63),
        index=(0, 0, 0, 0),
        middle=_FIST,
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-forward",
        wrist=(30, 0, 0),  # the hand tips forward at the wrist: the index points ahead
    ),
}
NUMBERS: Final[dict[str, Handshape]] = {
    "0": Handshape(
        "O handshape",
        (
            "thumb: opposed, tip touching fingertips (O)",
            "index/middle/ring/little: curved to thumb",
            "palm: palm to the side (left for right hand)",
        ),
        thumb=(4, 32, 29, -5, 27),
        index=(45, 60, 40, 0),
        middle=(45, 65, 43, 0),
        ring=(45, 70, 46, 0),
        pinky=(45, 75, 50, 0),
        orientation="palm-side",
    ),
    "1": Handshape(
        "index up",
        (
            "thumb: opposed, pad restrains the middle finger",
            "index: extended",
            "middle/ring/little: flexed",
            "palm: palm toward signer (counting)",
        ),
        thumb=(-9, 42, 44, -7, 63),
        index=(0, 0, 0, 0),
        middle=_FIST,
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-in",
    ),
    "2": Handshape(
        "V shape",
        (
            "thumb: opposed over ring/little",
            "index/middle: extended spread",
            "ring/little: flexed",
            "palm: palm toward signer",
        ),
        thumb=(12, 38, 58, 5, 52),
        index=(0, 0, 0, 15),
        middle=(0, 0, 0, -5),
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-in",
    ),
    "3": Handshape(
        "thumb, index, middle extended and spread",
        (
            "thumb/index/middle: extended",
            "ring/little: flexed",
            "palm: palm toward signer",
        ),
        thumb=(-20, 5, 0, -5, -5),
        index=(0, 0, 0, 12),
        middle=(0, 0, 0, -5),
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-in",
    ),
    "4": Handshape(
        "four fingers spread",
        (
            "thumb: opposed, closed to the palm",
            "index/middle/ring/little: extended spread",
            "palm: palm toward signer",
        ),
        thumb=(2, -5, 75, 5, 63),
        index=(0, 0, 0, 15),
        middle=(0, 0, 0, 0),
        ring=(0, 0, 0, 10),
        pinky=(0, 0, 0, 20),
        orientation="palm-in",
    ),
    "5": Handshape(
        "open 5",
        (
            "thumb: extended, unopposed",
            "index/middle/ring/little: extended spread",
            "palm: palm toward signer",
        ),
        thumb=(-20, 5, 0, -5, -5),
        index=(0, 0, 0, 15),
        middle=(0, 0, 0, 0),
        ring=(0, 0, 0, 10),
        pinky=(0, 0, 0, 20),
        orientation="palm-in",
    ),
    "6": Handshape(
        "thumb touches little finger",
        (
            "thumb: opposed across palm, tip on little fingernail",
            "index/middle/ring: extended spread",
            "little: flexed to thumb",
            "palm: palm out (away from signer)",
        ),
        thumb=(25, 19, 80, 9, 53),
        index=(0, 0, 0, 15),
        middle=(0, 0, 0, -2),
        ring=(0, 0, 0, 12),
        pinky=(75, 90, 60, 0),
        orientation="palm-forward",
    ),
    "7": Handshape(
        "thumb touches ring finger",
        (
            "thumb: opposed, tip on ring fingernail",
            "index/middle/little: extended spread",
            "ring: flexed to thumb",
            "palm: palm out",
        ),
        thumb=(2, 46, 60, 10, 78),
        index=(0, 0, 0, 15),
        middle=(0, 0, 0, -2),
        ring=(65, 85, 55, 0),
        pinky=(0, 0, 0, 15),
        orientation="palm-forward",
    ),
    "8": Handshape(
        "thumb touches middle finger",
        (
            "thumb: opposed, tip on middle fingernail",
            "index/ring/little: extended spread",
            "middle: flexed to thumb",
            "palm: palm out",
        ),
        thumb=(-13, 46, 45, -2, 78),
        index=(0, 0, 0, 15),
        middle=(60, 80, 55, 0),
        ring=(0, 0, 0, 10),
        pinky=(0, 0, 0, 20),
        orientation="palm-forward",
    ),
    "9": Handshape(
        "thumb touches index (= F)",
        (
            "thumb: opposed, tip touches index tip (F handshape)",
            "index: flexed to thumb",
            "middle/ring/little: extended",
            "palm: palm out",
        ),
        thumb=(-6, 31, 32, -9, 36),
        index=(50, 60, 40, 0),
        middle=(0, 0, 0, -3),
        ring=(0, 0, 0, 8),
        pinky=(0, 0, 0, 16),
        orientation="palm-forward",
    ),
}
BASIC: Final[dict[str, Handshape]] = {
    "open": Handshape(
        "flat open hand (the rest pose)",
        (),
        thumb=(0, 0, 0, 0, 0),
        index=(0, 0, 0, 0),
        middle=(0, 0, 0, 0),
        ring=(0, 0, 0, 0),
        pinky=(0, 0, 0, 0),
        orientation="palm-forward",
    ),
    "fist": Handshape(
        "fist, thumb across the fingers",
        (),
        thumb=(-6, 44, 56, -1, 45),
        index=_FIST,
        middle=_FIST,
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-forward",
    ),
    "point": Handshape(
        "index extended, others in a fist",
        (),
        # the thumb's pad on the middle finger, as in the ASL 1 and Z handshapes (yaml
        # asl.numbers "1": "opposed, pad restrains the middle finger"; Z: "flexed onto middle
        # finger"); it stood out beside the fist before, a placement a real pointing hand has not
        thumb=(-9, 42, 44, -7, 63),
        index=(0, 0, 0, 0),
        middle=_FIST,
        ring=_FIST,
        pinky=_FIST,
        orientation="palm-forward",
        wrist=(30, 0, 0),  # the index points ahead by wrist flexion, the forearm stays upright
    ),
    "ok": Handshape(
        "thumb and index tips touch in a ring, other fingers extended",
        (),
        thumb=(-6, 31, 32, -9, 36),
        index=(50, 60, 40, 0),
        middle=(0, 0, 0, -3),
        ring=(0, 0, 0, 8),
        pinky=(0, 0, 0, 16),
        orientation="palm-forward",
    ),
    "thumbs-up": Handshape(
        "fist with the thumb extended upward",
        (),
        thumb=(-20, 5, 0, -5, -5),
        index=_FIST,
        middle=_FIST,
        ring=_FIST,
        pinky=_FIST,
        orientation="horizontal",
    ),
    "pinch": Handshape(
        "precision pinch: thumb tip meets index tip",
        (),
        thumb=(26, 37, 1, 0, 0),
        index=(45, 50, 33, 0),
        middle=(35, 45, 30, 0),
        ring=(40, 50, 33, 0),
        pinky=(45, 55, 37, 0),
        orientation="palm-side",
    ),
    "grasp": Handshape(
        "power grasp around a cylinder",
        (),
        thumb=(25, 46, 0, 0, 0),
        index=(50, 65, 43, 0),
        middle=(55, 65, 43, 0),
        ring=(60, 65, 43, 0),
        pinky=(65, 65, 43, 0),
        orientation="palm-side",
    ),
}
