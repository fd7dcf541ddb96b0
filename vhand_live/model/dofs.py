"""The 24 joint degrees of freedom, named exactly as in the public interface.

Sign conventions (degrees): flexion positive, extension negative; abduction positive = away
from the middle finger's axis (thumb: away from the palm / index metacarpal; the middle
finger itself: toward the radial (thumb) side); ``wrist_dev`` positive = ulnar deviation;
``wrist_rot`` positive = pronation.
"""

from __future__ import annotations

from typing import Final

FINGERS: Final = ("index", "middle", "ring", "pinky")
DIGITS: Final = ("thumb", *FINGERS)

DOF_NAMES: Final[tuple[str, ...]] = (
    "thumb_cmc_flex",
    "thumb_cmc_abd",
    "thumb_mcp_flex",
    "thumb_mcp_abd",
    "thumb_ip_flex",
    "index_mcp_flex",
    "index_mcp_abd",
    "index_pip_flex",
    "index_dip_flex",
    "middle_mcp_flex",
    "middle_mcp_abd",
    "middle_pip_flex",
    "middle_dip_flex",
    "ring_mcp_flex",
    "ring_mcp_abd",
    "ring_pip_flex",
    "ring_dip_flex",
    "pinky_mcp_flex",
    "pinky_mcp_abd",
    "pinky_pip_flex",
    "pinky_dip_flex",
    "wrist_flex",
    "wrist_dev",
    "wrist_rot",
)
NUM_DOFS: Final = len(DOF_NAMES)
DOF_INDEX: Final[dict[str, int]] = {name: i for i, name in enumerate(DOF_NAMES)}

# Column indices grouped the way kinematics and constraints use them.
THUMB_CMC_FLEX: Final = DOF_INDEX["thumb_cmc_flex"]
THUMB_CMC_ABD: Final = DOF_INDEX["thumb_cmc_abd"]
THUMB_MCP_FLEX: Final = DOF_INDEX["thumb_mcp_flex"]
THUMB_MCP_ABD: Final = DOF_INDEX["thumb_mcp_abd"]
THUMB_IP_FLEX: Final = DOF_INDEX["thumb_ip_flex"]
MCP_FLEX: Final = tuple(DOF_INDEX[f"{f}_mcp_flex"] for f in FINGERS)
MCP_ABD: Final = tuple(DOF_INDEX[f"{f}_mcp_abd"] for f in FINGERS)
PIP_FLEX: Final = tuple(DOF_INDEX[f"{f}_pip_flex"] for f in FINGERS)
DIP_FLEX: Final = tuple(DOF_INDEX[f"{f}_dip_flex"] for f in FINGERS)
WRIST_FLEX: Final = DOF_INDEX["wrist_flex"]
WRIST_DEV: Final = DOF_INDEX["wrist_dev"]
WRIST_ROT: Final = DOF_INDEX["wrist_rot"]
WRIST_DOFS: Final = (WRIST_FLEX, WRIST_DEV, WRIST_ROT)

# The 21 keypoints in MediaPipe Hands order (hand_reference.yaml keypoints.mediapipe_21).
KEYPOINT_NAMES: Final[tuple[str, ...]] = (
    "wrist",
    "thumb_cmc",
    "thumb_mcp",
    "thumb_ip",
    "thumb_tip",
    "index_mcp",
    "index_pip",
    "index_dip",
    "index_tip",
    "middle_mcp",
    "middle_pip",
    "middle_dip",
    "middle_tip",
    "ring_mcp",
    "ring_pip",
    "ring_dip",
    "ring_tip",
    "pinky_mcp",
    "pinky_pip",
    "pinky_dip",
    "pinky_tip",
)
NUM_KEYPOINTS: Final = len(KEYPOINT_NAMES)
# Keypoint chains wrist -> tip per digit (thumb, index, middle, ring, pinky).
KEYPOINT_CHAINS: Final = tuple((0, 1 + 4 * d, 2 + 4 * d, 3 + 4 * d, 4 + 4 * d) for d in range(5))
# Parent of each keypoint in the kinematic tree (-1 for the wrist).
KEYPOINT_PARENTS: Final[tuple[int, ...]] = (-1, *(0 if i % 4 == 1 else i - 1 for i in range(1, 21)))


def dof_index(name: str) -> int:
    """Column of a DOF name; raises :class:`~vhand_live.errors.PoseError` for unknown names."""
    from vhand_live.errors import PoseError

    try:
        return DOF_INDEX[name]
    except KeyError:
        raise PoseError(
            f"unknown DOF name {name!r}; expected one of: {', '.join(DOF_NAMES)}"
        ) from None
