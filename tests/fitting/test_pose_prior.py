"""The learned pose prior: its penalty's math, the kernel's copy of it, its fit, its file, and
what it does to a fit of an ambiguous observation."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from vhand_live.constraints import ConstraintEngine
from vhand_live.errors import ConfigError
from vhand_live.fitting import levenberg_marquardt as fk
from vhand_live.fitting.keypoints import KeypointFitter
from vhand_live.fitting.pose_prior import (
    NO_PRIOR_TERMS,
    PosePrior,
    fit_pose_prior,
    shipped_pose_prior,
)
from vhand_live.model import HandPose, kinematics_for
from vhand_live.model.kinematics import NUM_DIGIT_ANGLES

N = NUM_DIGIT_ANGLES
ROOT = Path(__file__).parents[2]
seeds = st.integers(0, 2**32 - 1)


def random_prior(rng: np.random.Generator, components: int) -> PosePrior:
    """Means within +-60 deg, covariances A A^T + floor with standard deviations ~2-30 deg."""
    means = rng.uniform(-60, 60, (components, N))
    a = rng.normal(scale=rng.uniform(1, 15), size=(components, N, N // 2))
    cov = a @ np.swapaxes(a, 1, 2) + np.eye(N) * rng.uniform(2, 10) ** 2
    mix = rng.dirichlet(np.ones(components))
    return PosePrior(means, cov, mix)


@settings(max_examples=60, deadline=None)
@given(seeds, st.integers(1, 4))
def test_penalty_is_zero_at_the_most_probable_mean_and_never_negative(
    seed: int, components: int
) -> None:
    rng = np.random.default_rng(seed)
    prior = random_prior(rng, components)
    best = int(np.argmin(prior.offsets))
    assert prior.penalty(prior.means_deg[best]) == pytest.approx(0.0, abs=1e-9)
    points = rng.uniform(-120, 120, (50, N))
    assert np.all(prior.penalty(points) >= 0.0)
    # near one component alone it is that component's Mahalanobis distance squared
    if components == 1:
        d = points[0] - prior.means_deg[0]
        assert prior.penalty(points[0]) == pytest.approx(
            d @ np.linalg.solve(prior.covariances[0], d)
        )


@settings(max_examples=60, deadline=None)
@given(seeds, st.integers(1, 3))
def test_gradient_matches_finite_differences(seed: int, components: int) -> None:
    rng = np.random.default_rng(seed)
    prior = random_prior(rng, components)
    a = prior.means_deg[rng.integers(components)] + rng.normal(scale=10, size=N)
    values = np.sort(prior.component_values(a))
    # (the penalty is the best component's: away from where two components tie)
    assume(components == 1 or values[1] - values[0] > 1e-3 * (1 + values[0]))
    h = 1e-4
    numeric = np.array(
        [(prior.penalty(a + h * e) - prior.penalty(a - h * e)) / (2 * h) for e in np.eye(N)]
    )
    np.testing.assert_allclose(prior.gradient(a), numeric, rtol=1e-5, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(seeds, st.integers(1, 4), st.floats(0.5, 30))
def test_the_kernel_adds_the_weighted_penalty(seed: int, components: int, weight_mm: float) -> None:
    """What the LM kernel adds to its cost is the penalty times (weight_mm / 1000)^2."""
    rng = np.random.default_rng(seed)
    prior = random_prior(rng, components)
    a = rng.uniform(-90, 90, N)
    target = fk.FitTarget(
        np.zeros((21, 3)), np.zeros(21), False, np.zeros(4), 0.67, *prior.terms(weight_mm)
    )
    cost, best = fk.pose_prior_cost(a, target)
    assert cost == pytest.approx((weight_mm / 1000) ** 2 * float(prior.penalty(a)), rel=1e-9)
    assert best == int(np.argmin(prior.component_values(a)))
    assert fk.pose_prior_cost(a, fk.FitTarget(target[0], *target[1:5], *NO_PRIOR_TERMS)) == (
        0.0,
        -1,
    )


def test_a_zero_weight_is_no_prior_and_a_bad_weight_is_refused() -> None:
    prior = random_prior(np.random.default_rng(1), 2)
    assert prior.terms(0.0) is NO_PRIOR_TERMS
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="weight"):
            prior.terms(bad)


@settings(max_examples=20, deadline=None)
@given(seeds, st.floats(0.5, 6))
def test_one_component_fits_the_sample_mean_and_covariance(seed: int, floor_deg: float) -> None:
    x = np.random.default_rng(seed).normal(size=(80, N)) * np.linspace(2, 30, N) + 10
    prior = fit_pose_prior(x, 1, floor_deg=floor_deg)
    np.testing.assert_allclose(prior.means_deg[0], x.mean(axis=0), atol=1e-9)
    expected = np.cov(x.T, bias=True) + np.eye(N) * floor_deg**2
    np.testing.assert_allclose(prior.covariances[0], expected, rtol=1e-9, atol=1e-9)


def test_a_mixture_finds_separate_clusters_and_is_deterministic() -> None:
    rng = np.random.default_rng(4)
    centres = np.array([np.full(N, -40.0), np.zeros(N), np.full(N, 50.0)])
    x = np.concatenate([c + rng.normal(scale=3, size=(40, N)) for c in centres])
    prior = fit_pose_prior(x, 3, floor_deg=1.0, seed=2)
    found = prior.means_deg[np.argsort(prior.means_deg[:, 0])]
    np.testing.assert_allclose(found, centres, atol=2.0)
    np.testing.assert_allclose(prior.mixture_weights, 1 / 3, atol=1e-6)
    again = fit_pose_prior(x, 3, floor_deg=1.0, seed=2)
    np.testing.assert_array_equal(again.means_deg, prior.means_deg)


def test_file_round_trip_and_bad_files(tmp_path: Path) -> None:
    prior = random_prior(np.random.default_rng(3), 2)
    prior = PosePrior(prior.means_deg, prior.covariances, prior.mixture_weights, {"made_by": "t"})
    path = tmp_path / "prior.json"
    prior.save(path)
    back = PosePrior.load(path)
    np.testing.assert_allclose(back.means_deg, prior.means_deg, atol=1e-6)
    np.testing.assert_allclose(back.covariances, prior.covariances, atol=1e-6)
    assert back.source == {"made_by": "t"}
    data = json.loads(path.read_text())
    data["covariances_deg2"][0][0][0] = -1.0  # not positive definite
    path.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="positive definite"):
        PosePrior.load(path)
    path.write_text(json.dumps({"schema": "other"}))
    with pytest.raises(ConfigError, match=r"vhand\.pose-prior/1"):
        PosePrior.load(path)
    with pytest.raises(ConfigError, match="cannot read"):
        PosePrior.load(tmp_path / "missing.json")


def test_the_shipped_prior_is_what_its_script_makes_without_the_test_gestures(
    tmp_path: Path,
) -> None:
    out = tmp_path / "prior.json"
    subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "fit_pose_prior.py"), "--out", str(out)],
        check=True,
        capture_output=True,
        cwd=ROOT,
    )
    made, shipped_file = (
        json.loads(path.read_text())
        for path in (out, ROOT / "vhand_live/fitting/data/hand_pose_prior.json")
    )
    assert made["source"] == shipped_file["source"]
    for key in ("means_deg", "covariances_deg2", "mixture_weights"):
        # (to the file's rounding; another BLAS may differ in the last digit)
        np.testing.assert_allclose(made[key], shipped_file[key], atol=1e-5)
    shipped = shipped_pose_prior()
    left_out = shipped.source["left_out_gestures"]
    assert {"basic/open", "basic/fist", "asl-letters/V", "asl-letters/Y"} <= set(left_out)
    assert "basic/fist" in shipped.source["gestures_left_out"]


def test_the_prior_pulls_an_ambiguous_fit_towards_plausible_poses() -> None:
    """A plausible hand (a component's mean) seen with one camera's depth errors: every
    finger's distal keypoints moved along the viewing axis. The prior's fit is nearer the
    truth in angles, and more plausible, than the fit without it."""
    rng = np.random.default_rng(8)
    prior = fit_pose_prior(
        np.concatenate(
            [
                c + rng.normal(scale=6, size=(60, N))
                # an open hand and a half-closed one (each finger: MCP, abduction, PIP, DIP)
                for c in (np.zeros(N), np.r_[np.zeros(5), np.tile([60, 0, 50, 35], 4)])
            ]
        ),
        2,
        seed=1,
    )
    engine = ConstraintEngine()
    errors = {}
    for weight_mm in (0.0, 5.0):
        per_case = []
        for case in range(6):
            angles = np.zeros(24)
            angles[:N] = prior.means_deg[case % 2]
            truth = HandPose(
                engine.project_angles(angles[None]), np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]])
            )
            kp = kinematics_for("male-p50").keypoints(truth)[0].copy()
            distal = [k for k in range(5, 21) if k % 4 != 1]  # PIP, DIP, tip of each finger
            # (the same errors with and without the prior)
            depth_error = np.random.default_rng(case).uniform(-0.015, 0.015, len(distal))
            kp[distal, 2] += depth_error
            fitter = KeypointFitter(size="male-p50")
            fit = fitter.fit(kp, pose_prior=prior.terms(weight_mm))
            diff = fit.pose.angles_deg[0, :N] - truth.angles_deg[0, :N]
            per_case.append(
                (np.sqrt(np.mean(diff**2)), float(prior.penalty(fit.pose.angles_deg[0])))
            )
        errors[weight_mm] = np.array(per_case)
    without, with_prior = errors[0.0], errors[5.0]
    assert np.mean(with_prior[:, 0]) < 0.5 * np.mean(without[:, 0])
    assert np.all(with_prior[:, 1] < without[:, 1])


@settings(max_examples=15, deadline=None)
@given(seeds, st.sampled_from(["right", "left"]))
def test_a_warm_frame_with_the_prior_in_one_kernel_call_is_the_two_stages(
    seed: int, hand: str
) -> None:
    """Both ways of running a frame's two LM stages (the warm frame's single kernel call, and
    stage 1 then stage 2) add the prior alike, and it changes what they fit."""
    rng = np.random.default_rng(seed)
    kin = kinematics_for("male-p50")
    engine = ConstraintEngine()
    angles = engine.project_angles(
        np.r_[shipped_pose_prior().means_deg[0] + rng.normal(0, 15, N), np.zeros(3)][None]
    )
    first = HandPose(angles, rng.normal(0, 0.1, (1, 3)), rng.normal(size=(1, 4)), hand)  # type: ignore[arg-type]
    terms = shipped_pose_prior().terms(5.0)
    fitter = KeypointFitter(size="male-p50")
    fitter.fit(kin.keypoints(first)[0], hand=hand, pose_prior=terms)  # type: ignore[arg-type]
    state = fitter._state
    assert state is not None
    y = kin.keypoints(first)[0] + rng.normal(0.0, 0.005, (21, 3))
    w = np.ascontiguousarray(rng.uniform(0.3, 1.0, 21))
    cost, stage1, _, it1 = fitter._stage1(y, w, state, fitter.max_iter_warm, False)
    stage2, it2 = fitter._stage2(y, w, stage1)
    separate = fitter._result(y, w, stage1, stage2, it1 + it2, stage2.left, True)
    merged = fitter.fit(y, confidence=w, hand=hand, pose_prior=terms)  # type: ignore[arg-type]
    assert merged.warm and cost <= 4 * fitter._cold_threshold(w)  # (else a cold start decides)
    np.testing.assert_array_equal(merged.pose.angles_deg, separate.pose.angles_deg)
    np.testing.assert_array_equal(merged.corrections_deg, separate.corrections_deg)
    without = KeypointFitter(size="male-p50").fit(y, confidence=w, hand=hand)  # type: ignore[arg-type]
    assert not np.allclose(without.pose.angles_deg, merged.pose.angles_deg, atol=1e-3)
