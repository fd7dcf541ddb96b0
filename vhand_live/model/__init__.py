"""The articulated hand: DOF names, poses, skeleton, forward kinematics."""

from vhand_live.model.dofs import DOF_INDEX, DOF_NAMES, KEYPOINT_NAMES, NUM_DOFS, NUM_KEYPOINTS
from vhand_live.model.kinematics import HandFrames, HandKinematics, kinematics_for
from vhand_live.model.pose import POSE_SCHEMA, Hand, HandPose
from vhand_live.model.skeleton import HAND_SIZE_PRESETS, HandSize, HandSkeleton, hand_size

__all__ = [
    "DOF_INDEX",
    "DOF_NAMES",
    "HAND_SIZE_PRESETS",
    "KEYPOINT_NAMES",
    "NUM_DOFS",
    "NUM_KEYPOINTS",
    "POSE_SCHEMA",
    "Hand",
    "HandFrames",
    "HandKinematics",
    "HandPose",
    "HandSize",
    "HandSkeleton",
    "hand_size",
    "kinematics_for",
]
