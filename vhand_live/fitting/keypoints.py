"""Keypoints to constrained joint angles: fit the hand model to 21 keypoints.

A vision system sends 21 keypoints in MediaPipe order (e.g. MediaPipe world landmarks), in
metres, in any orientation. :class:`KeypointFitter` finds the root placement and the 21 digit
angles whose forward kinematics matches them, in two stages per frame:

1. **unconstrained fit** -- Levenberg-Marquardt on the confidence-weighted squared keypoint
   error over (21 angles, root rotation, root position), with an analytic Jacobian (numba),
   the angles only kept within the static limits widened by ``stage1_margin_deg``.
   A cold start begins from a closed-form estimate (hand_reference.yaml
   ``angle_estimation_from_21_keypoints``): the palm's rigid points (wrist, thumb CMC, finger
   MCPs) give the root by weighted Kabsch alignment, then each bone's direction in its parent
   joint's frame gives that joint's angles. A warm start begins from the previous frame.
2. **constrained fit** -- from the projection of stage 1, a few LM steps each projected onto
   the engine's constraint set (static limits and dynamic constraints), with the DIP ~ 2/3 PIP
   coupling as a soft prior where the finger's distal keypoints are missing or uncertain.

``FitResult.corrections_deg`` is stage 2 minus stage 1: what the constraints changed relative
to what the keypoints alone say. The wrist angles are folded into the root (keypoints without a
forearm cannot separate them), so the fitted pose has zero wrist angles and its wrist frame is
its root frame.

The hand size is estimated over the first ``size_frames`` frames of a stream, then frozen
until :meth:`reset`: each frame's stage 1 also fits a scale of the skeleton (hand length), the
bone lengths give the breadth and the keypoint noise level (:func:`size_sample`), and the
frames' mean is combined with the ANSUR II population prior by inverse variance
(:func:`combine_size_samples`): exact for noise-free keypoints, steady for noisy ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vhand_live.constraints.engine import CHANGE_EPS_DEG, ConstraintEngine
from vhand_live.errors import FitError
from vhand_live.fitting import levenberg_marquardt as fk
from vhand_live.fitting.pose_prior import NO_PRIOR_TERMS, PriorTerms
from vhand_live.model.dofs import (
    DOF_NAMES,
    KEYPOINT_CHAINS,
    KEYPOINT_NAMES,
    KEYPOINT_PARENTS,
    NUM_DOFS,
)
from vhand_live.model.kinematics import SkeletonArrays
from vhand_live.model.pose import HandPose
from vhand_live.model.rotation_kernels import matrix_to_quat_into
from vhand_live.model.rotations import quat_to_matrix
from vhand_live.model.skeleton import (
    CMC_DISTAL_HL,
    CMC_LATERAL_HB,
    DEFAULT_HAND_SIZE,
    HAND_SIZE_PRESETS,
    METACARPAL_LATERAL_HB,
    SEGMENT_RATIOS,
    THUMB_PALMAR_OFFSET_HB,
    HandSize,
    HandSkeleton,
    hand_size,
)

FloatArray = NDArray[np.float64]
FitHand = Literal["right", "left", "auto"]

# Rigid in the wrist frame: wrist, thumb CMC, the four finger MCPs.
PALM_KEYPOINTS = (KEYPOINT_CHAINS[0][0], *(chain[1] for chain in KEYPOINT_CHAINS))
_PALM_INDEX = np.array(PALM_KEYPOINTS)
_SEGMENT_BONES = np.array([b for b in range(20) if b % 4 != 0])  # child keypoint = b + 1
_PARENTS = np.array(KEYPOINT_PARENTS[1:])
_NO_PRIOR = np.zeros(4)
# The keypoints that observe each finger's DIP angle: PIP, DIP and tip (index .. pinky).
_DIP_OBSERVERS = np.array([chain[2:] for chain in KEYPOINT_CHAINS[1:]])


@dataclass(frozen=True)
class FitResult:
    """One fitted frame.

    Attributes
    ----------
    pose : (N = 1) the constrained pose; wrist angles 0 (wrist frame = root frame).
    residual_m : mean distance between the fitted and the given keypoints over the keypoints
        used (confidence >= ``min_confidence``), metres.
    corrections_deg : (24,) constrained minus unconstrained angles (stage 2 - stage 1).
    hand_size : the hand size the fit used.
    unconstrained_pose : (N = 1) the stage-1 fit (what the keypoints alone say).
    keypoints_m : (21, 3) forward kinematics of ``pose``.
    iterations : LM iterations of both stages.
    warm : the fit started from the previous frame.
    """

    pose: HandPose
    residual_m: float
    corrections_deg: FloatArray
    hand_size: HandSize
    unconstrained_pose: HandPose
    keypoints_m: FloatArray = field(repr=False)
    iterations: int = 0
    warm: bool = False

    @property
    def hand(self) -> str:
        """The chirality fitted (``"right"``/``"left"``; useful with ``hand="auto"``)."""
        return self.pose.hand

    def changed(self, eps_deg: float = CHANGE_EPS_DEG) -> dict[str, float]:
        """DOF name -> change (deg) the constraints made, for ``corrections_deg`` on the wire."""
        row = self.corrections_deg
        return {DOF_NAMES[j]: float(row[j]) for j in np.flatnonzero(np.abs(row) > eps_deg)}


@dataclass
class _State:
    angles: FloatArray
    quat: FloatArray
    pos: FloatArray
    left: bool


class _Model:
    """The numba kernels' view of one skeleton."""

    def __init__(self, size: HandSize) -> None:
        self.size = size
        sk = HandSkeleton.from_size(size)
        self.arrays = SkeletonArrays.of(sk)
        self.palm_local = np.zeros((6, 3))
        self.palm_local[1:] = sk.base_offset_m


class KeypointFitter:
    """Fits constrained hand poses to 21 keypoints, frame after frame (warm-started).

    Parameters
    ----------
    engine : the constraints to enforce (default: streaming :class:`ConstraintEngine`).
    size : a hand size preset name, a :class:`HandSize`, or None to estimate it from the bones.
    min_confidence : keypoints below this confidence are ignored (missing).
    size_frames : frames over which the size estimate is refined before it is frozen.
    coupling_prior_m_per_deg : soft DIP ~ ratio * PIP prior: a departure of 1 deg costs as
        much as this keypoint error, scaled by how uncertain the finger's DIP and tip are.
    stage1_margin_deg : the unconstrained stage keeps the angles within the static limits
        widened by this much (the same bone directions are also reached by flipped or wound-up
        angle sets; those are not what the keypoints "say").
    """

    def __init__(
        self,
        engine: ConstraintEngine | None = None,
        size: str | HandSize | None = None,
        *,
        min_confidence: float = 0.2,
        size_frames: int = 15,
        coupling_prior_m_per_deg: float = 2e-4,
        max_iter_cold: int = 30,
        max_iter_warm: int = 8,
        max_iter_constrained: int = 25,
        stage1_margin_deg: float = 30.0,
    ) -> None:
        self.engine = engine if engine is not None else ConstraintEngine()
        self._fixed_size = None if size is None else hand_size(size)
        self.min_confidence = float(min_confidence)
        self.size_frames = int(size_frames)
        self.coupling_prior = float(coupling_prior_m_per_deg) ** 2
        self.max_iter_cold = int(max_iter_cold)
        self.max_iter_warm = int(max_iter_warm)
        self.max_iter_constrained = int(max_iter_constrained) + 1
        # The engine's own kernel arguments: the LM kernel projects with them.
        self._projection = fk.Projection(*self.engine.kernel_args)
        # the fingers whose DIP ~ PIP coupling the engine enforces: there the prior speaks
        self._coupled = np.where(np.isinf(self._projection.tol), 0.0, 1.0)
        lim = self.engine.limits_deg[: fk.NUM_FIT_ANGLES]
        margin = float(stage1_margin_deg)
        # (wide where limits are off: the angles still must not wind up)
        self._model = _Model(self._fixed_size or HAND_SIZE_PRESETS[DEFAULT_HAND_SIZE])
        self._stage1_box = np.ascontiguousarray(
            np.stack(
                [np.maximum(lim[:, 0] - margin, -180.0), np.minimum(lim[:, 1] + margin, 180.0)],
                axis=1,
            )
        )
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the warm start (and the size estimate, when it is estimated)."""
        self._state: _State | None = None
        self._pose_terms = NO_PRIOR_TERMS
        self._size_samples: list[tuple[float, float, float]] = []
        size = self._fixed_size or HAND_SIZE_PRESETS[DEFAULT_HAND_SIZE]
        if self._model.size != size:
            self._model = _Model(size)

    @property
    def hand_size(self) -> HandSize:
        """The hand size in use."""
        return self._model.size

    @property
    def size_settled(self) -> bool:
        """True once the size is fixed (given, or estimated over ``size_frames`` frames)."""
        return self._fixed_size is not None or len(self._size_samples) >= self.size_frames

    # ------------------------------------------------------------------ fitting
    def fit(
        self,
        keypoints_m: ArrayLike,
        confidence: ArrayLike | None = None,
        hand: FitHand = "right",
        *,
        pose_prior: PriorTerms = NO_PRIOR_TERMS,
    ) -> FitResult:
        """Fit one frame of 21 keypoints (metres, MediaPipe order, any orientation).

        ``confidence`` (21,) in [0, 1] weights the keypoints; a missing keypoint may be NaN if
        its confidence is 0. ``hand="auto"`` fits both chiralities on a cold start and keeps
        the better one (a mirrored image swaps handedness). ``pose_prior``: a learned prior's
        weighted terms (:meth:`~vhand_live.fitting.pose_prior.PosePrior.terms`) that both
        stages add to their cost. Raises :class:`FitError` for
        malformed input, NaNs with nonzero confidence, too few palm keypoints, or bone lengths
        that are not a human hand in metres.
        """
        y, w = self._check_input(keypoints_m, confidence)
        self._pose_terms = pose_prior  # (this frame's: every stage's target takes it)
        if hand not in ("right", "left", "auto"):
            raise FitError(f"hand must be 'right', 'left' or 'auto', got {hand!r}")
        y = np.where(np.isfinite(y), y, 0.0)
        estimating = self._fixed_size is None and len(self._size_samples) < self.size_frames
        bones = size_sample(y, w) if estimating else None
        if bones is not None and not self._size_samples:
            self._set_size(combine_size_samples([bones]))  # a first guess to start from
        fit_scale = bones is not None
        state = self._state
        warm = state is not None and (hand == "auto" or state.left == (hand == "left"))
        if warm and not fit_scale:
            assert state is not None
            done = self._warm_fit(y, w, state)
            if isinstance(done, FitResult):
                return done
            cost, stage1, scale, it1 = done  # stage 1 lost track (the kernel's same test)
        elif warm:
            assert state is not None
            cost, stage1, scale, it1 = self._stage1(y, w, state, self.max_iter_warm, fit_scale)
        elif hand == "auto":
            as_right = self._stage1_cold(y, w, False, fit_scale)
            as_left = self._stage1_cold(y, w, True, fit_scale)
            cost, stage1, scale, it1 = as_right if as_right[0] <= as_left[0] else as_left
        else:
            cost, stage1, scale, it1 = self._stage1_cold(y, w, hand == "left", fit_scale)
        if warm and cost > 4 * self._cold_threshold(w):
            # lost track (a jump, a new hand): a cold start may do better (a NaN cost is not
            # lost track, here as in the kernel)
            assert state is not None
            cold = self._stage1_cold(y, w, state.left, fit_scale)
            if cold[0] < cost:
                cost, stage1, scale, it1 = cold
        if bones is not None:
            # the frame's hand length from the fitted scale (all 21 keypoints, unbiased by
            # noise), its breadth and noise level from the bone lengths
            size = self._model.size
            self._size_samples.append((size.length_mm * scale, bones[1], bones[2]))
            self._set_size(combine_size_samples(self._size_samples))
        stage2, it2 = self._stage2(y, w, stage1)
        self._state = _State(
            stage2.angles.copy(), stage2.quat.copy(), stage2.pos.copy(), stage2.left
        )
        return self._result(y, w, stage1, stage2, it1 + it2, stage2.left, warm)

    def _warm_fit(
        self, y: FloatArray, w: FloatArray, state: _State
    ) -> FitResult | tuple[float, _State, float, int]:
        """A warm frame at a held size: both stages in one kernel call (the common case of a
        stream; the same two LM runs as :meth:`_stage1` then :meth:`_stage2`). When stage 1
        has lost track, its ``(cost, state, scale, iterations)`` for the caller to compare with
        a cold start."""
        ang, quat, pos = state.angles.copy(), state.quat.copy(), state.pos.copy()
        stage1 = _State(np.empty_like(ang), np.empty(4), np.empty(3), state.left)
        kp = np.empty((21, 3))
        out = np.empty(4)
        ratio = self._projection.ratio
        ok = fk.two_stage_fit(
            ang,
            quat,
            pos,
            stage1.angles,
            stage1.quat,
            stage1.pos,
            fk.FitTarget(y, w, state.left, _NO_PRIOR, ratio, *self._pose_terms),
            fk.FitTarget(y, w, state.left, self._coupling_prior(w), ratio, *self._pose_terms),
            self._model.arrays,
            self._projection,
            fk.Controls(False, self.max_iter_warm, 1e-5, False, self._stage1_box),
            fk.Controls(True, self.max_iter_constrained, 1e-5, False, self._stage1_box),
            4 * self._cold_threshold(w),
            kp,
            out,
        )
        if not ok:
            return float(out[0]), stage1, 1.0, int(out[1])
        stage2 = _State(ang, quat, pos, state.left)
        self._state = _State(ang.copy(), quat.copy(), pos.copy(), state.left)
        return self._result_of(stage1, stage2, int(out[1] + out[2]), kp, float(out[3]), warm=True)

    def _set_size(self, size: HandSize) -> None:
        if size != self._model.size:
            self._model = _Model(size)

    def _cold_threshold(self, w: FloatArray) -> float:
        # mean weighted squared error of a 10 mm miss per used keypoint; the stage-1 cost it is
        # compared with also holds the pose prior's weighted penalty (when the fit has one)
        return float(np.sum(w)) * 1e-4

    def _stage1_cold(
        self, y: FloatArray, w: FloatArray, left: bool, fit_scale: bool
    ) -> tuple[float, _State, float, int]:
        quat, pos = self._palm_alignment(y, w, left)
        R = quat_to_matrix(quat)
        local = (y - pos) @ R
        if left:
            local[:, 0] = -local[:, 0]
        angles = np.zeros(fk.NUM_FIT_ANGLES)
        fk.analytic_angles(local, w, self._model.arrays, np.zeros(fk.NUM_FIT_ANGLES), angles)
        angles = np.clip(angles, self._stage1_box[:, 0], self._stage1_box[:, 1])
        start = _State(angles, quat, pos, left)
        return self._stage1(y, w, start, self.max_iter_cold, fit_scale)

    def _stage1(
        self, y: FloatArray, w: FloatArray, start: _State, max_iter: int, fit_scale: bool
    ) -> tuple[float, _State, float, int]:
        """Unconstrained LM (optionally with the skeleton's scale): (cost, state, scale, its)."""
        s1 = _State(start.angles.copy(), start.quat.copy(), start.pos.copy(), start.left)
        scale = np.ones(1)
        cost = np.zeros(1)
        target = fk.FitTarget(y, w, s1.left, _NO_PRIOR, self._projection.ratio, *self._pose_terms)
        controls = fk.Controls(False, max_iter, 1e-5, fit_scale, self._stage1_box)
        it = fk.levenberg_marquardt(
            s1.angles,
            s1.quat,
            s1.pos,
            scale,
            target,
            self._model.arrays,
            self._projection,
            controls,
            cost,
        )
        return float(cost[0]), s1, float(scale[0]), it

    def _stage2(self, y: FloatArray, w: FloatArray, stage1: _State) -> tuple[_State, int]:
        """Constrained LM from the projection of stage 1 (one extra iteration projects)."""
        s2 = _State(stage1.angles.copy(), stage1.quat.copy(), stage1.pos.copy(), stage1.left)
        target = fk.FitTarget(
            y, w, s2.left, self._coupling_prior(w), self._projection.ratio, *self._pose_terms
        )
        controls = fk.Controls(True, self.max_iter_constrained, 1e-5, False, self._stage1_box)
        it = fk.levenberg_marquardt(
            s2.angles,
            s2.quat,
            s2.pos,
            np.ones(1),
            target,
            self._model.arrays,
            self._projection,
            controls,
            np.zeros(1),
        )
        return s2, it

    def _coupling_prior(self, w: FloatArray) -> FloatArray:
        """(4,) the DIP ~ PIP prior's weight per finger: it speaks where the DIP and tip
        keypoints do not."""
        certainty = w[_DIP_OBSERVERS].min(axis=1)
        prior = self.coupling_prior * (1.0 - np.clip(certainty, 0.0, 1.0))
        return prior * self._coupled

    def _result(
        self,
        y: FloatArray,
        w: FloatArray,
        stage1: _State,
        stage2: _State,
        iters: int,
        left: bool,
        warm: bool,
    ) -> FitResult:
        kp = fk.world_keypoints(stage2.angles, stage2.quat, stage2.pos, left, self._model.arrays)
        used = w > 0
        residual = float(np.mean(np.linalg.norm(kp[used] - y[used], axis=1)))
        return self._result_of(stage1, stage2, iters, kp, residual, warm)

    def _result_of(
        self,
        stage1: _State,
        stage2: _State,
        iters: int,
        kp: FloatArray,
        residual: float,
        warm: bool,
    ) -> FitResult:
        hand_name = "left" if stage2.left else "right"
        a1 = np.zeros(NUM_DOFS)
        a1[: fk.NUM_FIT_ANGLES] = stage1.angles
        a2 = np.zeros(NUM_DOFS)
        a2[: fk.NUM_FIT_ANGLES] = stage2.angles
        # The kernel's arrays are finite by construction (the input was checked): the poses
        # skip the constructor's checks, which cost more than a warm fit's kernel call.
        return FitResult(
            pose=HandPose.trusted(
                a2[None],
                stage2.pos[None],
                _unit(stage2.quat)[None],
                hand_name,  # type: ignore[arg-type]
            ),
            residual_m=residual,
            corrections_deg=a2 - a1,
            hand_size=self._model.size,
            unconstrained_pose=HandPose.trusted(
                a1[None],
                stage1.pos[None],
                _unit(stage1.quat)[None],
                hand_name,  # type: ignore[arg-type]
            ),
            keypoints_m=kp,
            iterations=iters,
            warm=warm,
        )

    # ------------------------------------------------------------------ pieces
    def _check_input(
        self, keypoints_m: ArrayLike, confidence: ArrayLike | None
    ) -> tuple[FloatArray, FloatArray]:
        try:
            y = np.array(keypoints_m, dtype=np.float64)
        except (TypeError, ValueError):
            raise FitError(
                f"keypoints_m must be 21 x 3 numbers, got {type(keypoints_m).__name__}"
            ) from None
        if y.shape != (21, 3):
            raise FitError(f"keypoints_m must have shape (21, 3), got {y.shape}")
        if confidence is None:
            conf = np.ones(21)
        else:
            try:
                conf = np.array(confidence, dtype=np.float64)
            except (TypeError, ValueError):
                raise FitError("confidence must be 21 numbers in [0, 1]") from None
            if conf.shape != (21,):
                raise FitError(f"confidence must have shape (21,), got {conf.shape}")
            if not np.all((conf >= 0) & (conf <= 1)):  # (False for NaN too)
                raise FitError("confidence must be 21 numbers in [0, 1]")
        finite = np.isfinite(y).all(axis=1)
        bad = ~finite & (conf > 0)
        if bad.any():
            names = ", ".join(f"{i} ({KEYPOINT_NAMES[i]})" for i in np.flatnonzero(bad))
            raise FitError(
                f"keypoints_m has NaN/inf at keypoint(s) {names}; mark a missing keypoint with "
                "confidence 0"
            )
        w = np.where((conf >= self.min_confidence) & finite, conf, 0.0)
        palm = int(np.count_nonzero(w[_PALM_INDEX] > 0))
        if palm < 3:
            raise FitError(
                f"need at least 3 confident palm keypoints (wrist, thumb CMC, finger MCPs), "
                f"got {palm}"
            )
        return y, np.ascontiguousarray(w)

    def _palm_alignment(
        self, y: FloatArray, w: FloatArray, left: bool
    ) -> tuple[FloatArray, FloatArray]:
        """Root (quaternion wxyz, position) by weighted Kabsch on the palm's rigid points."""
        idx = list(PALM_KEYPOINTS)
        model = self._model.palm_local.copy()
        if left:
            model[:, 0] = -model[:, 0]
        obs = y[idx]
        wp = w[idx]
        total = float(np.sum(wp))
        mc = wp @ model / total
        oc = wp @ obs / total
        cov = ((model - mc) * wp[:, None]).T @ (obs - oc)
        u, _, vt = np.linalg.svd(cov)
        d = 1.0 if np.linalg.det(vt.T @ u.T) > 0 else -1.0
        R = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
        quat = np.empty(4)
        matrix_to_quat_into(np.ascontiguousarray(R), quat)
        return quat, oc - R @ mc


def _unit(quat: FloatArray) -> FloatArray:
    """``quat`` over its norm (what the pose constructor would store)."""
    return quat / math.sqrt(float(quat @ quat))


# Population prior for the size estimate (ANSUR II, hand_reference.yaml): hand length between
# the female (181.1, sd 10.1) and male (193.3, sd 9.9) means; breadth / length between the
# female (0.432) and male (0.457) ratios, with the within-sex breadth sd (3.8-4.4 mm) widened
# for the ratio's spread.
PRIOR_LENGTH_MM = (187.0, 11.5)
PRIOR_BREADTH_RATIO = 0.445
PRIOR_BREADTH_SD_MM = 4.5
# Variance of one frame's estimate per unit keypoint noise variance (both mm^2), measured on
# simulated frames (random feasible poses and sizes, 2 and 5 mm noise): length from the fitted
# scale 1.0, breadth from the palm distances 7.5.
_LENGTH_VAR_PER_NOISE = 1.0
_BREADTH_VAR_PER_NOISE = 7.5


def combine_size_samples(samples: list[tuple[float, float, float]]) -> HandSize:
    """The hand size from per-frame ``(length_mm, breadth_mm, noise_var_mm2)`` samples.

    The frames' mean is combined with the population prior, each weighted by its inverse
    variance (the frames' from their measured keypoint noise): noise-free keypoints give
    their own size exactly, noisy first frames lean on the prior until frames accumulate.
    """
    arr = np.array(samples)
    n = arr.shape[0]
    length, breadth, noise = (
        float(arr[:, 0].mean()),
        float(arr[:, 1].mean()),
        float(arr[:, 2].mean()),
    )
    var_length = _LENGTH_VAR_PER_NOISE * noise / n
    mu, sd = PRIOR_LENGTH_MM
    if var_length > 0:
        length = (length / var_length + mu / sd**2) / (1.0 / var_length + 1.0 / sd**2)
    var_breadth = _BREADTH_VAR_PER_NOISE * noise / n
    if var_breadth > 0:
        prior = PRIOR_BREADTH_RATIO * length
        sd_b = PRIOR_BREADTH_SD_MM
        breadth = (breadth / var_breadth + prior / sd_b**2) / (1.0 / var_breadth + 1.0 / sd_b**2)
    return HandSize(min(max(length, 100.0), 300.0), min(max(breadth, 40.0), 150.0))


def _palm_points_m(length_mm: float, breadth_mm: FloatArray) -> FloatArray:
    """(K, 6, 3) palm keypoints (wrist, thumb CMC, finger MCPs) for K candidate breadths.

    The same geometry as :class:`HandSkeleton`, vectorised over the breadth.
    """
    hl = length_mm / 1000.0
    hb = np.asarray(breadth_mm, dtype=np.float64) / 1000.0
    out = np.zeros((hb.shape[0], 6, 3))
    out[:, 1, 0] = CMC_LATERAL_HB["thumb"] * hb
    out[:, 1, 1] = CMC_DISTAL_HL * hl
    out[:, 1, 2] = THUMB_PALMAR_OFFSET_HB * hb
    for d, name in enumerate(("index", "middle", "ring", "pinky"), start=2):
        metacarpal = SEGMENT_RATIOS[name][0] * hl
        lateral = METACARPAL_LATERAL_HB[name] * hb
        out[:, d, 0] = CMC_LATERAL_HB[name] * hb + lateral
        out[:, d, 1] = CMC_DISTAL_HL * hl + np.sqrt(np.maximum(metacarpal**2 - lateral**2, 0.0))
    return out


_BREADTH_GRID_MM = np.linspace(40.0, 150.0, 441)
_PALM_PAIRS = np.array([(i, j) for i in range(6) for j in range(i + 1, 6)])


def estimate_hand_size(keypoints_m: FloatArray, weights: FloatArray) -> HandSize | None:
    """Hand length and breadth from one frame's bone lengths (None if too few bones seen).

    See :func:`size_sample`; a stream combines frames with :func:`combine_size_samples`.
    """
    sample = size_sample(keypoints_m, weights)
    if sample is None:
        return None
    return HandSize(min(max(sample[0], 100.0), 300.0), min(max(sample[1], 40.0), 150.0))


def size_sample(keypoints_m: FloatArray, weights: FloatArray) -> tuple[float, float, float] | None:
    """One frame's ``(length_mm, breadth_mm, noise_var_mm2)``, None if too few bones are seen.

    The 15 digit segments scale with hand length alone (Buchholz et al. 1992 ratios). Keypoint
    noise lengthens every distance on average (``E|b + n|^2 = |b|^2 + 6 var`` for independent
    per-axis noise of variance ``var`` at both ends), so the squared segment lengths are
    regressed on the reference skeleton's, ``|b|^2 = s^2 |b_ref|^2 + c``: the slope gives the
    length, the intercept the noise. The breadth is then the best fit (0.25 mm grid) of the
    15 pairwise distances between the palm's rigid points, less the same noise term. Exact on
    noise-free keypoints. Raises :class:`FitError` when the bones are not a hand in metres.
    """
    ref = HAND_SIZE_PRESETS[DEFAULT_HAND_SIZE]
    ref_bones = _reference_bones_m()
    seen = (weights[1:] > 0) & (weights[_PARENTS] > 0)
    squared = np.sum((keypoints_m[1:] - keypoints_m[_PARENTS]) ** 2, axis=1)
    seg = _SEGMENT_BONES[seen[_SEGMENT_BONES]]
    if len(seg) < 4:
        return None
    ref_sq = ref_bones[seg] ** 2
    plain_scale = math.sqrt(float(squared[seg] @ ref_sq / (ref_sq @ ref_sq)))
    if not 0.3 <= plain_scale <= 3.0:
        raise FitError(
            f"the bone lengths imply a hand length of {ref.length_mm * plain_scale:.0f} mm; "
            "keypoints_m must be a human hand in metres"
        )
    design = np.stack([ref_sq, np.ones(len(seg))], axis=1)
    (slope, noise), *_ = np.linalg.lstsq(design, squared[seg], rcond=None)
    if slope <= 0 or noise < 0:
        slope, noise = plain_scale**2, 0.0
    length_mm = ref.length_mm * math.sqrt(float(slope))
    breadth_mm = ref.breadth_mm * length_mm / ref.length_mm
    palm = np.array(PALM_KEYPOINTS)
    palm_seen = weights[palm] > 0
    pairs = _PALM_PAIRS[palm_seen[_PALM_PAIRS[:, 0]] & palm_seen[_PALM_PAIRS[:, 1]]]
    if len(pairs) >= 3:
        obs = keypoints_m[palm]
        obs_sq = np.sum((obs[pairs[:, 0]] - obs[pairs[:, 1]]) ** 2, axis=1) - noise
        model = _palm_points_m(min(max(length_mm, 100.0), 300.0), _BREADTH_GRID_MM)
        model_sq = np.sum((model[:, pairs[:, 0]] - model[:, pairs[:, 1]]) ** 2, axis=2)
        err = np.sum((model_sq - obs_sq) ** 2, axis=1)
        breadth_mm = float(_BREADTH_GRID_MM[int(np.argmin(err))])
    return float(length_mm), breadth_mm, float(noise) / 6.0 * 1e6


@lru_cache(maxsize=1)
def _reference_bones_m() -> FloatArray:
    bones: FloatArray = HandSkeleton.from_size(DEFAULT_HAND_SIZE).bone_lengths_m()
    bones.setflags(write=False)
    return bones
