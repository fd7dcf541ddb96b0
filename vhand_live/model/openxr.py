"""The OpenXR ``XR_EXT_hand_tracking`` 26-joint view of the hand, for apps that speak OpenXR.

Joint order is ``XrHandJointEXT``: palm, wrist, then per digit metacarpal, proximal,
intermediate, distal, tip (the thumb has no intermediate). Each joint pose follows the
extension's convention: ``-z`` along the bone toward the fingertip, ``+y`` out of the back of
the hand (dorsal), ``+x = y cross z``; positions are the joint centres in metres.
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import NDArray

from vhand_live.model.kinematics import HandFrames, HandKinematics
from vhand_live.model.pose import HandPose

FloatArray = NDArray[np.float64]

OPENXR_JOINT_NAMES: Final = (
    "palm",
    "wrist",
    "thumb_metacarpal",
    "thumb_proximal",
    "thumb_distal",
    "thumb_tip",
    "index_metacarpal",
    "index_proximal",
    "index_intermediate",
    "index_distal",
    "index_tip",
    "middle_metacarpal",
    "middle_proximal",
    "middle_intermediate",
    "middle_distal",
    "middle_tip",
    "ring_metacarpal",
    "ring_proximal",
    "ring_intermediate",
    "ring_distal",
    "ring_tip",
    "little_metacarpal",
    "little_proximal",
    "little_intermediate",
    "little_distal",
    "little_tip",
)
NUM_OPENXR_JOINTS: Final = 26


def openxr_joints(kin: HandKinematics, pose: HandPose) -> tuple[FloatArray, FloatArray]:
    """OpenXR hand joints for every pose.

    Returns
    -------
    position_m : (N, 26, 3)
    rotation : (N, 26, 3, 3) ``world_from_joint`` in the OpenXR joint convention.
    """
    frames = kin.frames(pose)
    return _from_frames(kin, pose, frames)


def _from_frames(
    kin: HandKinematics, pose: HandPose, frames: HandFrames
) -> tuple[FloatArray, FloatArray]:
    n = len(pose)
    sk = kin.skeleton
    pos = np.empty((n, NUM_OPENXR_JOINTS, 3))
    rot = np.empty((n, NUM_OPENXR_JOINTS, 3, 3))
    # Our frames: +y distal, +z palmar. OpenXR: z = -distal, y = dorsal = -palmar.
    src_rot = frames.rotation
    wrist_rot = src_rot[:, 0]
    mirror = np.diag([-1.0, 1.0, 1.0]) if pose.hand == "left" else np.eye(3)
    world_from_wrist_pos = frames.position_m[:, 0]

    def to_xr(r: FloatArray) -> FloatArray:
        distal, palmar = r[..., :, 1], r[..., :, 2]
        z = -distal
        y = -palmar
        x = np.cross(y, z)
        return np.stack([x, y, z], axis=-1)

    def wrist_point(local: FloatArray) -> FloatArray:
        return world_from_wrist_pos + np.einsum("nij,j->ni", wrist_rot, mirror @ local)

    # palm: centre of the middle metacarpal; wrist: the wrist joint
    palm_local = 0.5 * (sk.cmc_offset_m[2] + sk.base_offset_m[2])
    pos[:, 0] = wrist_point(palm_local)
    rot[:, 0] = to_xr(wrist_rot)
    pos[:, 1] = world_from_wrist_pos
    rot[:, 1] = to_xr(wrist_rot)
    # thumb: metacarpal (CMC), proximal (MCP), distal (IP), tip
    for j, node in enumerate((1, 2, 3, 4)):
        pos[:, 2 + j] = frames.position_m[:, node]
        rot[:, 2 + j] = to_xr(src_rot[:, node])
    for f in range(4):
        first = 6 + 5 * f
        base_node = 5 + 4 * f
        pos[:, first] = wrist_point(sk.cmc_offset_m[f + 1])
        rot[:, first] = to_xr(wrist_rot)
        for j in range(4):
            pos[:, first + 1 + j] = frames.position_m[:, base_node + j]
            rot[:, first + 1 + j] = to_xr(src_rot[:, base_node + j])
    return pos, rot
