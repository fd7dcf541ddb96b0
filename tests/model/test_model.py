"""The hand model: pose type and codecs, skeleton, forward kinematics, OpenXR view."""

from __future__ import annotations

import json
import re

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.strategies import angles, poses
from vhand_live.errors import ConfigError, PoseError, VHandError
from vhand_live.model import (
    DOF_NAMES,
    HAND_SIZE_PRESETS,
    HandKinematics,
    HandPose,
    HandSize,
    kinematics_for,
)
from vhand_live.model.dofs import DOF_INDEX, KEYPOINT_PARENTS, NUM_DOFS
from vhand_live.model.openxr import NUM_OPENXR_JOINTS, openxr_joints
from vhand_live.model.pose import angles_with_mask
from vhand_live.model.rotations import matrix_to_quat, quat_to_matrix

KIN = kinematics_for()


def bone_lengths(kp: np.ndarray) -> np.ndarray:
    parents = np.array(KEYPOINT_PARENTS[1:])
    return np.linalg.norm(kp[:, 1:] - kp[:, parents], axis=-1)


def test_dof_names_match_interface() -> None:
    assert len(DOF_NAMES) == 24
    assert DOF_NAMES[0] == "thumb_cmc_flex" and DOF_NAMES[-1] == "wrist_rot"
    assert len(set(DOF_NAMES)) == 24


@given(poses())
def test_bone_lengths_invariant_under_any_pose(pose: HandPose) -> None:
    kp = KIN.keypoints(pose)
    rest = KIN.keypoints(HandPose.rest(len(pose), pose.hand))
    np.testing.assert_allclose(bone_lengths(kp), bone_lengths(rest), atol=1e-9)
    np.testing.assert_allclose(bone_lengths(kp)[0], KIN.skeleton.bone_lengths_m(), atol=1e-9)


@given(poses(max_n=6))
def test_batched_equals_per_pose(pose: HandPose) -> None:
    batch = KIN.frames(pose)
    for i in range(len(pose)):
        single = KIN.frames(pose[i])
        np.testing.assert_allclose(batch.position_m[i], single.position_m[0], atol=1e-12)
        np.testing.assert_allclose(batch.rotation[i], single.rotation[0], atol=1e-12)


def test_large_batch_uses_parallel_kernel_and_matches_serial() -> None:
    rng = np.random.default_rng(1)
    n = 1000
    pose = HandPose(rng.uniform(-90, 90, (n, 24)), rng.normal(size=(n, 3)), rng.normal(size=(n, 4)))
    batch = KIN.keypoints(pose)
    loop = np.concatenate([KIN.keypoints(pose[i]) for i in range(0, n, 97)])
    np.testing.assert_allclose(batch[::97], loop, atol=1e-12)


@given(poses(max_n=3))
def test_rotations_are_proper(pose: HandPose) -> None:
    rot = KIN.frames(pose).rotation
    eye = np.broadcast_to(np.eye(3), rot.shape)
    np.testing.assert_allclose(rot @ np.swapaxes(rot, -1, -2), eye, atol=1e-9)
    # left frames are M R M (M = the mirror), so they stay proper rotations
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-9)


def test_zero_pose_is_flat_open_hand_along_long_axis() -> None:
    kp = KIN.keypoints(HandPose.rest())[0]
    # every finger joint lies in the palm plane (z = 0) and each finger runs along +y
    for chain in ((5, 6, 7, 8), (9, 10, 11, 12), (13, 14, 15, 16), (17, 18, 19, 20)):
        pts = kp[list(chain)]
        np.testing.assert_allclose(pts[:, 2], 0.0, atol=1e-12)
        np.testing.assert_allclose(pts[:, 0], pts[0, 0], atol=1e-12)
        assert np.all(np.diff(pts[:, 1]) > 0)
    # the middle fingertip is one hand length from the wrist (Buchholz ratios sum to ~1 HL)
    assert kp[12][1] == pytest.approx(0.193, abs=0.003)
    # thumb tip lies radial (+x) for a right hand
    assert kp[4][0] > kp[8][0]


def test_flexion_moves_toward_palm_and_abduction_away_from_middle() -> None:
    rest = KIN.keypoints(HandPose.rest())[0]
    flexed = KIN.keypoints(HandPose.from_angles({"index_mcp_flex": 45.0}))[0]
    assert flexed[8][2] > rest[8][2] + 0.02  # +z is palmar
    for finger, tip in (("index", 8), ("ring", 16), ("pinky", 20)):
        kp = KIN.keypoints(HandPose.from_angles({f"{finger}_mcp_abd": 15.0}))[0]
        assert abs(kp[tip][0] - rest[12][0]) > abs(rest[tip][0] - rest[12][0])


@given(angles, st.floats(0.6, 1.6))
def test_hand_size_scaling_scales_keypoints(a: np.ndarray, factor: float) -> None:
    pose = HandPose.from_angles(a)
    kp0 = HandKinematics(HandSize(180.0, 80.0)).keypoints(pose)
    kp1 = HandKinematics(HandSize(180.0 * factor, 80.0 * factor)).keypoints(pose)
    np.testing.assert_allclose(kp1, kp0 * factor, atol=1e-12)


@given(poses(max_n=3))
def test_left_is_mirror_of_right(pose: HandPose) -> None:
    right = pose.replace(
        hand="right",
        root_position_m=np.zeros((len(pose), 3)),
        root_quaternion_wxyz=np.tile([1.0, 0, 0, 0], (len(pose), 1)),
    )
    left = right.replace(hand="left")
    kr, kl = KIN.keypoints(right), KIN.keypoints(left)
    np.testing.assert_allclose(kl, kr * np.array([-1.0, 1.0, 1.0]), atol=1e-12)


def test_presets_are_ansur_percentiles() -> None:
    assert HAND_SIZE_PRESETS["male-p50"] == HandSize(193.0, 88.0)
    assert HAND_SIZE_PRESETS["female-p5"] == HandSize(165.0, 72.0)
    with pytest.raises(ConfigError, match="unknown hand size preset"):
        HandKinematics("giant")
    with pytest.raises(ConfigError, match="length_mm"):
        HandSize(5.0, 80.0)


@given(poses(max_n=1))
def test_codecs_round_trip(pose: HandPose) -> None:
    assert HandPose.from_dict(pose.to_dict()).allclose(pose)
    assert HandPose.from_json(pose.to_json()).allclose(pose)
    assert HandPose.from_msgpack(pose.to_msgpack()).allclose(pose)
    wire = msgpack.unpackb(pose.to_msgpack())
    assert wire["schema"] == "vhand.pose/1"
    assert set(wire["angles_deg"]) == set(DOF_NAMES)
    json.dumps(wire)  # JSON-compatible values only


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d["angles_deg"].update(bogus_flex=1.0), "unknown DOF name 'bogus_flex'"),
        (lambda d: d["angles_deg"].update(index_pip_flex=float("nan")), "not finite"),
        (lambda d: d["angles_deg"].update(index_pip_flex="10"), "must be a number"),
        (lambda d: d["angles_deg"].pop("wrist_rot"), "missing 1 DOF"),
        (lambda d: d["root"].update(position_m=[0, 0]), "list of 3 numbers"),
        (lambda d: d["root"].update(quaternion_wxyz=[0, 0, 0, 0]), "must not be zero"),
        (lambda d: d.update(hand="middle"), "hand must be"),
        (lambda d: d.update(schema="vhand.pose/9"), "schema must be"),
    ],
)
def test_bad_input_raises_clear_errors(mutate: object, message: str) -> None:
    d = HandPose.rest().to_dict()
    mutate(d)  # type: ignore[operator]
    with pytest.raises(PoseError, match=message) as info:
        HandPose.from_dict(d)
    assert isinstance(info.value, VHandError) and isinstance(info.value, ValueError)


def test_bad_arrays_raise() -> None:
    with pytest.raises(PoseError, match=r"shape \(N, 24\)"):
        HandPose.from_angles(np.zeros(23))
    with pytest.raises(PoseError, match="non-finite"):
        HandPose.from_angles(np.full(24, np.inf))
    with pytest.raises(PoseError, match="batch sizes differ"):
        HandPose(np.zeros((3, 24)), np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (3, 1)))
    with pytest.raises(PoseError, match="malformed"):
        HandPose.from_msgpack(b"\xc1garbage")


def test_partial_dict_fills_rest_values() -> None:
    pose = HandPose.from_dict({"angles_deg": {"index_pip_flex": 30.0}}, partial=True)
    assert pose.angle("index_pip_flex")[0] == 30.0
    assert np.count_nonzero(pose.angles_deg) == 1


@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1))
def test_quaternion_matrix_round_trip(q: list[float]) -> None:
    qa = np.array(q) / np.linalg.norm(q)
    back = matrix_to_quat(quat_to_matrix(qa))
    assert abs(abs(float(np.dot(back, qa))) - 1.0) < 1e-9


def test_root_places_the_hand() -> None:
    q = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])  # 90 deg about z
    pose = HandPose.from_angles({}, position_m=[0.1, 0.2, 0.3], quaternion_wxyz=q)
    kp = KIN.keypoints(pose)[0]
    rest = KIN.keypoints(HandPose.rest())[0]
    np.testing.assert_allclose(kp, rest @ quat_to_matrix(q).T + [0.1, 0.2, 0.3], atol=1e-12)


@given(poses(max_n=2))
def test_openxr_view(pose: HandPose) -> None:
    pos, rot = openxr_joints(KIN, pose)
    assert pos.shape == (len(pose), NUM_OPENXR_JOINTS, 3)
    kp = KIN.keypoints(pose)
    np.testing.assert_allclose(pos[:, 1], kp[:, 0])  # wrist
    np.testing.assert_allclose(pos[:, 5], kp[:, 4])  # thumb tip
    np.testing.assert_allclose(pos[:, 25], kp[:, 20])  # little tip
    # -z of each proximal joint points at the next joint, +x completes a right-handed frame
    bone = pos[:, 8] - pos[:, 7]
    bone /= np.linalg.norm(bone, axis=-1, keepdims=True)
    np.testing.assert_allclose(-rot[:, 7, :, 2], bone, atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-9)


_ANGLE_VALUES = st.one_of(st.floats(-180, 180, allow_nan=False), st.integers(-180, 180))


@given(
    named=st.dictionaries(st.sampled_from(DOF_NAMES), _ANGLE_VALUES, max_size=NUM_DOFS),
    bad=st.sampled_from(
        [None, float("nan"), float("inf"), True, "12", 10**400, ("no_such_dof", 1.0)]
    ),
)
def test_angles_with_mask_checks_every_value_and_names_a_bad_one(named, bad) -> None:
    """A decoded message's angles take a whole-map path; the result is the per-name one, and
    any bad entry (a non-finite or non-number value, a bool, an unknown name) is refused with
    its name, as one by one."""
    values, given = angles_with_mask(named)
    for name, index in DOF_INDEX.items():
        assert given[index] == (name in named)
        assert values[index] == (float(named[name]) if name in named else 0.0)
    if bad is None:
        return
    key, value = bad if isinstance(bad, tuple) else (next(iter(named), DOF_NAMES[0]), bad)
    with pytest.raises(PoseError, match=re.escape(key)):
        angles_with_mask({**named, key: value})
