"""Export an animation to BVH (Biovision Hierarchy), for Blender and other BVH readers.

The hierarchy is the kinematic chain of :mod:`vhand_live.model.kinematics`, one BVH joint per
hand joint, named after the keypoint at that joint::

    forearm (ROOT: position + rotation = the pose's root)
      wrist              Yrotation Xrotation Zrotation = (-wrist_rot, wrist_flex, wrist_dev)
        thumb_cmc        Zrotation Xrotation Yrotation = (cmc_flex - splay, cmc_abd, twist)
          thumb_mcp      Zrotation Xrotation Yrotation = (mcp_abd, mcp_flex, 0)
            thumb_ip     Zrotation Xrotation Yrotation = (0, ip_flex, 0)
        index_mcp        Zrotation Xrotation Yrotation = (-mcp_abd, mcp_flex, 0) (ring, pinky: +)
          index_pip      Zrotation Xrotation Yrotation = (0, pip_flex, 0)
            index_dip    Zrotation Xrotation Yrotation = (0, dip_flex, 0)

BVH composes a joint's rotation channels in the order listed, so these channels are the model's
own joint angles: the thumb's constant rest splay and axial twist (skeleton constants) fold into
its CMC channels, and a left hand negates the Y and Z channels and the offsets' x (its chain is
the right one mirrored through x = 0). Every joint carries all three rotation channels, even
where the hand has only one or two degrees of freedom (the unused ones stay 0): Blender's
importer, like most BVH readers, takes only the six three-axis orders (``XYZ`` ... ``ZYX``).
Offsets and root positions are in metres by default (a hand is 0.19 m long at Blender's default
scale); ``unit="cm"`` or ``"mm"`` writes the units some other BVH tools assume. The root channels
are ``Xposition Yposition Zposition Zrotation Xrotation Yrotation``.

A two-hand animation is one file with two roots, ``right_forearm`` then ``left_forearm`` (every
joint name prefixed by its hand, ``right_index_pip``, ...), each root at its own hand's stored
placement, and each motion line holding the right hand's channels then the left's. One file
keeps the two hands on one clock and their placement relative to each other; BVH allows several
roots, and Blender's importer makes one armature holding both skeletons (34 bones). A reader
that takes only a file's first root (the Python ``bvh`` package does) sees the right hand. Each
root's offsets are its own hand's skeleton, at the size the animation keeps for that hand.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Final

import numpy as np
from numpy.typing import NDArray

from vhand_live.db.posejson import HandPoses
from vhand_live.model.dofs import DIP_FLEX, MCP_ABD, MCP_FLEX, PIP_FLEX
from vhand_live.model.pose import HandPose
from vhand_live.model.rotations import quat_to_matrix
from vhand_live.model.skeleton import (
    ABDUCTION_SIGN,
    THUMB_AXIAL_TWIST_DEG,
    THUMB_REST_SPLAY_DEG,
    HandSkeleton,
)

if TYPE_CHECKING:
    from vhand_live.db.records import Animation

FloatArray = NDArray[np.float64]
CM_PER_M: Final = 100.0
# Length units a BVH file can be written in, as the number of file units per metre.
BVH_UNITS: Final = {"m": 1.0, "cm": 100.0, "mm": 1000.0}
DEFAULT_BVH_UNIT: Final = "m"
FINGER_NAMES: Final = ("index", "middle", "ring", "pinky")


def root_euler_zxy_deg(quaternion_wxyz: FloatArray) -> FloatArray:
    """(N, 3) angles (z, x, y) in degrees with ``R = Rz(z) Rx(x) Ry(y)`` for (N, 4) quaternions."""
    m = quat_to_matrix(np.asarray(quaternion_wxyz, dtype=np.float64))
    x = np.arcsin(np.clip(m[:, 2, 1], -1.0, 1.0))
    y = np.arctan2(-m[:, 2, 0], m[:, 2, 2])
    z = np.arctan2(-m[:, 0, 1], m[:, 1, 1])
    return np.degrees(np.stack([z, x, y], axis=1))


def units_per_metre(unit: str) -> float:
    """File units per metre for ``unit`` (one of :data:`BVH_UNITS`); a ConfigError otherwise."""
    try:
        return BVH_UNITS[unit]
    except (KeyError, TypeError):
        from vhand_live.errors import ConfigError

        raise ConfigError(f"BVH unit must be one of {', '.join(BVH_UNITS)}, got {unit!r}") from None


def bvh_channels(poses: HandPose, *, unit: str = DEFAULT_BVH_UNIT) -> FloatArray:
    """(N, C) BVH motion values, in the hierarchy's channel order (see the module docstring)."""
    scale = units_per_metre(unit)
    a = poses.angles_deg
    n = len(poses)
    zero = np.zeros(n)
    mirror = -1.0 if poses.hand == "left" else 1.0
    cols: list[FloatArray] = [
        poses.root_position_m * scale,
        root_euler_zxy_deg(poses.root_quaternion_wxyz),
        np.stack([mirror * -a[:, 23], a[:, 21], mirror * a[:, 22]], axis=1),
        np.stack(
            [
                mirror * (a[:, 0] - THUMB_REST_SPLAY_DEG),
                a[:, 1],
                np.full(n, mirror * THUMB_AXIAL_TWIST_DEG),
            ],
            axis=1,
        ),
        np.stack([mirror * a[:, 3], a[:, 2], zero], axis=1),
        np.stack([zero, a[:, 4], zero], axis=1),
    ]
    for f in range(4):
        abd = mirror * ABDUCTION_SIGN[f] * a[:, MCP_ABD[f]]
        cols.append(np.stack([abd, a[:, MCP_FLEX[f]], zero], axis=1))
        cols.append(np.stack([zero, a[:, PIP_FLEX[f]], zero], axis=1))
        cols.append(np.stack([zero, a[:, DIP_FLEX[f]], zero], axis=1))
    return np.concatenate(cols, axis=1)


def _offset(v: FloatArray, mirror: float, scale: float) -> str:
    x, y, z = (float(c) * scale for c in v)
    return f"OFFSET {mirror * x:.6f} {y:.6f} {z:.6f}"


def bvh_hierarchy(
    skeleton: HandSkeleton, hand: str = "right", *, unit: str = DEFAULT_BVH_UNIT
) -> str:
    """The HIERARCHY section for a skeleton (hand ``"right"`` or ``"left"``)."""
    return "\n".join(["HIERARCHY", *_root_lines(skeleton, hand, unit, "")]) + "\n"


# One skeleton for every hand, or each hand's own.
Skeletons = HandSkeleton | Mapping[str, HandSkeleton]


def _skeleton_of(skeleton: Skeletons, hand: str) -> HandSkeleton:
    return skeleton if isinstance(skeleton, HandSkeleton) else skeleton[hand]


def bvh_hierarchy_hands(
    skeleton: Skeletons, hands: tuple[str, ...], *, unit: str = DEFAULT_BVH_UNIT
) -> str:
    """The HIERARCHY section of one root per hand, joint names prefixed ``right_``/``left_``;
    ``skeleton`` is every hand's or a ``{hand: skeleton}`` map."""
    lines = ["HIERARCHY"]
    for hand in hands:
        lines += _root_lines(_skeleton_of(skeleton, hand), hand, unit, f"{hand}_")
    return "\n".join(lines) + "\n"


def _root_lines(skeleton: HandSkeleton, hand: str, unit: str, prefix: str) -> list[str]:
    scale = units_per_metre(unit)
    mirror = -1.0 if hand == "left" else 1.0
    lines = [
        f"ROOT {prefix}forearm",
        "{",
        "  OFFSET 0.000000 0.000000 0.000000",
        "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
        f"  JOINT {prefix}wrist",
        "  {",
        "    OFFSET 0.000000 0.000000 0.000000",
        "    CHANNELS 3 Yrotation Xrotation Zrotation",
    ]
    digits = (("thumb", ("cmc", "mcp", "ip")), *((f, ("mcp", "pip", "dip")) for f in FINGER_NAMES))
    for d, (digit, joints) in enumerate(digits):
        seg = skeleton.segment_length_m[d]
        offsets = (skeleton.base_offset_m[d], np.array([0.0, seg[0], 0.0]), [0.0, seg[1], 0.0])
        indent = "    "
        for joint, off in zip(joints, offsets, strict=True):
            lines += [
                f"{indent}JOINT {prefix}{digit}_{joint}",
                f"{indent}{{",
                f"{indent}  {_offset(np.asarray(off), mirror, scale)}",
                f"{indent}  CHANNELS 3 Zrotation Xrotation Yrotation",
            ]
            indent += "  "
        lines += [
            f"{indent}End Site",
            f"{indent}{{",
            f"{indent}  {_offset(np.array([0.0, seg[2], 0.0]), mirror, scale)}",
            f"{indent}}}",
        ]
        for _ in joints:
            indent = indent[:-2]
            lines.append(f"{indent}}}")
    lines += ["  }", "}"]
    return lines


def bvh_text(
    times_s: FloatArray,
    poses: HandPose | HandPoses,
    skeleton: Skeletons,
    fps: float,
    *,
    unit: str = DEFAULT_BVH_UNIT,
) -> str:
    """A whole BVH file for poses sampled at ``fps`` (frame ``k`` plays at ``k / fps``);
    ``{"right": poses, "left": poses}`` (same length) writes the two-root file. ``skeleton``
    is every hand's or a ``{hand: skeleton}`` map of each hand's own."""
    if isinstance(poses, HandPose):
        header = bvh_hierarchy(_skeleton_of(skeleton, poses.hand), poses.hand, unit=unit)
        values = bvh_channels(poses, unit=unit)
        n = len(poses)
    else:
        hands = tuple(h for h in ("right", "left") if h in poses)
        if len(hands) == 1:
            return bvh_text(times_s, poses[hands[0]], skeleton, fps, unit=unit)  # type: ignore[index]
        header = bvh_hierarchy_hands(skeleton, hands, unit=unit)
        batches = [poses[h] for h in hands]  # type: ignore[index]
        values = np.concatenate([bvh_channels(b, unit=unit) for b in batches], axis=1)
        n = len(batches[0])
    motion = [
        "MOTION",
        f"Frames: {n}",
        f"Frame Time: {1.0 / fps:.6f}",
        *(" ".join(f"{v:.6f}" for v in row) for row in values),
    ]
    return header + "\n".join(motion) + "\n"


def write_bvh(
    animation: Animation,
    out: str | Path,
    *,
    fps: float = 20.0,
    speed: float = 1.0,
    unit: str = DEFAULT_BVH_UNIT,
) -> Path:
    """Sample ``animation`` (constraint-projected) at ``fps`` and write it as BVH.

    BVH frames sit on a fixed grid of ``1 / fps``; when the animation's end falls between two
    grid times, its final pose is written at the next grid time, so the last keyframe is always
    in the file (held for under one frame longer than the animation lasts). A two-hand
    animation writes one file with a root per hand (see the module docstring).
    """
    if not (math.isfinite(fps) and fps > 0):
        from vhand_live.errors import ConfigError

        raise ConfigError(f"fps must be positive, got {fps!r}")
    units_per_metre(unit)  # validate before sampling or writing anything
    times, poses = animation.sample_hands(fps, speed)
    grid_times = np.arange(len(times), dtype=np.float64) / fps
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    skeletons: dict[str, HandSkeleton] = {
        hand: HandSkeleton.from_size(s) for hand, s in animation.hand_sizes.items()
    }
    path.write_text(bvh_text(grid_times, poses, skeletons, fps, unit=unit))
    return path
