"""Sensor models of the simulated gloves: joint angles -> raw channel values.

These are the physical side of each simulated glove: what a bend or spread sensor would read
for a pose. The default calibrations (each driver class's ``default_calibration``) invert them.
Angles outside a sensor's span saturate (the sensor cannot report them).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vhand_live.devices.cyberglove import (
    CYBERGLOVE_SPREAD_RANGES_DEG,
    CYBERGLOVE_THUMB_MIX,
    sensor_names,
)
from vhand_live.devices.fivedt import FIVEDT_SPREAD_RANGES_DEG, near_far_dofs, whole_finger_dofs
from vhand_live.devices.lucidgloves import (
    CURL_RANGES_DEG,
    FINGER_JOINT_DOFS,
    SPLAY_DOFS,
    SPLAY_HALF_SPANS_DEG,
    THUMB_JOINT_DOFS,
)
from vhand_live.devices.ranges import (
    ABD_RANGES_DEG,
    DIGITS,
    FINGERS,
    FLEX_RANGES_DEG,
    WRIST_RANGES_DEG,
)
from vhand_live.model.dofs import DOF_INDEX

FloatArray = NDArray[np.float64]


def _norm(angles: FloatArray, dof: str, lo_hi: tuple[float, float]) -> float:
    lo, hi = lo_hi
    return float(np.clip((angles[DOF_INDEX[dof]] - lo) / (hi - lo), 0.0, 1.0))


def _flex(angles: FloatArray, dof: str) -> float:
    return _norm(angles, dof, FLEX_RANGES_DEG[dof])


def _spread(value_deg: float, lo_hi: tuple[float, float]) -> float:
    lo, hi = lo_hi
    return float(np.clip((value_deg - lo) / (hi - lo), 0.0, 1.0))


def _a(angles: FloatArray, dof: str) -> float:
    return float(angles[DOF_INDEX[dof]])


def whole_curl(
    angles: FloatArray,
    dofs: tuple[str, ...],
    ranges: dict[str, tuple[float, float]] = FLEX_RANGES_DEG,
) -> float:
    """Normalised whole-digit curl: the flexion sum over the summed ranges, in [0, 1]."""
    total = sum(float(np.clip(angles[DOF_INDEX[d]], *ranges[d])) - ranges[d][0] for d in dofs)
    span = sum(ranges[d][1] - ranges[d][0] for d in dofs)
    return total / span


LUCID_DIGIT_JOINTS = {"thumb": THUMB_JOINT_DOFS, **FINGER_JOINT_DOFS}


# lucidgloves_values' tables, built once: the joint DOFs in digit order (thumb CMC, MCP, IP;
# each finger MCP, PIP, DIP), their curl ranges, and the splay DOFs with their limits
_JOINT_DOFS = tuple(dof for d in DIGITS for dof in LUCID_DIGIT_JOINTS[d])
_JOINT_INDEX = np.array([DOF_INDEX[dof] for dof in _JOINT_DOFS])
_JOINT_LO = np.array([CURL_RANGES_DEG[dof][0] for dof in _JOINT_DOFS])
_JOINT_HI = np.array([CURL_RANGES_DEG[dof][1] for dof in _JOINT_DOFS])
_JOINT_SLICES = []
_start = 0
for _d in DIGITS:
    _JOINT_SLICES.append(slice(_start, _start + len(LUCID_DIGIT_JOINTS[_d])))
    _start += len(LUCID_DIGIT_JOINTS[_d])
_DIGIT_SPAN = [
    sum(CURL_RANGES_DEG[dof][1] - CURL_RANGES_DEG[dof][0] for dof in LUCID_DIGIT_JOINTS[d])
    for d in DIGITS
]
_SPLAY_INDEX = np.array([DOF_INDEX[dof] for dof in SPLAY_DOFS])
_SPLAY_LO = np.array([ABD_RANGES_DEG[dof][0] for dof in SPLAY_DOFS])
_SPLAY_HI = np.array([ABD_RANGES_DEG[dof][1] for dof in SPLAY_DOFS])
_SPLAY_SPAN = np.array([2.0 * SPLAY_HALF_SPANS_DEG[dof] for dof in SPLAY_DOFS])


def lucidgloves_values(angles_deg: FloatArray) -> dict[str, FloatArray]:
    """Normalised LucidGloves readings in [0, 1] for one pose ``(24,)``.

    Returns ``curls`` (5,), ``joints`` (list of 5 arrays: 3 for the thumb, 4 for fingers) and
    ``splay`` (5,). Joints are numbered as chosen in
    :data:`vhand_live.devices.lucidgloves.JOINTS_PER_DIGIT` [I] (thumb CMC, MCP, IP; finger
    metacarpal, MCP, PIP, DIP). Finger joint 0 (the metacarpal, no DOF in the model) reports the
    finger's whole curl: the value the host would fall back to if the key were missing
    (glove_protocols.md section 1), a choice of the simulation, not firmware behaviour.

    A curl is :func:`whole_curl` of the digit's joints over their curl ranges, a joint its
    flexion over its curl range (clipped: hyperextension reads 0), a splay
    :func:`vhand_live.devices.lucidgloves.splay_u`; computed as arrays (a glove at 1,000
    samples/s calls this per line).
    """
    flex = angles_deg[_JOINT_INDEX]
    # a curl sensor reads 0 for the straight digit: hyperextension saturates at 0
    per_joint = np.clip((flex - _JOINT_LO) / (_JOINT_HI - _JOINT_LO), 0.0, 1.0)
    bent = (np.clip(flex, _JOINT_LO, _JOINT_HI) - _JOINT_LO).tolist()
    curls = np.array(
        [sum(bent[s]) / span for s, span in zip(_JOINT_SLICES, _DIGIT_SPAN, strict=True)]
    )
    joints = [per_joint[_JOINT_SLICES[0]]]
    for i, s in enumerate(_JOINT_SLICES[1:], start=1):
        joints.append(np.concatenate(([curls[i]], per_joint[s])))
    splay = 0.5 + np.clip(angles_deg[_SPLAY_INDEX], _SPLAY_LO, _SPLAY_HI) / _SPLAY_SPAN
    return {"curls": curls, "joints": joints, "splay": splay}


def cyberglove_values(angles_deg: FloatArray, sensors: int = 22) -> FloatArray:
    """Normalised CyberGlove readings in [0, 1] in the 18- or 22-sensor order."""
    a = angles_deg
    f = _flex(a, "thumb_cmc_flex")
    ab = _norm(a, "thumb_cmc_abd", ABD_RANGES_DEG["thumb_cmc_abd"])
    (m00, m01), (m10, m11) = CYBERGLOVE_THUMB_MIX
    spread = CYBERGLOVE_SPREAD_RANGES_DEG
    middle_abd = _a(a, "middle_mcp_abd")
    values = {
        "thumb_rotation": m00 * f + m01 * ab,
        "thumb_mcp": _flex(a, "thumb_mcp_flex"),
        "thumb_ip": _flex(a, "thumb_ip_flex"),
        "thumb_abduction": m10 * f + m11 * ab,
        "middle_index_abduction": _spread(
            _a(a, "index_mcp_abd") - middle_abd, spread["middle_index_abduction"]
        ),
        "ring_middle_abduction": _spread(
            _a(a, "ring_mcp_abd") + middle_abd, spread["ring_middle_abduction"]
        ),
        "pinky_ring_abduction": _spread(
            _a(a, "pinky_mcp_abd") - _a(a, "ring_mcp_abd"), spread["pinky_ring_abduction"]
        ),
        "palm_arch": 0.0,
        "wrist_pitch": _norm(a, "wrist_flex", WRIST_RANGES_DEG["wrist_flex"]),
        "wrist_yaw": _norm(a, "wrist_dev", WRIST_RANGES_DEG["wrist_dev"]),
    }
    for finger in FINGERS:
        for joint in ("mcp", "pip", "dip"):
            values[f"{finger}_{joint}"] = _flex(a, f"{finger}_{joint}_flex")
    return np.array([values[n] for n in sensor_names(sensors)])


def fivedt5_values(angles_deg: FloatArray) -> FloatArray:
    """Normalised 5DT Glove 5 readings: thumb..little curls, then pitch and roll at 0.5."""
    curls = [whole_curl(angles_deg, whole_finger_dofs(d)) for d in DIGITS]
    return np.array([*curls, 0.5, 0.5])


def fivedt16_values(angles_deg: FloatArray) -> FloatArray:
    """Normalised 5DT 16-sensor readings in the 16-sensor order."""
    a = angles_deg
    out: list[float] = []
    spreads = FIVEDT_SPREAD_RANGES_DEG
    middle_abd = _a(a, "middle_mcp_abd")
    spread_values = {
        "thumb": _spread(_a(a, "thumb_cmc_abd"), spreads["thumb_index"]),
        "index": _spread(_a(a, "index_mcp_abd") - middle_abd, spreads["index_middle"]),
        "middle": _spread(_a(a, "ring_mcp_abd") + middle_abd, spreads["middle_ring"]),
        "ring": _spread(_a(a, "pinky_mcp_abd") - _a(a, "ring_mcp_abd"), spreads["ring_little"]),
    }
    for digit in DIGITS:
        near, far = near_far_dofs(digit)
        out += [_flex(a, near), _flex(a, far)]
        if digit in spread_values:
            out.append(spread_values[digit])
    out += [_flex(a, "thumb_cmc_flex"), _norm(a, "wrist_flex", WRIST_RANGES_DEG["wrist_flex"])]
    return np.array(out)
