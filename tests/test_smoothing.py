"""One Euro pose smoothing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.strategies import poses
from vhand_live.constraints.smoothing import PoseSmoother, wrap_deg
from vhand_live.errors import ConfigError
from vhand_live.model import HandPose

DT = 1 / 30


@given(poses(max_n=3))
def test_constant_input_passes_through(pose: HandPose) -> None:
    sm = PoseSmoother()
    for k in range(5):
        out = sm(pose, k * DT)
    assert out.allclose(pose, atol=1e-9)


def test_step_converges_without_overshoot() -> None:
    sm = PoseSmoother()
    sm(HandPose.rest(), 0.0)
    target = HandPose.from_angles({"index_mcp_flex": 60.0}, position_m=(0.1, 0.0, 0.0))
    values = [sm(target, k * DT).angle("index_mcp_flex")[0] for k in range(1, 120)]
    assert np.all(np.diff(values) >= 0) and max(values) <= 60.0
    assert values[0] < 60.0 and values[-1] == pytest.approx(60.0, abs=0.1)


def test_jitter_is_reduced_at_rest() -> None:
    rng = np.random.default_rng(0)
    sm = PoseSmoother()
    raw, out = [], []
    for k in range(300):
        ang = 30.0 + rng.normal(scale=2.0, size=24)
        raw.append(ang)
        out.append(sm(HandPose.from_angles(ang), k * DT).angles_deg[0])
    assert np.std(np.array(out)[50:]) < 0.5 * np.std(np.array(raw)[50:])


def test_fast_motion_has_less_lag_than_slow_filtering() -> None:
    """beta raises the cutoff with speed: a ramp is followed more closely with beta > 0."""
    lags = []
    for beta in (0.0, 0.02):
        sm = PoseSmoother(beta=beta)
        for k in range(60):
            out = sm(HandPose.from_angles({"index_pip_flex": 300.0 * k * DT}), k * DT)
        lags.append(300.0 * 59 * DT - out.angle("index_pip_flex")[0])
    assert lags[1] < 0.5 * lags[0]


def test_quaternion_sign_flips_do_not_move_the_root() -> None:
    q = np.array([0.3, -0.5, 0.7, 0.4])
    q /= np.linalg.norm(q)
    sm = PoseSmoother()
    for k in range(20):
        sign = 1.0 if k % 2 else -1.0
        out = sm(HandPose.from_angles(np.zeros(24), quaternion_wxyz=sign * q), k * DT)
        assert abs(float(out.root_quaternion_wxyz[0] @ q)) == pytest.approx(1.0, abs=1e-12)


def test_rotation_is_smoothed_along_the_shortest_arc() -> None:
    sm = PoseSmoother()
    a = np.array([1.0, 0.0, 0.0, 0.0])
    b = np.array([np.cos(0.5), 0.0, 0.0, np.sin(0.5)])  # 1 rad about z
    sm(HandPose.from_angles(np.zeros(24), quaternion_wxyz=a), 0.0)
    out = sm(HandPose.from_angles(np.zeros(24), quaternion_wxyz=-b), DT)  # same as b
    w, x, y, z = out.root_quaternion_wxyz[0] * np.sign(out.root_quaternion_wxyz[0, 0])
    assert x == pytest.approx(0.0) and y == pytest.approx(0.0)
    assert 0.0 < 2 * np.arctan2(z, w) < 1.0


def test_angles_are_filtered_across_the_wrap() -> None:
    sm = PoseSmoother()
    sm(HandPose.from_angles({"wrist_rot": 179.0}), 0.0)
    out = sm(HandPose.from_angles({"wrist_rot": -179.0}), DT).angle("wrist_rot")[0]
    assert abs(wrap_deg(np.array(out - 180.0))) < 2.0


@given(poses(max_n=4), poses(max_n=4))
def test_batch_rows_are_independent_streams(first: HandPose, second: HandPose) -> None:
    n = min(len(first), len(second))
    a, b = first[:n], second[:n].replace(hand=first.hand)
    batch = PoseSmoother()
    batch(a, 0.0)
    out = batch(b, DT)
    for i in range(n):
        single = PoseSmoother()
        single(a[i], 0.0)
        assert single(b[i], DT).allclose(out[i], atol=1e-9)


def test_reset_non_advancing_time_and_bad_parameters() -> None:
    sm = PoseSmoother()
    sm(HandPose.rest(), 0.0)
    moved = HandPose.from_angles({"index_mcp_flex": 50.0})
    first = sm(moved, DT)
    assert sm(moved, DT).allclose(first)  # same timestamp: last output
    sm.reset()
    assert sm(moved, 1.0).allclose(moved)
    for kwargs in ({"min_cutoff": 0.0}, {"beta": -1.0}, {"d_cutoff": float("nan")}):
        with pytest.raises(ConfigError, match="smoothing"):
            PoseSmoother(**kwargs)
    with pytest.raises(ConfigError, match="timestamp"):
        sm(moved, float("inf"))


@given(st.floats(-1000, 1000, allow_nan=False))
def test_wrap_range(x: float) -> None:
    w = float(wrap_deg(np.array(x)))
    assert -180.0 < w <= 180.0
    assert (w - x) / 360.0 == pytest.approx(round((w - x) / 360.0), abs=1e-9)
