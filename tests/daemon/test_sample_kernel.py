"""The daemon's fused per-sample kernel against the stages called one by one.

:class:`StagedPipeline` is the pipeline as the stages' own APIs compose it (calibration, the
mask merge, a checked HandPose, PoseSmoother, ConstraintEngine, HandKinematics): what the
daemon computed before its stages ran in one numba call. Every published pose, its keypoints,
its corrections and every drop must be the same.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from vhand_live.constraints import nearest_feasible
from vhand_live.constraints.engine import ConstraintEngine, Correction
from vhand_live.daemon.config import DaemonConfig
from vhand_live.daemon.pipeline import Pipeline, PublishedPose
from vhand_live.daemon.status import DaemonStats
from vhand_live.devices.calibration import Calibration
from vhand_live.errors import ConfigError
from vhand_live.model import dofs
from vhand_live.model.kinematics import kinematics_for
from vhand_live.model.pose import Hand, HandPose
from vhand_live.rate_limited_log import RateLimitedLog
from vhand_live.smoothing.one_euro import PoseSmoother


class StagedPipeline:
    """The reference: each stage through its own API, in the pipeline's order."""

    def __init__(self, cfg: DaemonConfig) -> None:
        self.hand: Hand = cfg.source.hand
        self.engine = ConstraintEngine(cfg.constraints.rules) if cfg.constraints.enabled else None
        sm = cfg.smoothing
        self.smoother = (
            PoseSmoother(min_cutoff=sm.min_cutoff_hz, beta=sm.beta, d_cutoff=sm.d_cutoff_hz)
            if sm.enabled
            else None
        )
        self.kinematics = kinematics_for(cfg.model.size)
        self.held = HandPose.rest(hand=self.hand)
        self.dropped = 0

    def angles(
        self, stamp: float, angles: np.ndarray, mask: np.ndarray | None
    ) -> tuple[HandPose, np.ndarray, dict[str, float]] | None:
        held = self.held
        if mask is not None and not mask.all():
            angles = np.where(mask, angles, held.angles_deg[0])
        if not np.all(np.isfinite(angles)):
            self.dropped += 1
            return None
        pose = HandPose(angles[None, :], held.root_position_m, held.root_quaternion_wxyz, self.hand)
        return self.pose(stamp, pose)

    def pose(self, stamp: float, pose: HandPose) -> tuple[HandPose, np.ndarray, dict[str, float]]:
        if self.smoother is not None:
            pose = self.smoother(pose, stamp)
        corrections: dict[str, float] = {}
        if self.engine is not None:
            projected = self.engine.project_angles(pose.angles_deg)
            corrections = Correction(pose, projected - pose.angles_deg).changed()
            pose = pose.replace(angles_deg=projected)
        keypoints = self.kinematics.keypoints(pose)[0]
        self.held = pose
        return pose, keypoints, corrections


def pipeline_for(cfg: DaemonConfig) -> Pipeline:
    return Pipeline(cfg, None, DaemonStats(), RateLimitedLog(logging.getLogger("test"), 5.0))


def assert_same(got: PublishedPose | None, want: tuple[HandPose, np.ndarray, dict[str, float]]):
    assert got is not None
    pose, keypoints, corrections = want
    np.testing.assert_allclose(got.pose.angles_deg, pose.angles_deg, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.pose.root_position_m, pose.root_position_m, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        got.pose.root_quaternion_wxyz, pose.root_quaternion_wxyz, rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(got.keypoints_m, keypoints, rtol=0, atol=1e-12)
    assert got.pose.hand == pose.hand
    assert set(got.corrections_deg) == set(corrections)
    for name, value in corrections.items():
        assert got.corrections_deg[name] == pytest.approx(value, abs=1e-9)


def configs(hand: Hand, smoothing: bool, constraints: bool) -> DaemonConfig:
    cfg = DaemonConfig()
    return replace(
        cfg,
        source=replace(cfg.source, hand=hand),
        smoothing=replace(cfg.smoothing, enabled=smoothing),
        constraints=replace(cfg.constraints, enabled=constraints),
    )


angle_values = st.floats(-200, 200, allow_nan=False) | st.sampled_from([np.nan, np.inf, 0.0])
samples = st.lists(
    st.tuples(
        hnp.arrays(np.float64, 24, elements=angle_values),
        st.none() | hnp.arrays(np.bool_, 24),
        # stamp steps: ahead, repeated, a little back (held), far back (restart)
        st.sampled_from([0.001, 0.01, 0.0, -0.1, -2.0]),
    ),
    min_size=1,
    max_size=25,
)


@given(
    samples,
    st.sampled_from(["right", "left"]),
    st.booleans(),
    st.booleans(),
)
def test_angle_samples_publish_what_the_stages_compute(
    stream: list[tuple[np.ndarray, np.ndarray | None, float]],
    hand: Hand,
    smoothing: bool,
    constraints: bool,
) -> None:
    cfg = configs(hand, smoothing, constraints)
    fused, staged = pipeline_for(cfg), StagedPipeline(cfg)
    stamp = 1.7e9
    for angles, mask, step in stream:
        stamp += step
        published = fused.submit_angles(stamp, angles, "test", mask=mask)
        want = staged.angles(stamp, angles, mask)
        assert published == (want is not None)
        if want is not None:
            assert_same(fused.latest(), want)
    assert fused.stats.dropped.get("non_finite", 0) == staged.dropped
    if smoothing:
        assert fused.smoother is not None and staged.smoother is not None
        assert fused.smoother.restarts == staged.smoother.restarts


channel_values = st.floats(-100, 5000, allow_nan=False) | st.just(np.nan)


LUCIDGLOVES = Calibration.default_for("lucidgloves")


@given(
    st.lists(
        hnp.arrays(np.float64, len(LUCIDGLOVES.channel_names), elements=channel_values),
        min_size=1,
        max_size=15,
    )
)
def test_glove_channels_calibrated_in_the_kernel_equal_the_calibration(
    stream: list[np.ndarray],
) -> None:
    """Raw LucidGloves counts through the kernel's calibration (the affine fold; the exact
    per-DOF mask for a sample with a missing (NaN) channel) give the calibration's angles."""
    calibration = Calibration.default_for("lucidgloves")
    assert calibration.affine is not None
    cfg = configs("right", True, True)
    fused, staged = pipeline_for(cfg), StagedPipeline(cfg)
    stamp = 1.7e9
    for channels in stream:
        stamp += 0.001
        published = fused.submit_channels(
            stamp, channels, "test", calibration.affine, calibration.to_angles
        )
        angles, mask = calibration.to_angles(channels)
        want = staged.angles(stamp, angles, mask)
        assert published == (want is not None)
        if want is not None:
            assert_same(fused.latest(), want)


@given(st.lists(st.tuples(hnp.arrays(np.float64, 24, elements=st.floats(-90, 90)),
                          st.floats(0.0, 0.05)), min_size=1, max_size=10))  # fmt: skip
def test_full_poses_publish_what_the_stages_compute(stream: list[tuple[np.ndarray, float]]) -> None:
    """Playback and manual poses (their own root) take the same kernel."""
    cfg = configs("left", True, True)
    fused, staged = pipeline_for(cfg), StagedPipeline(cfg)
    rng = np.random.default_rng(len(stream))
    stamp = 1.7e9
    for angles, step in stream:
        stamp += step
        pose = HandPose(angles, rng.normal(size=3), rng.normal(size=4), "left")
        assert fused.submit_pose(stamp, pose, "test")
        assert_same(fused.latest(), staged.pose(stamp, pose))


def test_published_arrays_are_not_reused() -> None:
    """A consumer may keep a published pose (takes append them): the next sample must not
    write into its arrays."""
    pipeline = pipeline_for(configs("right", True, True))
    pipeline.submit_angles(1.7e9, np.full(24, 10.0), "test")
    first = pipeline.latest()
    assert first is not None
    kept = (first.pose.angles_deg.copy(), first.keypoints_m.copy())
    pipeline.submit_angles(1.7e9 + 0.01, np.full(24, 40.0), "test")
    assert np.array_equal(first.pose.angles_deg, kept[0])
    assert np.array_equal(first.keypoints_m, kept[1])


def test_a_non_finite_stamp_fails_as_the_smoother_does_and_changes_nothing() -> None:
    pipeline = pipeline_for(configs("right", True, True))
    assert pipeline.submit_angles(1.7e9, np.full(24, 10.0), "test")
    before = pipeline.latest()
    with pytest.raises(ConfigError, match="timestamp must be finite"):
        pipeline.submit_angles(float("nan"), np.full(24, 30.0), "test")
    assert pipeline.latest() is before
    assert pipeline.stats.received == 2  # counted, as before the fused kernel
    assert pipeline.submit_angles(1.7e9 + 0.01, np.full(24, 10.0), "test")


def test_inputs_of_other_types_are_converted_not_compiled_for() -> None:
    """Read-only, float32 and list angles publish the same pose as a float64 array."""
    cfg = configs("right", False, True)
    values = np.linspace(-30, 100, 24)
    frozen = values.copy()
    frozen.flags.writeable = False
    results = []
    for angles in (values, frozen, values.astype(np.float32), values.tolist()):
        pipeline = pipeline_for(cfg)
        assert pipeline.submit_angles(1.7e9, angles, "test")  # type: ignore[arg-type]
        latest = pipeline.latest()
        assert latest is not None
        results.append(latest.pose.angles_deg)
    np.testing.assert_allclose(results[1], results[0], atol=0)
    np.testing.assert_allclose(results[3], results[0], atol=0)
    np.testing.assert_allclose(results[2], results[0], atol=1e-4)  # float32 input
    pipeline = pipeline_for(cfg)
    assert not pipeline.submit_angles(1.7e9, np.zeros(23), "test")
    assert pipeline.stats.dropped["field"] == 1


def test_constraint_kernels_read_the_dof_columns_of_model_dofs() -> None:
    """The projection's finger blocks are the columns model.dofs names (issue 15 item 6)."""
    for f, finger in enumerate(dofs.FINGERS):
        assert nearest_feasible._MCP[f] == dofs.DOF_INDEX[f"{finger}_mcp_flex"]
        assert nearest_feasible._PIP[f] == dofs.DOF_INDEX[f"{finger}_pip_flex"]
        assert nearest_feasible._DIP[f] == dofs.DOF_INDEX[f"{finger}_dip_flex"]
    assert dofs.DOF_INDEX["middle_mcp_abd"] == nearest_feasible._MIDDLE_ABD
    assert dofs.DOF_INDEX["ring_mcp_abd"] == nearest_feasible._RING_ABD
    assert dofs.DOF_INDEX["pinky_mcp_abd"] == nearest_feasible._PINKY_ABD


def test_integer_counts_take_the_kernel_and_equal_the_calibration() -> None:
    """A driver's integer counts (the LucidGloves alpha format) are calibrated in the kernel."""
    calibration = Calibration.default_for("lucidgloves")
    assert calibration.affine is not None
    cfg = configs("right", True, True)
    fused, staged = pipeline_for(cfg), StagedPipeline(cfg)
    counts = np.arange(len(calibration.channel_names), dtype=np.int64) * 97 % 4096
    for k in range(3):
        stamp = 1.7e9 + 0.01 * k
        assert fused.submit_channels(
            stamp, counts + k, "test", calibration.affine, calibration.to_angles
        )
        angles, mask = calibration.to_angles(counts + k)
        want = staged.angles(stamp, angles, mask)
        assert want is not None
        assert_same(fused.latest(), want)
    assert "calibration" not in fused.stats.stage_s  # one kernel call, no separate stage


def test_channels_of_the_wrong_shape_meet_the_calibrations_check() -> None:
    """The kernel trusts its shapes (numba does not check bounds): a sample with too few
    channels is refused by the calibration's own check instead of being read past its end."""
    calibration = Calibration.default_for("lucidgloves")
    assert calibration.affine is not None
    pipeline = pipeline_for(configs("right", True, True))
    short = np.zeros(len(calibration.channel_names) - 1)
    with pytest.raises(ConfigError, match="expects"):
        pipeline.submit_channels(1.7e9, short, "test", calibration.affine, calibration.to_angles)
    assert pipeline.latest() is None


def test_the_stage_figures_time_the_first_sample_and_one_in_every_few() -> None:
    """Reading the thread's CPU clock is a system call, so ``stage_cpu_us`` times the first
    sample and then one in STAGE_SAMPLE_EVERY; every sample is still published and counted."""
    from vhand_live.daemon.pipeline import STAGE_SAMPLE_EVERY

    pipeline = pipeline_for(configs("right", True, True))
    angles = np.full(dofs.NUM_DOFS, 10.0)
    samples = 2 * STAGE_SAMPLE_EVERY + 3
    for k in range(samples):
        assert pipeline.submit_angles(1.7e9 + 0.01 * k, angles + k % 5, "test")
        if k == 0:
            assert pipeline.stats.stage_calls["pose"] == 1
    timed = -(-samples // STAGE_SAMPLE_EVERY)  # the first, then every STAGE_SAMPLE_EVERY-th
    assert pipeline.stats.stage_calls["pose"] == pipeline.stats.stage_calls["publish"] == timed
    assert pipeline.stats.received == samples and pipeline.latest().seq == samples
    snapshot = pipeline.stats.snapshot()["stage_cpu_us"]
    assert snapshot["pose"] > 0 and snapshot["publish"] > 0
