"""Export an animation to BVH (Biovision Hierarchy), for Blender and other BVH readers.

The hierarchy is the kinematic chain of :mod:`vhand_live.model.kinematics`, one BVH joint per
hand joint, named after the keypoint at that joint::

    forearm (ROOT: position + rotation = the pose's root)
      wrist              Yrotation Xrotation Zrotation = (-wrist_rot, wrist_flex, wrist_dev)
        thumb_cmc        Zrotation Xrotation Yrotation = (cmc_flex - splay, cmc_abd, twist)
          thumb_mcp      Zrotation Xrotation           = (mcp_abd, mcp_flex)
            thumb_ip     Xrotation                     = (ip_flex)
        index_mcp        Zrotation Xrotation           = (-mcp_abd, mcp_flex)   (ring, pinky: +)
          index_pip      Xrotation                     = (pip_flex)
            index_dip    Xrotation                     = (dip_flex)

BVH composes a joint's rotation channels in the order listed, so these channels are the model's
own joint angles: the thumb's constant rest splay and axial twist (skeleton constants) fold into
its CMC channels, and a left hand negates the Y and Z channels and the offsets' x (its chain is
the right one mirrored through x = 0). Offsets are in centimetres (BVH readers' usual unit);
the root channels are ``Xposition Yposition Zposition Zrotation Xrotation Yrotation``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Final

import numpy as np
from numpy.typing import NDArray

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
FINGER_NAMES: Final = ("index", "middle", "ring", "pinky")


def root_euler_zxy_deg(quaternion_wxyz: FloatArray) -> FloatArray:
    """(N, 3) angles (z, x, y) in degrees with ``R = Rz(z) Rx(x) Ry(y)`` for (N, 4) quaternions."""
    m = quat_to_matrix(np.asarray(quaternion_wxyz, dtype=np.float64))
    x = np.arcsin(np.clip(m[:, 2, 1], -1.0, 1.0))
    y = np.arctan2(-m[:, 2, 0], m[:, 2, 2])
    z = np.arctan2(-m[:, 0, 1], m[:, 1, 1])
    return np.degrees(np.stack([z, x, y], axis=1))


def bvh_channels(poses: HandPose) -> FloatArray:
    """(N, C) BVH motion values, in the hierarchy's channel order (see the module docstring)."""
    a = poses.angles_deg
    n = len(poses)
    mirror = -1.0 if poses.hand == "left" else 1.0
    cols: list[FloatArray] = [
        poses.root_position_m * CM_PER_M,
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
        np.stack([mirror * a[:, 3], a[:, 2]], axis=1),
        a[:, 4:5],
    ]
    for f in range(4):
        cols.append(np.stack([mirror * ABDUCTION_SIGN[f] * a[:, MCP_ABD[f]], a[:, MCP_FLEX[f]]], 1))
        cols.append(a[:, PIP_FLEX[f] : PIP_FLEX[f] + 1])
        cols.append(a[:, DIP_FLEX[f] : DIP_FLEX[f] + 1])
    return np.concatenate(cols, axis=1)


def _offset(v: FloatArray, mirror: float) -> str:
    x, y, z = (float(c) * CM_PER_M for c in v)
    return f"OFFSET {mirror * x:.6f} {y:.6f} {z:.6f}"


def bvh_hierarchy(skeleton: HandSkeleton, hand: str = "right") -> str:
    """The HIERARCHY section for a skeleton (hand ``"right"`` or ``"left"``)."""
    mirror = -1.0 if hand == "left" else 1.0
    lines = [
        "HIERARCHY",
        "ROOT forearm",
        "{",
        "  OFFSET 0.000000 0.000000 0.000000",
        "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
        "  JOINT wrist",
        "  {",
        "    OFFSET 0.000000 0.000000 0.000000",
        "    CHANNELS 3 Yrotation Xrotation Zrotation",
    ]
    digits = (("thumb", ("cmc", "mcp", "ip")), *((f, ("mcp", "pip", "dip")) for f in FINGER_NAMES))
    for d, (digit, joints) in enumerate(digits):
        seg = skeleton.segment_length_m[d]
        channels = (
            ("3 Zrotation Xrotation Yrotation", "2 Zrotation Xrotation", "1 Xrotation")
            if digit == "thumb"
            else ("2 Zrotation Xrotation", "1 Xrotation", "1 Xrotation")
        )
        offsets = (skeleton.base_offset_m[d], np.array([0.0, seg[0], 0.0]), [0.0, seg[1], 0.0])
        indent = "    "
        for joint, chan, off in zip(joints, channels, offsets, strict=True):
            lines += [
                f"{indent}JOINT {digit}_{joint}",
                f"{indent}{{",
                f"{indent}  {_offset(np.asarray(off), mirror)}",
                f"{indent}  CHANNELS {chan}",
            ]
            indent += "  "
        lines += [
            f"{indent}End Site",
            f"{indent}{{",
            f"{indent}  {_offset(np.array([0.0, seg[2], 0.0]), mirror)}",
            f"{indent}}}",
        ]
        for _ in joints:
            indent = indent[:-2]
            lines.append(f"{indent}}}")
    lines += ["  }", "}"]
    return "\n".join(lines) + "\n"


def bvh_text(times_s: FloatArray, poses: HandPose, skeleton: HandSkeleton, fps: float) -> str:
    """A whole BVH file for poses sampled at ``fps``."""
    values = bvh_channels(poses)
    motion = [
        "MOTION",
        f"Frames: {len(poses)}",
        f"Frame Time: {1.0 / fps:.6f}",
        *(" ".join(f"{v:.6f}" for v in row) for row in values),
    ]
    return bvh_hierarchy(skeleton, poses.hand) + "\n".join(motion) + "\n"


def write_bvh(
    animation: Animation, out: str | Path, *, fps: float = 20.0, speed: float = 1.0
) -> Path:
    """Sample ``animation`` (constraint-projected) at ``fps`` and write it as BVH."""
    if not (math.isfinite(fps) and fps > 0):
        from vhand_live.errors import ConfigError

        raise ConfigError(f"fps must be positive, got {fps!r}")
    times, poses = animation.sample(fps, speed)
    # A final sample off the frame grid (the exact end) cannot be timed in BVH: drop it.
    on_grid = np.isclose(times * fps, np.round(times * fps))
    poses = HandPose(
        poses.angles_deg[on_grid],
        poses.root_position_m[on_grid],
        poses.root_quaternion_wxyz[on_grid],
        poses.hand,
    )
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        bvh_text(times[on_grid], poses, HandSkeleton.from_size(animation.hand_size), fps)
    )
    return path
