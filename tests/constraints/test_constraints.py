"""The constraint engine: static limits, intra/inter-finger and abduction constraints."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.strategies import poses
from vhand_live.constraints import (
    ConstraintConfig,
    ConstraintEngine,
    influence_table,
    nearest_feasible,
)
from vhand_live.errors import ConfigError, PoseError
from vhand_live.model import DOF_INDEX, DOF_NAMES, HandPose
from vhand_live.model.dofs import DIP_FLEX, FINGERS, MCP_FLEX, PIP_FLEX

STREAMING = ConstraintEngine()
INTERACTIVE = ConstraintEngine(ConstraintConfig.interactive())
ENGINES = st.sampled_from([STREAMING, INTERACTIVE])
FEASIBLE_TOL = 1e-9


def mcp_pose(index: float, middle: float, ring: float, pinky: float) -> HandPose:
    return HandPose.from_angles(
        {
            "index_mcp_flex": index,
            "middle_mcp_flex": middle,
            "ring_mcp_flex": ring,
            "pinky_mcp_flex": pinky,
        }
    )


# ---------------------------------------------------------------------------- project
@given(poses(), ENGINES)
def test_project_result_satisfies_every_constraint(
    pose: HandPose, engine: ConstraintEngine
) -> None:
    res = engine.project(pose)
    assert np.all(engine.violation_deg(res.pose) <= FEASIBLE_TOL)
    assert np.all(engine.is_feasible(res.pose, tol_deg=FEASIBLE_TOL))
    np.testing.assert_array_equal(res.corrections_deg, res.pose.angles_deg - pose.angles_deg)
    np.testing.assert_array_equal(res.pose.root_position_m, pose.root_position_m)
    np.testing.assert_array_equal(res.pose.root_quaternion_wxyz, pose.root_quaternion_wxyz)
    assert res.pose.hand == pose.hand


@given(poses(), ENGINES)
def test_project_is_idempotent(pose: HandPose, engine: ConstraintEngine) -> None:
    once = engine.project(pose).pose
    twice = engine.project(once)
    np.testing.assert_array_equal(twice.pose.angles_deg, once.angles_deg)
    assert not np.any(twice.any_changed)


@given(poses(), ENGINES)
def test_project_leaves_feasible_poses_unchanged(pose: HandPose, engine: ConstraintEngine) -> None:
    feasible = engine.is_feasible(pose, tol_deg=0.0)
    res = engine.project(pose)
    np.testing.assert_array_equal(res.pose.angles_deg[feasible], pose.angles_deg[feasible])
    clearly_infeasible = ~engine.is_feasible(pose, tol_deg=1e-9)
    assert np.all(res.any_changed[clearly_infeasible])


@given(poses(max_n=6), ENGINES)
def test_batch_equals_loop(pose: HandPose, engine: ConstraintEngine) -> None:
    batch = engine.project(pose).pose.angles_deg
    for i in range(len(pose)):
        np.testing.assert_array_equal(batch[i], engine.project(pose[i]).pose.angles_deg[0])


def test_large_batch_parallel_kernel_equals_loop() -> None:
    rng = np.random.default_rng(3)
    ang = rng.uniform(-120, 120, (600, 24))
    batch = INTERACTIVE.project_angles(ang)
    loop = np.stack([INTERACTIVE.project_angles(a) for a in ang])
    np.testing.assert_array_equal(batch, loop)


@given(poses(max_n=2), ENGINES, st.integers(0, 2**32 - 1))
def test_project_is_the_nearest_feasible_pose(
    pose: HandPose, engine: ConstraintEngine, seed: int
) -> None:
    """No feasible pose near the result (random feasible candidates, and the result pushed
    along random directions then re-projected) is closer to the input."""
    rng = np.random.default_rng(seed)
    w = engine.config.weights
    res = engine.project(pose).pose.angles_deg
    best = np.sum(w * (res - pose.angles_deg) ** 2, axis=1)
    for i in range(len(pose)):
        cand = res[i] + rng.normal(scale=rng.choice([0.1, 2.0, 20.0]), size=(400, 24))
        cand = cand[engine.is_feasible(cand, tol_deg=0.0)]
        if len(cand):
            cost = np.sum(w * (cand - pose.angles_deg[i]) ** 2, axis=1)
            assert np.all(cost >= best[i] - 1e-7)


# ---------------------------------------------------------------------------- apply
@given(poses(), ENGINES, st.sampled_from(DOF_NAMES))
def test_apply_keeps_the_active_dof_and_is_feasible(
    pose: HandPose, engine: ConstraintEngine, active: str
) -> None:
    j = DOF_INDEX[active]
    lo, hi = engine.limits_deg[j]
    inside = (pose.angles_deg[:, j] >= lo) & (pose.angles_deg[:, j] <= hi)
    res = engine.apply(pose, active=active)
    assert np.all(engine.violation_deg(res.pose, active=active) <= FEASIBLE_TOL)
    again = engine.apply(res.pose, active=active)
    np.testing.assert_array_equal(again.pose.angles_deg, res.pose.angles_deg)
    out = res.pose.angles_deg[:, j]
    # clamped to its limits at most; within them, and when a feasible pose can hold it, kept
    assert np.all((out >= lo) & (out <= hi))
    held = inside & engine.can_hold(active, pose.angles_deg[:, j])
    np.testing.assert_array_equal(out[held], pose.angles_deg[held, j])


def test_paper_worked_example_index_active() -> None:
    """Paper section 3: index active; influence 20 deg on the middle, 35 deg on the ring."""
    engine = INTERACTIVE
    res = engine.apply(mcp_pose(45.0, 0.0, 0.0, 0.0), active="index_mcp_flex")
    a = res.pose.angles_deg[0]
    assert a[DOF_INDEX["index_mcp_flex"]] == 45.0
    assert a[DOF_INDEX["middle_mcp_flex"]] == pytest.approx(45.0 - 20.0)
    assert a[DOF_INDEX["ring_mcp_flex"]] == pytest.approx(45.0 - 35.0)
    assert res.changed() == pytest.approx({"middle_mcp_flex": 25.0, "ring_mcp_flex": 10.0})
    # the "+" side: passive fingers above the active one come down to active + factor
    res = engine.apply(mcp_pose(45.0, 90.0, 90.0, 45.0), active="index_mcp_flex")
    a = res.pose.angles_deg[0]
    assert a[DOF_INDEX["middle_mcp_flex"]] == pytest.approx(45.0 + 20.0)
    assert a[DOF_INDEX["ring_mcp_flex"]] == pytest.approx(45.0 + 35.0)


def test_influence_table_shape_follows_the_paper_and_the_measured_order() -> None:
    t = influence_table()
    index, middle, ring, pinky = range(4)
    assert t[index, middle, 1] == 20.0 and t[index, ring, 1] == 35.0
    for a in range(4):
        for p in range(4):
            if a != p:
                assert t[a, p, 0] > t[a, p, 1] > t[a, p, 2]  # stronger as the active flexes
    for s in range(3):
        assert t[index, middle, s] < t[index, ring, s] < t[index, pinky, s]  # by closeness
        # the ring is the least independent: its neighbour pairs are the tightest
        assert t[middle, ring, s] < t[index, middle, s]
        assert t[ring, pinky, s] < t[index, middle, s]
    np.testing.assert_array_equal(t, np.swapaxes(t, 0, 1))


def test_dip_follows_pip_and_vice_versa_when_hard() -> None:
    res = INTERACTIVE.apply(HandPose.from_angles({"index_pip_flex": 60.0}), "index_pip_flex")
    assert res.pose.angle("index_dip_flex")[0] == pytest.approx(40.0)
    res = INTERACTIVE.apply(HandPose.from_angles({"ring_dip_flex": 30.0}), "ring_dip_flex")
    assert res.pose.angle("ring_pip_flex")[0] == pytest.approx(45.0)
    assert res.pose.angle("ring_dip_flex")[0] == 30.0
    # DIP beyond 2/3 of the PIP maximum cannot be held: clamped to 2/3 * 110
    res = INTERACTIVE.apply(HandPose.from_angles({"ring_dip_flex": 90.0}), "ring_dip_flex")
    assert res.pose.angle("ring_dip_flex")[0] == pytest.approx(110.0 * 2 / 3)
    assert res.pose.angle("ring_pip_flex")[0] == pytest.approx(110.0)


def test_streaming_dip_tolerance_band() -> None:
    pose = HandPose.from_angles({"middle_pip_flex": 90.0, "middle_dip_flex": 0.0})
    res = STREAMING.project(pose).pose
    pip, dip = res.angle("middle_pip_flex")[0], res.angle("middle_dip_flex")[0]
    assert abs(dip - 2 / 3 * pip) == pytest.approx(15.0)
    # equal weights: the nearest point of the band moves PIP down and DIP up
    assert pip < 90.0 and dip > 0.0
    within = HandPose.from_angles({"middle_pip_flex": 90.0, "middle_dip_flex": 50.0})
    assert not STREAMING.project(within).any_changed[0]


def test_abduction_middle_nearly_fixed_and_ring_follows_pinky() -> None:
    res = INTERACTIVE.apply(HandPose.from_angles({"pinky_mcp_abd": 25.0}), "pinky_mcp_abd")
    a = res.pose.angles_deg[0]
    assert a[DOF_INDEX["pinky_mcp_abd"]] == 25.0
    assert a[DOF_INDEX["ring_mcp_abd"]] == pytest.approx(25.0 - 15.0)
    res = INTERACTIVE.apply(HandPose.from_angles({"pinky_mcp_abd": 10.0}), "pinky_mcp_abd")
    assert not res.any_changed[0]  # a small spread does not drag the ring
    res = INTERACTIVE.project(HandPose.from_angles({"middle_mcp_abd": 9.0}))
    assert res.changed() == pytest.approx({"middle_mcp_abd": -4.0})


# ---------------------------------------------------------------------------- switching off
VIOLATING = {
    "limits": {"wrist_rot": 120.0},
    "dip_pip": {"index_pip_flex": 90.0, "index_dip_flex": 0.0},
    "inter_finger": {"index_mcp_flex": 0.0, "middle_mcp_flex": 90.0, "ring_mcp_flex": 90.0},
    "middle_abd": {"middle_mcp_abd": 8.0},
    "ring_pinky": {"pinky_mcp_abd": 25.0, "ring_mcp_abd": -10.0},
}


def disabled(config: ConstraintConfig, family: str) -> ConstraintConfig:
    changes: dict[str, object] = {
        "limits": {"limits_enabled": False},
        "dip_pip": {"dip_pip_tolerance_deg": np.full(4, math.inf)},
        "inter_finger": {"inter_finger_enabled": False},
        "middle_abd": {"middle_abd_max_deg": math.inf},
        "ring_pinky": {"ring_pinky_max_spread_deg": math.inf},
    }[family]
    return config.replace(**changes)


@pytest.mark.parametrize("family", sorted(VIOLATING))
def test_disabling_a_constraint_disables_exactly_it(family: str) -> None:
    base = ConstraintConfig.interactive()
    on, off = ConstraintEngine(base), ConstraintEngine(disabled(base, family))
    for name, pose_angles in VIOLATING.items():
        pose = HandPose.from_angles(pose_angles)
        changed_on = on.project(pose).changed()
        changed_off = off.project(pose).changed()
        assert changed_on, f"{name} pose should violate the interactive constraints"
        if name == family:
            assert changed_off == {}
        else:
            assert changed_off == pytest.approx(changed_on)


@given(poses(max_n=3), st.sampled_from(sorted(VIOLATING)))
def test_disabled_family_only_relaxes(pose: HandPose, family: str) -> None:
    base = ConstraintConfig.interactive()
    off = ConstraintEngine(disabled(base, family))
    # everything feasible under all constraints stays feasible with one off, and the
    # result with one off still satisfies the others
    res = off.project(pose).pose
    assert np.all(off.violation_deg(res) <= FEASIBLE_TOL)
    assert np.all(off.is_feasible(INTERACTIVE.project(pose).pose, tol_deg=FEASIBLE_TOL))


# ---------------------------------------------------------------------------- config
def test_from_mapping_builds_and_names_bad_keys() -> None:
    cfg = ConstraintConfig.from_mapping(
        {
            "preset": "interactive",
            "limits_deg": {"index_mcp_flex": [-20, 85]},
            "dip_pip": {"strength": 10.0, "pinky": "hard", "ring": "off"},
            "inter_finger": {"factors_deg": {"index": {"middle": [25, 18, 12]}}},
            "abduction": {"middle_max_deg": "off"},
            "weights": {"wrist_rot": 0.5},
        }
    )
    assert cfg.limits_deg[DOF_INDEX["index_mcp_flex"]].tolist() == [-20.0, 85.0]
    assert cfg.dip_pip_tolerance_deg.tolist() == [10.0, 10.0, math.inf, 0.0]
    assert cfg.influence_deg[0, 1].tolist() == [25.0, 18.0, 12.0]
    assert cfg.influence_deg[1, 0].tolist() == [30.0, 20.0, 15.0]
    assert cfg.middle_abd_max_deg == math.inf
    assert cfg.weights[DOF_INDEX["wrist_rot"]] == 0.5
    for bad, key in [
        ({"preset": "gui"}, "constraints.preset"),
        ({"limits_deg": {"index_mcp_flx": [0, 90]}}, "limits_deg.index_mcp_flx"),
        ({"limits_deg": {"index_mcp_flex": [90, 0]}}, "limits_deg.index_mcp_flex"),
        ({"limits_deg": {"index_mcp_flex": [0]}}, "limits_deg.index_mcp_flex"),
        ({"dip_pip": {"index": "soft"}}, "dip_pip.index"),
        ({"dip_pip": {"index": -1}}, "dip_pip.index"),
        ({"dip_pip": {"thumb": 1}}, "dip_pip.thumb"),
        ({"inter_finger": {"factors_deg": {"index": {"index": [1, 1, 1]}}}}, "index.index"),
        ({"inter_finger": {"enabled": "yes"}}, "inter_finger.enabled"),
        ({"abduction": {"middle_max_deg": -2}}, "middle_max_deg"),
        ({"weights": {"wrist_rot": 0}}, "weights.wrist_rot"),
        ({"bogus": 1}, "constraints.bogus"),
    ]:
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            ConstraintConfig.from_mapping(bad)


def test_config_rejects_unsatisfiable_limits() -> None:
    with pytest.raises(ConfigError, match=r"dip_pip\.index"):
        ConstraintConfig.from_mapping(
            {"preset": "interactive", "limits_deg": {"index_dip_flex": [80, 90]}}
        )


def test_limits_and_changed_api() -> None:
    assert STREAMING.limits_deg.shape == (24, 2)
    assert STREAMING.limits_deg[DOF_INDEX["index_mcp_flex"]].tolist() == [-30.0, 90.0]
    pose = HandPose.from_angles({"wrist_rot": 100.0})
    res = STREAMING.project(pose)
    assert res.changed(0) == {"wrist_rot": -20.0}
    assert not np.shares_memory(res.pose.root_quaternion_wxyz, pose.root_quaternion_wxyz)
    assert res.corrections_deg.shape == (1, 24)
    with pytest.raises(PoseError, match="unknown DOF"):
        STREAMING.apply(HandPose.rest(), active="index_mcp")


def test_every_finger_constraint_columns_are_the_dofs_module_ones() -> None:
    assert [DOF_NAMES[i] for i in MCP_FLEX] == [f"{f}_mcp_flex" for f in FINGERS]
    assert [DOF_NAMES[i] for i in PIP_FLEX] == [f"{f}_pip_flex" for f in FINGERS]
    assert [DOF_NAMES[i] for i in DIP_FLEX] == [f"{f}_dip_flex" for f in FINGERS]


# ---------------------------------------------------------------------------- command line
def test_cli_show_and_project(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from vhand_live.cli import main

    assert main(["constraints", "show", "--preset", "interactive", "--json"]) == 0
    tables = json.loads(capsys.readouterr().out)
    assert tables["inter_finger"]["factors_deg"]["index"]["middle"] == [30.0, 20.0, 15.0]
    assert tables["dip_pip"]["index"] == "hard"
    folder = tmp_path
    pose_file = folder / "pose.json"
    pose_file.write_text(json.dumps({"angles_deg": {"index_mcp_flex": 45.0}}))
    argv = ["constraints", "project", str(pose_file), "--preset", "interactive"]
    assert main([*argv, "--active", "index_mcp_flex", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["corrections_deg"] == pytest.approx({"middle_mcp_flex": 25.0, "ring_mcp_flex": 10.0})
    config = folder / "vhand.toml"
    config.write_text(
        '[constraints]\npreset = "interactive"\n[constraints.inter_finger]\nenabled = false\n'
    )
    assert main(["constraints", "project", str(pose_file), "--config", str(config), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["corrections_deg"] == {}
    config.write_text("[constraints]\nlimits_deg = { index_mcp_flex = [1] }\n")
    assert main(["constraints", "show", "--config", str(config)]) == 2
    assert "limits_deg.index_mcp_flex" in capsys.readouterr().err


# ---------------------------------------------------------------------------- exactness
@given(
    st.floats(-30, 140),
    st.floats(-30, 120),
    st.floats(0.1, 10),
    st.floats(0.1, 10),
    st.sampled_from([0.0, 5.0, 15.0]),
)
def test_dip_pip_block_is_the_exact_weighted_nearest_point(
    pip0: float, dip0: float, w_pip: float, w_dip: float, tol: float
) -> None:
    """Against brute force: for every PIP on a 0.01 deg grid the best DIP is a clip."""
    weights = np.ones(24)
    weights[DOF_INDEX["index_pip_flex"]] = w_pip
    weights[DOF_INDEX["index_dip_flex"]] = w_dip
    engine = ConstraintEngine(
        ConstraintConfig.interactive().replace(
            weights=weights, dip_pip_tolerance_deg=np.full(4, tol)
        )
    )
    res = engine.project(HandPose.from_angles({"index_pip_flex": pip0, "index_dip_flex": dip0}))
    p, d = res.pose.angle("index_pip_flex")[0], res.pose.angle("index_dip_flex")[0]
    cost = w_pip * (p - pip0) ** 2 + w_dip * (d - dip0) ** 2
    grid = np.linspace(0.0, 110.0, 11001)
    dd = np.clip(dip0, np.maximum(-10.0, 2 / 3 * grid - tol), np.minimum(90.0, 2 / 3 * grid + tol))
    ok = np.maximum(-10.0, 2 / 3 * grid - tol) <= np.minimum(90.0, 2 / 3 * grid + tol)
    brute = np.min((w_pip * (grid - pip0) ** 2 + w_dip * (dd - dip0) ** 2)[ok])
    assert cost <= brute + 1e-9


@settings(max_examples=25)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["interactive", "streaming"]))
def test_mcp_block_beats_every_sampled_feasible_pose(seed: int, preset: str) -> None:
    """The MCP search is exact: no feasible pose among 60,000 random ones (spread over the
    whole range, so over all subrange cells) is nearer than the projection."""
    rng = np.random.default_rng(seed)
    engine = INTERACTIVE if preset == "interactive" else STREAMING
    x0 = np.zeros(24)
    x0[list(MCP_FLEX)] = rng.uniform(-50, 110, 4)
    res = engine.project_angles(x0)
    best = np.sum((res - x0) ** 2)
    cand = np.zeros((60_000, 24))
    cand[:, list(MCP_FLEX)] = rng.uniform(-30, 90, (60_000, 4))
    cand = cand[engine.is_feasible(cand, tol_deg=0.0)]
    assert len(cand) > 100
    assert np.all(np.sum((cand - x0) ** 2, axis=1) >= best - 1e-9)


def test_example_config_file_loads() -> None:
    import sys

    if sys.version_info >= (3, 11):
        import tomllib
    else:
        import tomli as tomllib
    path = Path(__file__).parents[2] / "vhand_live" / "constraints" / "constraints.example.toml"
    with path.open("rb") as fh:
        table = tomllib.load(fh)["constraints"]
    cfg = ConstraintConfig.from_mapping(table)
    assert cfg.limits_deg[DOF_INDEX["index_mcp_flex"]].tolist() == [-20.0, 90.0]
    assert cfg.dip_pip_tolerance_deg.tolist() == [15.0, 15.0, 15.0, 0.0]
    assert cfg.influence_deg[0, 1].tolist() == [110.0, 100.0, 95.0]
    assert cfg.weights[DOF_INDEX["wrist_rot"]] == 0.5
    assert np.all(ConstraintEngine(cfg).is_feasible(HandPose.rest()))


def _random_cell(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """A random 4-finger cell: input, weights, boxes and pair bounds (some absent), as
    ``nearest_feasible._cell_by_active_set`` takes them."""
    x0 = rng.uniform(-60, 120, 4)
    w = rng.choice([1.0, 1.0, 0.5, 3.0], 4) * rng.uniform(0.5, 2.0, 4)
    a, b = rng.uniform(-30, 90, (2, 4))
    cell_min, cell_max = np.minimum(a, b), np.maximum(a, b)
    pair_max = np.full(16, np.inf)
    for i in range(4):
        for j in range(i + 1, 4):
            if rng.random() < 0.85:
                pair_max[4 * i + j] = rng.choice([rng.uniform(0, 80), 15.0, 22.5, 30.0])
    return x0, w, cell_min, cell_max, pair_max


def _cell_qp(
    x0: np.ndarray, w: np.ndarray, lo: np.ndarray, hi: np.ndarray, pm: np.ndarray
) -> tuple[bool, np.ndarray]:
    rows, rhs = _cell_qp_rows(lo, hi, pm)
    x = np.empty(4)
    ok = nearest_feasible.qp_diag(x0, w, rows, rhs, len(rows), x)
    return ok, x


@settings(max_examples=300)
@given(st.integers(0, 2**32 - 1))
def test_cell_active_set_closed_form_is_the_qp_minimum(seed: int) -> None:
    """Where the closed-form active-set guess claims a cell's nearest point, it is feasible and
    is the QP's (the unique minimum of a strictly convex problem)."""
    rng = np.random.default_rng(seed)
    x0, w, lo, hi, pm = _random_cell(rng)
    x = np.empty(4)
    claimed = nearest_feasible._cell_by_active_set(
        x0, w, lo, hi, pm, x, np.empty(15), np.empty(18, dtype=np.int64)
    )
    ok, x_qp = _cell_qp(x0, w, lo, hi, pm)
    if not ok:
        assert not claimed  # an empty cell has no nearest point to claim
        return
    if claimed:
        assert np.all(x >= lo - 1e-9) and np.all(x <= hi + 1e-9)
        for i in range(4):
            for j in range(i + 1, 4):
                assert abs(x[i] - x[j]) <= pm[4 * i + j] + 1e-9
        assert np.sum(w * (x - x0) ** 2) <= np.sum(w * (x_qp - x0) ** 2) + 1e-9
        np.testing.assert_allclose(x, x_qp, atol=1e-7)


def test_cell_active_set_solves_chains_without_the_qp() -> None:
    """The closed form handles the common shapes itself: one violated pair, and a chain of
    neighbours held at their bounds (index-middle-ring spread apart)."""
    w = np.ones(4)
    lo, hi = np.full(4, -30.0), np.full(4, 90.0)
    pm = np.full(16, np.inf)
    pm[4 * 0 + 1] = pm[4 * 1 + 2] = pm[4 * 2 + 3] = 15.0
    x = np.empty(4)
    for x0 in ([0.0, 40.0, 40.0, 40.0], [0.0, 40.0, 80.0, 80.0], [90.0, 0.0, 90.0, 0.0]):
        start = np.array(x0)
        assert nearest_feasible._cell_by_active_set(
            start, w, lo, hi, pm, x, np.empty(15), np.empty(18, dtype=np.int64)
        )
        ok, x_qp = _cell_qp(start, w, lo, hi, pm)
        assert ok
        np.testing.assert_allclose(x, x_qp, atol=1e-9)


# ---------------------------------------------------------------------------- MCP search
# Values where the MCP search changes its mind: the limits, the subrange boundaries, a hair to
# either side, and far outside (finite extremes).
MCP_EDGES = [-30.0, 30.0, 60.0, 90.0]
mcp_values = st.one_of(
    st.floats(-60, 130, allow_nan=False),
    st.sampled_from(MCP_EDGES).flatmap(
        lambda edge: st.sampled_from([0.0, 1e-12, -1e-12, 1e-7, -1e-7, 0.5, -0.5]).map(
            lambda offset: edge + offset
        )
    ),
    st.sampled_from([-1e12, -1e6, 1e6, 1e12]),
)


def _cell_qp_rows(
    lo: np.ndarray, hi: np.ndarray, pair_max: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    rows, rhs = [], []
    for k in range(4):
        rows += [np.eye(4)[k], -np.eye(4)[k]]
        rhs += [hi[k], -lo[k]]
    for i in range(4):
        for j in range(i + 1, 4):
            if pair_max[4 * i + j] != np.inf:
                d = np.eye(4)[i] - np.eye(4)[j]
                rows += [d, -d]
                rhs += [pair_max[4 * i + j]] * 2
    return np.array(rows), np.array(rhs)


def mcp_brute_force(engine: ConstraintEngine, x0: np.ndarray) -> list[tuple[float, np.ndarray]]:
    """Every non-empty subrange cell's nearest point to the four MCP flexions ``x0`` and its
    cost, cheapest first: each cell's QP solved by the dual active-set solver, none skipped."""
    lim = engine.limits_deg[list(MCP_FLEX)]
    b0, b1 = engine.config.subrange_bounds_deg
    infl = engine.config.influence_deg
    w = engine.config.weights[list(MCP_FLEX)]
    # subrange s of a finger: [lo, b0], [b0, b1], [b1, hi] (closed, as the cells are)
    edges = [(lim[k, 0], min(lim[k, 1], b0), max(lim[k, 0], b0), min(lim[k, 1], b1),
              max(lim[k, 0], b1), lim[k, 1]) for k in range(4)]  # fmt: skip
    found = []
    for sub in np.ndindex(3, 3, 3, 3):
        lo = np.array([edges[k][2 * s] for k, s in enumerate(sub)])
        hi = np.array([edges[k][2 * s + 1] for k, s in enumerate(sub)])
        if np.any(lo > hi):
            continue
        pair_max = np.full(16, np.inf)
        for i in range(4):
            for j in range(i + 1, 4):
                pair_max[4 * i + j] = min(infl[i, j, sub[i]], infl[j, i, sub[j]])
        rows, rhs = _cell_qp_rows(lo, hi, pair_max)
        x = np.empty(4)
        if nearest_feasible.qp_diag(x0, w, rows, rhs, len(rows), x):
            found.append((float(np.sum(w * (x - x0) ** 2)), np.clip(x, lo, hi)))
    return sorted(found, key=lambda cell: cell[0])


_MCP_WEIGHTS = np.ones(24)
_MCP_WEIGHTS[list(MCP_FLEX)] = [0.5, 1.0, 3.0, 1.7]
WEIGHTED = ConstraintEngine(ConstraintConfig.interactive().replace(weights=_MCP_WEIGHTS))


@settings(max_examples=300)
@given(
    st.lists(mcp_values, min_size=4, max_size=4),
    st.sampled_from([INTERACTIVE, STREAMING, WEIGHTED]),
)
def test_mcp_search_is_the_brute_force_minimum(
    values: list[float], engine: ConstraintEngine
) -> None:
    """The pruned, best-first search returns the cheapest of all 81 cells' nearest points
    (its cost to round-off; the point itself unless another cell is as cheap)."""
    x0 = np.array(values)
    ang = np.zeros(24)
    ang[list(MCP_FLEX)] = x0
    out = engine.project_angles(ang)[list(MCP_FLEX)]
    w = engine.config.weights[list(MCP_FLEX)]
    cost = float(np.sum(w * (out - x0) ** 2))
    cells = mcp_brute_force(engine, x0)
    best_cost, best_x = cells[0]
    scale = max(1.0, best_cost)
    assert abs(cost - best_cost) <= 1e-9 * scale
    ang[list(MCP_FLEX)] = out
    assert engine.violation_deg(ang)[0] <= FEASIBLE_TOL
    runner_up = next((c for c, x in cells[1:] if np.abs(x - best_x).max() > 1e-6), np.inf)
    if np.abs(x0).max() <= 1e3 and runner_up > best_cost + 1e-6 * scale:
        np.testing.assert_allclose(out, best_x, atol=1e-7)


@pytest.mark.parametrize("extreme", [1e200, -1e200, 1.7e308, -1.7e308])
def test_mcp_search_returns_a_feasible_pose_when_costs_overflow(extreme: float) -> None:
    """Beyond ~1e154 deg every squared distance is inf: the pose is still made feasible."""
    ang = np.zeros((3, 24))
    ang[0, list(MCP_FLEX)] = [extreme, -extreme, 0.0, extreme]
    ang[1, list(MCP_FLEX)] = [extreme, extreme, extreme, -extreme]
    ang[2, list(MCP_FLEX)] = [-extreme, 50.0, extreme, 0.0]
    for engine in (INTERACTIVE, STREAMING):
        out = engine.project_angles(ang)
        assert np.all(np.isfinite(out))
        assert np.all(engine.violation_deg(out) <= FEASIBLE_TOL)


@settings(max_examples=300)
@given(st.integers(0, 2**32 - 1), st.integers(0, 2))
def test_cell_split_bound_point_is_the_qp_minimum(seed: int, split: int) -> None:
    """Where the two pairs of a split prove a cell's nearest point, it is the QP's; otherwise
    the pair bounds it holds are a starting guess from which the active-set guess still
    proves only the QP's minimum."""
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-60, 120, 4)
    w = rng.choice([1.0, 0.5, 3.0], 4) * rng.uniform(0.5, 2.0, 4)
    config = INTERACTIVE.config
    bounds, infl = config.subrange_bounds_deg, config.influence_deg
    sub = rng.integers(0, 3, 4)
    edges = [-30.0, bounds[0], bounds[1], 90.0]
    cell_lo = np.array([edges[s] for k in range(4) for s in range(3)])
    cell_hi = np.array([edges[s + 1] for k in range(4) for s in range(3)])
    lo, hi = cell_lo[3 * np.arange(4) + sub], cell_hi[3 * np.arange(4) + sub]
    pair_max = np.full(16, np.inf)
    for i in range(4):
        for j in range(i + 1, 4):
            pair_max[4 * i + j] = min(infl[i, j, sub[i]], infl[j, i, sub[j]])
    rows, rhs = _cell_qp_rows(lo, hi, pair_max)
    x_qp = np.empty(4)
    ok = nearest_feasible.qp_diag(x0, w, rows, rhs, len(rows), x_qp)
    x, sign, ij = np.empty(4), np.empty(3), np.empty(6, dtype=np.int64)
    n_start = nearest_feasible._cell_by_split(
        x0, w, sub, cell_lo, cell_hi, infl, split, x, sign, ij[:3], ij[3:]
    )
    if n_start < 0:
        assert ok
        np.testing.assert_allclose(x, x_qp, atol=1e-7)
        return
    fs, js = np.empty(15), np.zeros(18, dtype=np.int64)
    fs[4 : 4 + n_start], js[8 : 8 + n_start], js[11 : 11 + n_start] = (
        sign[:n_start], ij[:n_start], ij[3 : 3 + n_start],
    )  # fmt: skip
    if nearest_feasible._cell_by_active_set(x0, w, lo, hi, pair_max, x, fs, js, n_start):
        assert ok
        np.testing.assert_allclose(x, x_qp, atol=1e-7)
