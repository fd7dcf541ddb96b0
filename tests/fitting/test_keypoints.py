"""Keypoint fitting: FK round trips, noise, missing points, mirrored hands, bad input."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from vhand_live.constraints import ConstraintConfig, ConstraintEngine
from vhand_live.errors import FitError
from vhand_live.fitting.keypoints import FitResult, KeypointFitter, estimate_hand_size
from vhand_live.model import DOF_NAMES, HAND_SIZE_PRESETS, HandPose, HandSize, kinematics_for
from vhand_live.model.rotations import quat_multiply, quat_to_matrix

ENGINE = ConstraintEngine()
FLEX = [i for i, n in enumerate(DOF_NAMES) if n.endswith("_flex") and not n.startswith("wrist")]
LIM = ENGINE.limits_deg

unit_floats = st.floats(0, 1, allow_nan=False)
seeds = st.integers(0, 2**32 - 1)
sizes = st.sampled_from(sorted(HAND_SIZE_PRESETS))


def random_feasible_pose(rng: np.random.Generator, hand: str, n: int = 1) -> HandPose:
    """Feasible digit angles (streaming constraints), any wrist angles, any root."""
    ang = rng.uniform(LIM[:, 0], LIM[:, 1], (n, 24))
    ang = ENGINE.project_angles(ang)
    q = rng.normal(size=(n, 4))
    return HandPose(ang, rng.normal(scale=0.3, size=(n, 3)), q, hand)  # type: ignore[arg-type]


def flex_rms(fit: FitResult, truth: HandPose) -> float:
    err = fit.pose.angles_deg[0, FLEX] - truth.angles_deg[0, FLEX]
    return float(np.sqrt(np.mean(err**2)))


@settings(max_examples=40)
@given(seeds, st.sampled_from(["right", "left"]), sizes, st.booleans())
def test_fk_keypoints_fit_back(seed: int, hand: str, size: str, estimate: bool) -> None:
    rng = np.random.default_rng(seed)
    truth = random_feasible_pose(rng, hand)
    kp = kinematics_for(size).keypoints(truth)[0]
    fitter = KeypointFitter(size=None if estimate else size)
    fit = fitter.fit(kp, hand=hand)  # type: ignore[arg-type]
    assert fit.residual_m <= 1e-3
    assert np.mean(np.linalg.norm(fit.keypoints_m - kp, axis=1)) <= 1e-3
    assert flex_rms(fit, truth) <= 2.0
    assert fit.pose.hand == hand
    np.testing.assert_array_equal(fit.pose.angles_deg[0, 21:], 0.0)
    # wrist angles are folded into the root: it is the true world_from_wrist
    world_from_wrist = kinematics_for(size).frames(truth).rotation[0, 0]
    np.testing.assert_allclose(
        quat_to_matrix(fit.pose.root_quaternion_wxyz[0]), world_from_wrist, atol=1e-6
    )
    np.testing.assert_allclose(fit.pose.root_position_m[0], kp[0], atol=1e-6)
    assert np.all(ENGINE.is_feasible(fit.pose, tol_deg=1e-9))
    if estimate:
        true = HAND_SIZE_PRESETS[size]
        assert fit.hand_size.length_mm == pytest.approx(true.length_mm, abs=0.5)
        assert fit.hand_size.breadth_mm == pytest.approx(true.breadth_mm, abs=1.0)


@settings(max_examples=10)
@given(seeds, st.booleans())
def test_noise_is_reduced(seed: int, estimate: bool) -> None:
    """With 5 mm Gaussian noise per axis the fitted keypoints are closer to the clean ones."""
    rng = np.random.default_rng(seed)
    truth = random_feasible_pose(rng, "right")
    clean = kinematics_for("female-p50").keypoints(truth)[0]
    fitter = KeypointFitter(size=None if estimate else "female-p50")
    for _ in range(8):
        noisy = clean + rng.normal(scale=0.005, size=clean.shape)
        fit = fitter.fit(noisy)
        err_in = np.mean(np.linalg.norm(noisy - clean, axis=1))
        err_out = np.mean(np.linalg.norm(fit.keypoints_m - clean, axis=1))
        assert err_out < err_in


def test_warm_start_tracks_a_moving_hand_and_reset_forgets() -> None:
    rng = np.random.default_rng(5)
    start = random_feasible_pose(rng, "right")
    end = random_feasible_pose(rng, "right")
    fitter = KeypointFitter(size="male-p50")
    kin = kinematics_for("male-p50")
    for i, s in enumerate(np.linspace(0.0, 1.0, 20)):
        ang = ENGINE.project_angles((1 - s) * start.angles_deg + s * end.angles_deg)
        pose = start.replace(angles_deg=ang)
        fit = fitter.fit(kin.keypoints(pose)[0])
        assert fit.warm == (i > 0)
        assert fit.residual_m <= 1e-3
    fitter.reset()
    assert not fitter.fit(kin.keypoints(start)[0]).warm


def test_missing_and_low_confidence_keypoints_are_ignored() -> None:
    rng = np.random.default_rng(7)
    truth = random_feasible_pose(rng, "right")
    kp = kinematics_for("male-p50").keypoints(truth)[0]
    conf = np.ones(21)
    kp_bad = kp.copy()
    kp_bad[8] = np.nan  # index tip missing
    conf[8] = 0.0
    kp_bad[12] += 0.05  # middle tip: a wild outlier, reported with low confidence
    conf[12] = 0.05
    fit = KeypointFitter(size="male-p50").fit(kp_bad, conf)
    others = np.ones(21, dtype=bool)
    others[[8, 12]] = False
    assert np.mean(np.linalg.norm(fit.keypoints_m[others] - kp[others], axis=1)) < 1e-3
    assert np.all(np.isfinite(fit.pose.angles_deg))


def test_mirrored_hand_is_found_with_auto() -> None:
    rng = np.random.default_rng(11)
    truth = random_feasible_pose(rng, "left")
    kp = kinematics_for("male-p50").keypoints(truth)[0]
    auto = KeypointFitter(size="male-p50").fit(kp, hand="auto")
    assert auto.hand == "left" and auto.residual_m < 1e-3
    wrong = KeypointFitter(size="male-p50").fit(kp, hand="right")
    assert wrong.residual_m > 5 * auto.residual_m


def test_corrections_are_constrained_minus_unconstrained() -> None:
    engine = ConstraintEngine(ConstraintConfig.interactive())
    pose = HandPose.from_angles({"index_pip_flex": 90.0, "index_dip_flex": 0.0})
    kp = kinematics_for("male-p50").keypoints(pose)[0]
    fit = KeypointFitter(engine=engine, size="male-p50").fit(kp)
    np.testing.assert_allclose(
        fit.corrections_deg,
        fit.pose.angles_deg[0] - fit.unconstrained_pose.angles_deg[0],
        atol=1e-12,
    )
    assert fit.unconstrained_pose.angle("index_dip_flex")[0] == pytest.approx(0.0, abs=1e-3)
    assert "index_dip_flex" in fit.changed() and "index_pip_flex" in fit.changed()
    assert np.all(engine.is_feasible(fit.pose, tol_deg=1e-9))
    assert fit.residual_m > 1e-4  # the hard coupling cannot match a straight DIP


@pytest.mark.parametrize(
    ("keypoints", "confidence", "message"),
    [
        (np.zeros((20, 3)), None, r"shape \(21, 3\)"),
        ("not numbers", None, "21 x 3"),
        (np.full((21, 3), np.nan), None, "NaN"),
        (np.zeros((21, 3)), np.ones(20), r"shape \(21,\)"),
        (np.zeros((21, 3)), np.full(21, 2.0), r"in \[0, 1\]"),
    ],
)
def test_bad_input_is_rejected_clearly(keypoints: object, confidence: object, message: str) -> None:
    with pytest.raises(FitError, match=message):
        KeypointFitter().fit(keypoints, confidence)  # type: ignore[arg-type]


def test_nan_names_the_keypoint_and_units_are_checked() -> None:
    kp = kinematics_for(None).keypoints(HandPose.rest())[0]
    bad = kp.copy()
    bad[8] = np.nan
    with pytest.raises(FitError, match=r"8 \(index_tip\)"):
        KeypointFitter().fit(bad)
    with pytest.raises(FitError, match="metres"):
        KeypointFitter().fit(kp * 1000.0)
    conf = np.zeros(21)
    conf[[0, 5]] = 1.0
    with pytest.raises(FitError, match="palm keypoints"):
        KeypointFitter().fit(kp, conf)
    with pytest.raises(FitError, match="hand must be"):
        KeypointFitter().fit(kp, hand="both")  # type: ignore[arg-type]


@given(
    hnp.arrays(np.float64, 24, elements=st.floats(0, 60)),
    st.floats(150, 220),
    st.floats(65, 100),
)
def test_hand_size_estimate_is_exact_on_clean_keypoints(
    angles: np.ndarray, length_mm: float, breadth_mm: float
) -> None:
    size = HandSize(length_mm, breadth_mm)
    kp = kinematics_for(size).keypoints(HandPose.from_angles(angles))[0]
    est = estimate_hand_size(kp, np.ones(21))
    assert est is not None
    assert est.length_mm == pytest.approx(length_mm, rel=1e-9)
    assert est.breadth_mm == pytest.approx(breadth_mm, abs=0.13)  # the 0.25 mm grid


def test_rotation_of_the_input_rotates_the_root() -> None:
    rng = np.random.default_rng(2)
    truth = random_feasible_pose(rng, "right")
    kin = kinematics_for("male-p50")
    kp = kin.keypoints(truth)[0]
    fit = KeypointFitter(size="male-p50").fit(kp)
    turn = np.array([np.cos(0.6), 0.0, np.sin(0.6), 0.0])
    rot = quat_to_matrix(turn)
    fit2 = KeypointFitter(size="male-p50").fit(kp @ rot.T)
    expected = quat_multiply(turn, fit.pose.root_quaternion_wxyz[0])
    assert abs(float(expected @ fit2.pose.root_quaternion_wxyz[0])) == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(fit2.pose.angles_deg, fit.pose.angles_deg, atol=1e-6)


@settings(max_examples=15, deadline=None)
@given(seeds, st.sampled_from(["right", "left"]))
def test_the_fitted_poses_are_what_the_checked_constructor_makes(seed: int, hand: str) -> None:
    """The fit hands out its arrays without the pose constructor's checks: they are the
    (1, 24) / (1, 3) / (1, 4) finite arrays with a unit quaternion the constructor makes."""
    rng = np.random.default_rng(seed)
    truth = random_feasible_pose(rng, hand)
    kp = kinematics_for("male-p50").keypoints(truth)[0] + rng.normal(0.0, 0.003, (21, 3))
    fit = KeypointFitter(size="male-p50").fit(kp, hand=hand)  # type: ignore[arg-type]
    for pose in (fit.pose, fit.unconstrained_pose):
        checked = HandPose(
            pose.angles_deg, pose.root_position_m, pose.root_quaternion_wxyz, pose.hand
        )
        np.testing.assert_array_equal(checked.angles_deg, pose.angles_deg)
        np.testing.assert_array_equal(checked.root_position_m, pose.root_position_m)
        np.testing.assert_allclose(
            checked.root_quaternion_wxyz, pose.root_quaternion_wxyz, rtol=0, atol=1e-15
        )
        assert pose.angles_deg.dtype == np.float64 and pose.angles_deg.shape == (1, 24)
        assert pose.root_position_m.shape == (1, 3) and pose.hand == hand


def test_bad_confidences_are_refused_in_one_line() -> None:
    kp = kinematics_for().keypoints(HandPose.rest())[0]
    for bad in (np.full(21, np.nan), np.full(21, np.inf), np.full(21, -0.1), np.full(21, 1.5)):
        with pytest.raises(FitError, match=r"confidence must be 21 numbers in \[0, 1\]"):
            KeypointFitter().fit(kp, bad)


@settings(max_examples=25, deadline=None)
@given(seeds, st.sampled_from(["right", "left"]), st.floats(0.0, 0.01))
def test_a_warm_frame_in_one_kernel_call_is_the_two_stages(
    seed: int, hand: str, noise_m: float
) -> None:
    """The warm fit's single kernel call (both LM stages, ``two_stage_fit``) gives what the
    stages run one after the other give: stage 1 from the last frame, stage 2 from stage 1."""
    rng = np.random.default_rng(seed)
    kin = kinematics_for("male-p50")
    first = random_feasible_pose(rng, hand)
    second = first.replace(
        angles_deg=ENGINE.project_angles(first.angles_deg + rng.normal(0.0, 4.0, (1, 24))),
        root_position_m=first.root_position_m + rng.normal(0.0, 0.005, (1, 3)),
    )
    fitter = KeypointFitter(size="male-p50")
    fitter.fit(kin.keypoints(first)[0], hand=hand)  # type: ignore[arg-type]
    state = fitter._state
    assert state is not None
    y = kin.keypoints(second)[0] + rng.normal(0.0, noise_m, (21, 3))
    w = np.ascontiguousarray(rng.uniform(0.3, 1.0, 21))
    cost, stage1, _, it1 = fitter._stage1(y, w, state, fitter.max_iter_warm, False)
    stage2, it2 = fitter._stage2(y, w, stage1)
    separate = fitter._result(y, w, stage1, stage2, it1 + it2, stage2.left, True)
    merged = fitter.fit(y, confidence=w, hand=hand)  # type: ignore[arg-type]
    assert cost <= 4 * fitter._cold_threshold(w)  # (else the cold start would decide)
    np.testing.assert_array_equal(merged.pose.angles_deg, separate.pose.angles_deg)
    np.testing.assert_array_equal(merged.pose.root_position_m, separate.pose.root_position_m)
    np.testing.assert_array_equal(merged.corrections_deg, separate.corrections_deg)
    np.testing.assert_array_equal(merged.keypoints_m, separate.keypoints_m)
    assert merged.residual_m == pytest.approx(separate.residual_m, rel=1e-12)
    assert merged.iterations == separate.iterations and merged.warm


@pytest.mark.parametrize("estimate", [False, True])
@pytest.mark.parametrize("seed", [3, 11])
def test_a_warm_frame_that_lost_track_is_the_cold_starts_fit(seed: int, estimate: bool) -> None:
    """A jump (another pose, the hand turned over) that two warm iterations cannot follow:
    stage 1 from the last frame ends beyond the lost-track cost and the cold start does
    better, so the frame is fitted as from a cold start, at a held size (the one-kernel warm
    fit) as while the size is estimated (stage 1 with the scale): one lost-track test."""
    rng = np.random.default_rng(seed)
    kin = kinematics_for("male-p50")
    first = random_feasible_pose(rng, "right")
    turned = quat_multiply(np.array([0.0, 1.0, 0.0, 0.0]), first.root_quaternion_wxyz[0])
    jumped = random_feasible_pose(rng, "right").replace(
        root_position_m=first.root_position_m, root_quaternion_wxyz=turned[None]
    )
    fitter = KeypointFitter(size=None if estimate else "male-p50", max_iter_warm=2)
    fitter.fit(kin.keypoints(first)[0])
    cold_only = copy.deepcopy(fitter)
    cold_only._state = None  # the same fitter (size samples too), without the warm start
    y, w = kin.keypoints(jumped)[0], np.ones(21)
    state = fitter._state
    assert state is not None
    warm_cost = copy.deepcopy(fitter)._stage1(y, w, state, fitter.max_iter_warm, estimate)[0]
    cold_cost = copy.deepcopy(fitter)._stage1_cold(y, w, False, estimate)[0]
    assert warm_cost > 4 * fitter._cold_threshold(w) and cold_cost < warm_cost
    fit, cold = fitter.fit(y), cold_only.fit(y)
    assert fit.warm and not cold.warm
    np.testing.assert_array_equal(fit.pose.angles_deg, cold.pose.angles_deg)
    np.testing.assert_array_equal(fit.pose.root_position_m, cold.pose.root_position_m)
    np.testing.assert_array_equal(fit.keypoints_m, cold.keypoints_m)
    assert fit.hand_size == cold.hand_size and fit.iterations == cold.iterations
