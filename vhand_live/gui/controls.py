"""What the Thumb, Finger and Wrist control panels show: which DOF each dial or slider drives.

The paper (section 4.3) gives the layout: per finger a dial for the flexion of each joint (DIP
on the left, PIP in the middle, MCP on the right) and a slider for MCP abduction; for the thumb
three dials (CMC, MCP, IP flexion) and two sliders (CMC, MCP abduction); for the wrist three dials
(bending, side-to-side, twisting) and three sliders (the displacements in x, y, z).

Widget ranges are the joint limits recommended in hand_reference.yaml (``joints.*``): a control
never offers an angle the hand cannot take. With the hand constraints on, the constraint engine
has the last word on the value that is kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, Literal

from vhand_live.model.dofs import FINGERS

Widget = Literal["dial", "slider"]


@dataclass(frozen=True)
class JointControl:
    """One control: the DOF it drives, its label, widget kind and range in degrees."""

    dof: str
    label: str
    widget: Widget
    min_deg: float
    max_deg: float


# hand_reference.yaml joints.finger_MCP_abduction_adduction.recommended_for_twin
_MCP_ABD_RANGE_DEG: Final = {
    "index": (-15.0, 20.0),
    "middle": (-10.0, 10.0),
    "ring": (-15.0, 15.0),
    "pinky": (-20.0, 25.0),
}


def finger_controls(finger: str) -> tuple[JointControl, ...]:
    """DIP, PIP, MCP flexion dials and the MCP abduction slider of one finger."""
    lo, hi = _MCP_ABD_RANGE_DEG[finger]
    return (
        # joints.finger_DIP_flexion_extension.recommended_for_twin
        JointControl(f"{finger}_dip_flex", "DIP", "dial", -10.0, 90.0),
        # joints.finger_PIP_flexion_extension.recommended_for_twin
        JointControl(f"{finger}_pip_flex", "PIP", "dial", 0.0, 110.0),
        # joints.finger_MCP_flexion_extension.recommended_for_twin
        JointControl(f"{finger}_mcp_flex", "MCP", "dial", -30.0, 90.0),
        JointControl(f"{finger}_mcp_abd", "MCP side", "slider", lo, hi),
    )


# Thumb ranges: the Sancho-Bru/UJI model's limits (hand_reference.yaml joints.thumb_*), the
# widest of the read sources for CMC and MCP, so the constraint engine decides the final value.
THUMB_CONTROLS: Final = (
    JointControl("thumb_cmc_flex", "CMC", "dial", -25.0, 35.0),
    JointControl("thumb_mcp_flex", "MCP", "dial", -10.0, 80.0),
    JointControl("thumb_ip_flex", "IP", "dial", -15.0, 80.0),
    JointControl("thumb_cmc_abd", "CMC abduction", "slider", -30.0, 60.0),
    JointControl("thumb_mcp_abd", "MCP abduction", "slider", -30.0, 60.0),
)

# Wrist: joints.wrist_flexion_extension (AAOS 70 extension / 80 flexion), wrist_radial_ulnar
# _deviation (Eaton 20 radial / 35 ulnar), forearm_pronation_supination (Eaton 70 pronation /
# 85 supination; wrist_rot positive = pronation).
WRIST_CONTROLS: Final = (
    JointControl("wrist_flex", "Bending", "dial", -70.0, 80.0),
    JointControl("wrist_dev", "Side-to-side", "dial", -20.0, 35.0),
    JointControl("wrist_rot", "Twisting", "dial", -85.0, 70.0),
)

# The wrist's three displacements move the root; the slider range is the rig box's reach.
DISPLACEMENT_AXES: Final = ("x", "y", "z")
DISPLACEMENT_RANGE_MM: Final = (-150.0, 150.0)


def control_for(dof: str) -> JointControl:
    """The control that drives ``dof`` (every one of the 24 DOFs has exactly one)."""
    for control in ALL_CONTROLS:
        if control.dof == dof:
            return control
    raise KeyError(dof)


ALL_CONTROLS: Final = (
    *THUMB_CONTROLS,
    *(c for f in FINGERS for c in finger_controls(f)),
    *WRIST_CONTROLS,
)
