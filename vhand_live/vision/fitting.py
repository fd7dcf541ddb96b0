"""One observation -> one placed, constrained pose: the single home of the vision fit.

Every place that turns keypoints into a pose in the twin's world goes through this module: the
daemon's pipeline (:class:`ObservationFitter`), the vision bridge's overlay, the closed-loop
evaluation and the output-platform alignment (:func:`place_on_pixels`).

What an observation can carry, and how each is fitted (all with the constrained
:class:`~vhand_live.fitting.keypoints.KeypointFitter`: constraint projection and warm start as
for any keypoint fit; the daemon smooths the result afterwards):

- ``keypoints_m`` alone, or ``keypoints_m`` flagged ``triangulated`` (already in the rig's
  world frame): a 3-D fit, published where the keypoints are.
- ``keypoints_px`` with a camera (one view): a fit to the image keypoints, the reprojection
  error, by *ray lifting*: each round places every keypoint on its camera ray at a distance taken
  from the current fit (and, when the observation has ``keypoints_m``, blended with MediaPipe's
  world landmarks as a depth prior, :data:`PRIOR_WEIGHT`), then refits; keypoints that the
  fitted hand hides from the camera weigh :data:`ONE_VIEW_OCCLUDED_WEIGHT`, and the learned pose
  prior (:mod:`vhand_live.fitting.pose_prior`, :data:`ONE_VIEW_POSE_PRIOR_MM`) pulls the angles
  towards the poses hands make. The distance along the ray is exactly what one view cannot see;
  the lateral position comes from the pixels only.
- ``views`` (several cameras of a rig): confidence-weighted DLT triangulation with outlier views
  dropped (:mod:`vhand_live.vision.fusion`), a 3-D fit to the triangulated points, then ray
  lifting against all views at once: each keypoint's target is the weighted mean of the feet of
  the current model keypoint on its rays, weighted by ``confidence * (f / distance)^2``. The
  second round is robust (:func:`robust_weights`, iteratively reweighted least squares; in a
  stream, a frame of the same cameras that the last fit explains starts from that fit, robust
  at once, without a triangulation): every view is compared with the fitted model's
  reprojection, a view the model does not explain is dropped (and the rest re-triangulated, so
  that the dropped view's pull does not linger in the warm start), and each keypoint-view weighs
  the Cauchy weight of its pixel residual, less where the fitted hand hides that keypoint from
  that camera (:func:`~vhand_live.vision.fusion.occluded`): MediaPipe's guesses for hidden
  keypoints tend to agree across views, so the votes alone keep them.

The detector's landmarks are not the model's joint centres (MediaPipe's thumb CMC sits ~20 mm
from the joint): every round compares the views with the fitted hand's *landmarks*, its
keypoints plus the per-landmark offsets of :mod:`vhand_live.vision.landmarks` turned with the
bones (:meth:`ObservationFitter.offsets_m`), and fits the keypoints to the lifted targets minus
those offsets.

Why ray lifting minimises the pixel error: the fitter minimises ``sum_k W_k |X_k - T_k|^2``;
with ``T_k = sum_v w_vk F_vk / W_k`` (``F_vk`` the foot of ``X_k`` on view ``v``'s ray) its
gradient equals that of ``sum_vk w_vk dist(X_k, ray_vk)^2``, so a fixed point of the rounds is a
stationary point of the point-to-ray error; ``dist * f / distance`` is the pixel error to first
order, hence the ``(f / distance)^2`` weights.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Final

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from vhand_live.constraints.engine import ConstraintEngine
from vhand_live.errors import FitError
from vhand_live.fitting.keypoints import FitResult, KeypointFitter
from vhand_live.fitting.pose_prior import NO_PRIOR_TERMS, PosePrior, shipped_pose_prior
from vhand_live.kernel_cache import guard_kernel_cache
from vhand_live.model.kinematics import kinematics_for
from vhand_live.model.pose import Hand, HandPose
from vhand_live.model.skeleton import HandSize
from vhand_live.vision.fusion import (
    MIN_VIEW_KEYPOINTS,
    OUTLIER_MIN_PX,
    dlt_points,
    occluded,
    outlier_threshold_px,
    triangulate,
)
from vhand_live.vision.landmarks import LandmarkModel, mediapipe_landmarks
from vhand_live.vision.placement import (
    place_hand,
    placed_pose,
    project,
    root_keypoints,
    transform_points,
)
from vhand_live.wire import CameraModel, Observation, ObservationView

guard_kernel_cache()  # before any kernel of this module loads from numba's cache

FloatArray = NDArray[np.float64]

# Weight of MediaPipe's world landmarks in the distance of a keypoint along its ray (one view),
# against the current fit's: the closed loop's figures (README, Vision) were best at 0.6-1.0
# (one-view angle RMS median 14.6 deg from camera 0 at 0.6, 16.6 at 0.3).
PRIOR_WEIGHT: Final = 0.6
# Ray-lifting rounds per frame (each one warm-started constrained fit; a fit costs ~0.3 ms).
# The detector's landmarks turn with the bones (vision.landmarks), and each round takes their
# offsets from the previous fit, so the rounds converge more slowly than without offsets: six
# rounds, of which the first ROBUST_ROUNDS after the first reweigh the views (the costly part),
# the rest only lift again. Chosen on held-out training renders (scripts/fit_landmark_model.py's
# poses, half of the gestures kept out of the model's fit), not on the closed loop's gestures.
ONE_VIEW_ROUNDS: Final = 6
MULTI_VIEW_ROUNDS: Final = 3
ROBUST_ROUNDS: Final = 1
# Each multi-view round subtracts the landmark offsets extrapolated by this much of their last
# change (a secant step): with exact landmarks it roughly halves the rounds to converge.
OFFSET_EXTRAPOLATION: Final = 1.0
# Robust multi-view rounds (:func:`robust_weights`). A keypoint-view's weight falls as the
# Cauchy (Lorentzian) IRLS weight 1 / (1 + (e / c)^2) of its pixel residual e against the fitted
# model, c = CAUCHY_FRACTION x the view's outlier threshold (fusion.outlier_threshold_px): about
# MediaPipe's own error on visible keypoints (median 8 px on the closed loop's 640x480 renders,
# hand ~150 px). A keypoint the fitted hand hides from that camera weighs OCCLUDED_WEIGHT.
CAUCHY_FRACTION: Final = 0.35
OCCLUDED_WEIGHT: Final = 0.1
# One view has no other camera to say where a hidden keypoint is: it keeps more weight.
ONE_VIEW_OCCLUDED_WEIGHT: Final = 0.3
# The fingertips weigh as every keypoint in one view: the held-out training renders preferred
# 0.25-0.5 (with prior 0.2-0.4 and hidden keypoints at full weight, one-view angle RMS median
# 19.75 -> 18.9 deg), the closed loop did not (camera 0: 12.4 -> 12.5-12.8 deg; README).
ONE_VIEW_TIP_WEIGHT: Final = 1.0
# The learned pose prior's weight (fitting.pose_prior: one standard deviation of the prior costs
# as much as a keypoint missed by this many mm). One view: chosen on held-out training renders
# (scripts/held_out_fusion.py one, a prior made without the measured poses: 19.55 -> 16.87 deg
# median; 1 mm 17.48, 5 mm 17.27, 10 mm 18.13), then the closed loop measured once: camera 0
# 12.4 -> 10.6 deg (README). Several views: off; there it narrows the spread between three- and
# four-view fits but takes them away from the truth (held_out_fusion.py wrong: 9.5 -> 12.9 deg).
ONE_VIEW_POSE_PRIOR_MM: Final = 2.5
MULTI_VIEW_POSE_PRIOR_MM: Final = 0.0
# Fingertips weigh half in the multi-view fit: at the end of the chain MediaPipe's tips are
# guessed as often as seen, and with less weight on them the constrained fit's DIP ~ 2/3 PIP
# coupling prior (fitting/keypoints.py) speaks for the distal joints. Measured on the closed
# loop's MediaPipe detections, also on camera subsets not used to choose it: angle RMS median
# 8.7 -> 8.3 deg (cameras 1,4,7), 9.4 -> 8.1 (1,2,5,7), 10.9 -> 8.8 (0,4,8), 10.1 both (2,5,8).
TIP_WEIGHT: Final = 0.5
MULTI_VIEW_KEYPOINT_WEIGHTS: Final = np.where(
    np.isin(np.arange(21), (4, 8, 12, 16, 20)), TIP_WEIGHT, 1.0
)
# A view whose residual (this percentile over its keypoints: another hand in the same place
# agrees about the palm, so the median can hide it) is beyond its outlier threshold, or this many
# times the median of all views' (and OUTLIER_MIN_PX), is not this hand.
VIEW_PERCENTILE: Final = 75.0
VIEW_OUTLIER_RATIO: Final = 2.5
# The keypoint fitter's own confidence threshold (fitting/keypoints.py), applied to the raw
# confidences here because the fitted weights are rescaled by distance.
MIN_CONFIDENCE: Final = 0.2


@dataclass(frozen=True)
class Placement:
    """A fitted pose placed where a camera saw the hand.

    Attributes
    ----------
    pose : the fitted angles with root ``world_from_camera @ camera_from_root``.
    camera_from_root : (4, 4) the hand's root frame in the OpenCV camera frame.
    world_from_camera : (4, 4) the camera in the world.
    reprojection_error_px : RMS pixel distance of the placed model from the image keypoints.
    model_keypoints_m : (21, 3) the model keypoints that were placed, in the root frame.
    K : (3, 3) the intrinsics of the image the hand was placed on.
    """

    pose: HandPose
    camera_from_root: FloatArray
    world_from_camera: FloatArray
    reprojection_error_px: float
    model_keypoints_m: FloatArray
    K: FloatArray

    @property
    def keypoints_world_m(self) -> FloatArray:
        """(21, 3) the placed model keypoints in the world."""
        return transform_points(
            self.world_from_camera @ self.camera_from_root, self.model_keypoints_m
        )

    @property
    def keypoints_px(self) -> FloatArray:
        """(21, 2) the placed model keypoints projected by ``K`` (drawn over the image)."""
        return project(self.K, self.camera_from_root, self.model_keypoints_m)


def place_on_pixels(
    pose: HandPose,
    keypoints_px: ArrayLike,
    K: ArrayLike,
    *,
    model_keypoints_m: FloatArray | None = None,
    size: str | HandSize | None = None,
    confidence: ArrayLike | None = None,
    world_from_camera: FloatArray | None = None,
) -> Placement:
    """Root keypoints -> PnP -> placed pose: the fitted hand put where the camera saw it.

    Parameters
    ----------
    pose : the fitted pose (only ``pose[0]``'s angles are used unless ``model_keypoints_m``).
    keypoints_px : (21, 2) undistorted image keypoints.
    K : (3, 3) intrinsics of that image.
    model_keypoints_m : (21, 3) the model in its root frame; default forward kinematics of
        ``pose`` at ``size``.
    world_from_camera : (4, 4) the camera in the world; default identity (camera frame).

    Raises
    ------
    FitError
        PnP failed (too few keypoints, hand behind the camera).
    """
    model = root_keypoints(pose, size) if model_keypoints_m is None else model_keypoints_m
    Km = np.asarray(K, dtype=np.float64)
    camera_from_root, err = place_hand(model, keypoints_px, Km, confidence=confidence)
    wfc = np.eye(4) if world_from_camera is None else np.asarray(world_from_camera, dtype=float)
    return Placement(
        pose=placed_pose(pose, camera_from_root, wfc),
        camera_from_root=camera_from_root,
        world_from_camera=wfc,
        reprojection_error_px=err,
        model_keypoints_m=np.asarray(model, dtype=np.float64),
        K=Km,
    )


@dataclass(frozen=True)
class CameraView:
    """One view of the hand as the fit uses it: rays in the world.

    Attributes
    ----------
    keypoints_px : (21, 2) undistorted pixels.
    K : (3, 3) intrinsics.
    world_from_camera : (4, 4) the camera's pose in the fit's world.
    confidence : (21,) weights in [0, 1] (0 = not seen).
    """

    keypoints_px: FloatArray
    K: FloatArray
    world_from_camera: FloatArray
    confidence: FloatArray

    @property
    def centre_m(self) -> FloatArray:
        return self.world_from_camera[:3, 3]

    def rays(self) -> FloatArray:
        """(21, 3) unit ray directions in the world (computed once per view)."""
        return self._rays

    @cached_property
    def _rays(self) -> FloatArray:
        d = self.normalised_px_m @ self.world_from_camera[:3, :3].T
        return np.asarray(d / np.linalg.norm(d, axis=1, keepdims=True), dtype=np.float64)

    @cached_property
    def normalised_px_m(self) -> FloatArray:
        """(21, 3) the keypoints with ``K^-1`` applied (z = 1 in the camera frame)."""
        px = np.column_stack([self.keypoints_px, np.ones(len(self.keypoints_px))])
        return np.asarray(px @ _inverse(self.K).T, dtype=np.float64)

    @cached_property
    def camera_from_world(self) -> FloatArray:
        """(4, 4) the inverse of ``world_from_camera``."""
        return _inverse(self.world_from_camera)

    @cached_property
    def outlier_threshold_px(self) -> float:
        """The reprojection error beyond which a keypoint is not this view's hand."""
        return outlier_threshold_px(self.keypoints_px, self.confidence)

    @property
    def focal_px(self) -> float:
        return float(self.K[0, 0] + self.K[1, 1]) / 2.0

    def reweighted(self, confidence: FloatArray) -> CameraView:
        """This view with other confidences; the rays and camera inverse are not recomputed
        (nor the outlier threshold, when the same keypoints stay seen)."""
        view = CameraView(self.keypoints_px, self.K, self.world_from_camera, confidence)
        cached: tuple[str, ...] = ("_rays", "normalised_px_m", "camera_from_world")
        if np.array_equal(confidence > 0, self.confidence > 0):
            cached += ("outlier_threshold_px",)
        for name in cached:
            if name in self.__dict__:
                view.__dict__[name] = self.__dict__[name]
        return view


# The inverses of the cameras' matrices by their bytes: a stream's every frame brings new
# arrays of the same few cameras. (Per thread, like the stacks below; bounded.)
_INVERSES = threading.local()
_MAX_INVERSES: Final = 64


def _inverse(matrix: FloatArray) -> FloatArray:
    """``np.linalg.inv(matrix)`` (float64, read-only), remembered for the same matrix."""
    m = np.ascontiguousarray(matrix, dtype=np.float64)
    key = (m.shape, m.tobytes())
    known: dict[tuple[tuple[int, ...], bytes], FloatArray] = _INVERSES.__dict__.setdefault(
        "inverses", {}
    )
    found = known.get(key)
    if found is not None:
        return found
    if len(known) >= _MAX_INVERSES:
        known.clear()
    inv: FloatArray = np.asarray(np.linalg.inv(m), dtype=np.float64)
    inv.setflags(write=False)
    known[key] = inv
    return inv


def camera_view(
    keypoints_px: FloatArray,
    camera: CameraModel,
    confidence: FloatArray | None,
    world_from_camera: FloatArray,
) -> CameraView:
    """A :class:`CameraView` of wire data; unconfident or non-finite keypoints get weight 0."""
    conf = np.ones(len(keypoints_px)) if confidence is None else np.asarray(confidence, float)
    conf = np.where((conf >= MIN_CONFIDENCE) & np.all(np.isfinite(keypoints_px), axis=1), conf, 0.0)
    return CameraView(
        np.where(np.isfinite(keypoints_px), keypoints_px, 0.0),
        np.asarray(camera.K, dtype=np.float64),
        np.asarray(world_from_camera, dtype=np.float64),
        conf,
    )


@dataclass(frozen=True)
class FittedObservation:
    """The outcome of :meth:`ObservationFitter.fit`.

    Attributes
    ----------
    pose : the constrained pose, placed in the world when ``placed``.
    fit : the keypoint fitter's last result (its ``changed()`` are the corrections).
    hand_size : the hand size of ``pose`` (for its keypoints).
    placed : the pose is in the world frame of the cameras (else in the keypoints' own frame).
    reprojection_error_px : RMS pixel error over the views and keypoints used, NaN without pixels.
    views_used : indices of the views the fusion kept (empty for one view or none).
    note : why the pose is not placed although pixels came with it (else empty).
    """

    pose: HandPose
    fit: FitResult
    hand_size: HandSize
    placed: bool
    reprojection_error_px: float = float("nan")
    views_used: tuple[int, ...] = ()
    note: str = ""

    def changed(self) -> dict[str, float]:
        return self.fit.changed()


class ObservationFitter:
    """Fits decoded observations frame after frame (one hand; warm-started).

    Parameters
    ----------
    engine : the constraints the fits obey (default: the streaming engine).
    size : a fixed hand size, or None to estimate it from the bones.
    prior_weight : weight of MediaPipe's world landmarks in a one-view keypoint's depth.
    one_view_tip_weight : the fingertips' weight in a one-view fit (1: as every keypoint;
        fewer than 1 leaves the distal joints more to the DIP ~ PIP coupling prior, as
        :data:`TIP_WEIGHT` does for several views; README, Vision, for what it measured).
    landmarks : where the detector's pixel keypoints sit on the model
        (:mod:`vhand_live.vision.landmarks`); default the shipped MediaPipe Hands model,
        ``LandmarkModel.zero()`` for keypoints at the model's joint centres.
    one_view_pose_prior_mm, multi_view_pose_prior_mm : the learned pose prior's weight in the
        one-view and the multi-view fits (:mod:`vhand_live.fitting.pose_prior`: one standard
        deviation costs as much as a keypoint missed by this many mm; 0 is off; defaults
        :data:`ONE_VIEW_POSE_PRIOR_MM`, :data:`MULTI_VIEW_POSE_PRIOR_MM`).
    pose_prior : that prior (default the shipped one).
    """

    def __init__(
        self,
        engine: ConstraintEngine | None = None,
        size: str | HandSize | None = None,
        *,
        prior_weight: float = PRIOR_WEIGHT,
        one_view_rounds: int = ONE_VIEW_ROUNDS,
        multi_view_rounds: int = MULTI_VIEW_ROUNDS,
        robust_rounds: int = ROBUST_ROUNDS,
        one_view_occluded_weight: float = ONE_VIEW_OCCLUDED_WEIGHT,
        one_view_tip_weight: float = ONE_VIEW_TIP_WEIGHT,
        landmarks: LandmarkModel | None = None,
        one_view_pose_prior_mm: float = ONE_VIEW_POSE_PRIOR_MM,
        multi_view_pose_prior_mm: float = MULTI_VIEW_POSE_PRIOR_MM,
        pose_prior: PosePrior | None = None,
    ) -> None:
        # Two fitters with their own warm starts: MediaPipe's world landmarks live in a frame
        # of their own, the lifted and triangulated keypoints in the cameras' world.
        self.landmarks = KeypointFitter(engine, size)
        self._engine = engine
        self._size = size
        # (fewer constrained iterations: each frame refits the same hand several times)
        self.world = self._world_fitter(size)
        # The pixel fits refit a frame several times from targets that are first the raw
        # landmarks (offset from the joints) and then closer and closer to the joints: only a
        # frame's final targets say how long the bones are, so a hand size to estimate is
        # estimated by a fitter of its own from those, and the rounds use a fixed size (the
        # default until the estimate settles; warm start lost once then).
        self._sizer = None if size is not None else self._world_fitter(None)
        self.prior_weight = float(prior_weight)
        self.one_view_rounds = int(one_view_rounds)
        self.multi_view_rounds = int(multi_view_rounds)
        self.robust_rounds = int(robust_rounds)
        self.one_view_occluded_weight = float(one_view_occluded_weight)
        self._one_view_weights = np.where(
            np.isin(np.arange(21), (4, 8, 12, 16, 20)), float(one_view_tip_weight), 1.0
        )
        self.landmark_model = mediapipe_landmarks() if landmarks is None else landmarks
        prior = pose_prior
        if prior is None and (one_view_pose_prior_mm or multi_view_pose_prior_mm):
            prior = shipped_pose_prior()
        self._one_prior = NO_PRIOR_TERMS if prior is None else prior.terms(one_view_pose_prior_mm)
        self._multi_prior = (
            NO_PRIOR_TERMS if prior is None else prior.terms(multi_view_pose_prior_mm)
        )
        # the last multi-view fit and its cameras' centres: the next frame of the same cameras
        # may start from it (fit_views)
        self._last_views_fit: FitResult | None = None
        self._last_cameras: FloatArray | None = None
        # the landmark offsets of the last fit asked about (offsets_m)
        self._offsets_of: FitResult | None = None
        self._offsets: FloatArray = np.zeros((21, 3))

    def _world_fitter(self, size: str | HandSize | None) -> KeypointFitter:
        return KeypointFitter(
            self._engine, size, min_confidence=1e-3, max_iter_warm=6, max_iter_constrained=10
        )

    def reset(self) -> None:
        """Forget the warm starts and the size estimates (a new source)."""
        self._last_views_fit = None
        self._offsets_of = None
        self.landmarks.reset()
        if self._sizer is not None:
            self._sizer.reset()
            self.world = self._world_fitter(None)
        self.world.reset()

    def _learn_size(self, targets: FloatArray, confidence: FloatArray, hand: Hand) -> None:
        """Feed a frame's final targets to the size estimate; once it settles, fit with it."""
        if self._sizer is None or self._sizer.size_settled:
            return
        try:
            self._sizer.fit(targets, confidence=confidence, hand=hand)
        except FitError:
            return
        if self._sizer.size_settled:
            self.world = self._world_fitter(self._sizer.hand_size)

    def warm_up(self, hand: Hand = "right") -> None:
        """Compile the kernels on the rest pose, then forget that warm start."""
        rest = HandPose.rest(hand=hand)
        kp = kinematics_for().keypoints(rest)[0]
        self.landmarks.fit(kp, hand=hand)
        self.offsets_m(self.world.fit(kp, hand=hand))  # (the landmark offsets' kernel too)
        self.reset()

    # ------------------------------------------------------------------ entry point
    def fit(
        self,
        obs: Observation,
        hand: Hand,
        *,
        world_from_camera: FloatArray | None = None,
        guess: HandPose | None = None,
    ) -> FittedObservation:
        """Fit one observation with keypoints (see the module docstring for each kind).

        ``world_from_camera`` is the single view's camera in the world (the aligned camera 0,
        or the observation's own pose); ``guess`` (placed in the world) seeds the depth of
        pixel keypoints that come without world landmarks (default: the rest pose in front of
        the camera). Raises :class:`FitError` when the keypoints cannot be fitted.
        """
        if obs.views:
            return self.fit_views(
                [
                    camera_view(v.keypoints_px, v.camera, v.confidence, _view_pose(v))
                    for v in obs.views
                ],
                hand,
            )
        if obs.keypoints_px is not None and obs.camera is not None and not obs.triangulated:
            wfc = np.eye(4) if world_from_camera is None else world_from_camera
            view = camera_view(obs.keypoints_px, obs.camera, obs.confidence, wfc)
            try:
                return self.fit_one_view(view, hand, landmarks_m=obs.keypoints_m, guess=guess)
            except FitError as exc:
                if obs.keypoints_m is None:
                    raise
                note = f"hand not placed from keypoints_px: {exc}"
        else:
            note = ""
        if obs.keypoints_m is None:
            raise FitError("a keypoint observation needs keypoints_m, keypoints_px or views")
        fitter = self.world if obs.triangulated else self.landmarks
        fr = fitter.fit(obs.keypoints_m, confidence=obs.confidence, hand=hand)
        return FittedObservation(fr.pose, fr, fr.hand_size, placed=obs.triangulated, note=note)

    # ------------------------------------------------------------------ one view
    def fit_one_view(
        self,
        view: CameraView,
        hand: Hand,
        *,
        landmarks_m: FloatArray | None = None,
        guess: HandPose | None = None,
    ) -> FittedObservation:
        """Fit the image keypoints of one camera (reprojection), landmarks as a weak prior."""
        rays = view.rays()
        centre = view.centre_m
        prior_s: FloatArray | None = None
        if landmarks_m is not None:
            # MediaPipe's landmarks, rigidly placed on the pixels: their distances along the
            # rays are the prior (and the first guess)
            placed = self._pnp(landmarks_m, view)
            prior_s = np.einsum("kj,kj->k", placed - centre, rays)
            start_s = prior_s
        else:
            start = guess if guess is not None else HandPose.rest(hand=hand)
            model = root_keypoints(start)
            placed = self._pnp(model, view)
            start_s = np.einsum("kj,kj->k", placed - centre, rays)
        targets = centre + rays * np.maximum(start_s, 1e-3)[:, None]
        seen = view.confidence * self._one_view_weights
        fr = self.world.fit(targets, confidence=seen, hand=hand, pose_prior=self._one_prior)
        for _ in range(self.one_view_rounds - 1):
            offsets = self.offsets_m(fr)
            s = np.einsum("kj,kj->k", fr.keypoints_m + offsets - centre, rays)
            if prior_s is not None:
                s = (1.0 - self.prior_weight) * s + self.prior_weight * prior_s
            targets = centre + rays * np.maximum(s, 1e-3)[:, None] - offsets
            # what the fitted hand hides from the camera, MediaPipe guessed: it weighs less
            hidden = occluded(fr.keypoints_m, centre, fr.hand_size.breadth_mm / 1000.0)
            conf = seen * np.where(hidden, self.one_view_occluded_weight, 1.0)
            fr = self.world.fit(targets, confidence=conf, hand=hand, pose_prior=self._one_prior)
        # (no size from one view: the bones along its rays are MediaPipe's guess)
        err = reprojection_rms_px([view], fr.keypoints_m + self.offsets_m(fr))
        return FittedObservation(fr.pose, fr, fr.hand_size, placed=True, reprojection_error_px=err)

    def offsets_m(self, fr: FitResult) -> FloatArray:
        """(21, 3) where the detector's landmarks of the fitted hand are, from its keypoints
        (read-only: the last fit's are kept, a frame asks for them again)."""
        if self._offsets_of is fr:
            return self._offsets
        frames = kinematics_for(fr.hand_size).frames(fr.pose)
        offsets = self.landmark_model.offsets_m(frames, fr.hand_size, fr.pose.hand == "left")[0]
        offsets.setflags(write=False)
        self._offsets_of, self._offsets = fr, offsets
        return offsets

    def _pnp(self, model_m: FloatArray, view: CameraView) -> FloatArray:
        """(21, 3) ``model_m`` (any rigid frame) placed on the view's pixels, in the world."""
        camera_from_model, _ = place_hand(
            model_m, view.keypoints_px, view.K, confidence=view.confidence
        )
        return transform_points(view.world_from_camera @ camera_from_model, model_m)

    # ------------------------------------------------------------------ several views
    def fit_views(self, views: Sequence[CameraView], hand: Hand) -> FittedObservation:
        """Fuse several calibrated views: triangulate, drop outlier views, fit the pixels."""
        if len(views) == 1:
            return self.fit_one_view(views[0], hand)
        views = [v.reweighted(v.confidence * MULTI_VIEW_KEYPOINT_WEIGHTS) for v in views]
        last = self._last_views_fit
        cameras = np.stack([v.centre_m for v in views])
        last_cameras = self._last_cameras
        # the same cameras (np.allclose's test, without its generic machinery)
        same = (
            last_cameras is not None
            and last_cameras.shape == cameras.shape
            and bool(np.all(np.abs(last_cameras - cameras) <= 1e-6 + 1e-5 * np.abs(cameras)))
        )
        explained = None
        if last is not None and last.hand == hand and same:
            last_landmarks = last.keypoints_m + self.offsets_m(last)
            last_residual = _residuals_px(views, last_landmarks)
            explained = _explained(views, last_residual)
        if last is not None and explained is not None:
            # a video's next frame, of the same cameras, that the last fit already explains in
            # every view: no view to vote out, so the rounds start from the last fit instead
            # of a triangulation, weighed keypoint by keypoint against it as the votes of a
            # triangulation would be (that is the robust round already)
            fr = last
            used, weights = robust_weights(views, last_landmarks, last.hand_size, last_residual)
            robust = range(0)
        else:
            tri = triangulate(views)
            kept = [views[i] for i in tri.views_used]
            if len(kept) == 1:  # two views that disagree: the more confident one alone
                self._last_views_fit = None
                one = self.fit_one_view(kept[0], hand)
                return FittedObservation(
                    one.pose,
                    one.fit,
                    one.hand_size,
                    placed=True,
                    reprojection_error_px=one.reprojection_error_px,
                    views_used=tri.views_used,
                )
            fr = self.world.fit(
                tri.keypoints_m, confidence=tri.confidence, hand=hand, pose_prior=self._multi_prior
            )
            used = list(tri.views_used)
            weights = np.where(tri.inliers, 1.0, 0.0)
            robust = range(1, 1 + self.robust_rounds)
        previous: FloatArray | None = None
        for round_ in range(self.multi_view_rounds):
            offsets = self.offsets_m(fr)
            if round_ in robust:
                # every usable view is judged again against the fitted model: a view that the
                # model does not explain is dropped, the others weighed keypoint by keypoint
                before = used
                used, weights = robust_weights(views, fr.keypoints_m + offsets, fr.hand_size)
                if used != before:
                    # the views changed: start again from their own triangulation, not from
                    # a fit that the dropped view had pulled away
                    points, conf = weighted_triangulation([views[i] for i in used], weights)
                    fr = self.world.fit(
                        points - offsets, confidence=conf, hand=hand, pose_prior=self._multi_prior
                    )
                    offsets = self.offsets_m(fr)
            targets, w = ray_targets([views[i] for i in used], fr.keypoints_m + offsets, weights)
            ahead = offsets
            if previous is not None:
                ahead = offsets + OFFSET_EXTRAPOLATION * (offsets - previous)
            previous = offsets
            fr = self.world.fit(
                targets - ahead, confidence=w, hand=hand, pose_prior=self._multi_prior
            )
        self._learn_size(targets - ahead, w, hand)
        kept = [views[i] for i in used]
        err = reprojection_rms_px(kept, fr.keypoints_m + self.offsets_m(fr), weights > 0)
        self._last_views_fit, self._last_cameras = fr, cameras
        return FittedObservation(
            fr.pose,
            fr,
            fr.hand_size,
            placed=True,
            reprojection_error_px=err,
            views_used=tuple(used),
        )


def _explained(views: Sequence[CameraView], residual: FloatArray) -> list[int] | None:
    """The views, when every one that can be judged agrees with the landmarks of a fit, whose
    pixel residuals in the views are ``residual`` (V, 21) (as :func:`robust_weights` scores
    them: within the view's outlier threshold), else None."""
    usable = [
        i for i, v in enumerate(views) if np.count_nonzero(v.confidence) >= MIN_VIEW_KEYPOINTS
    ]
    if len(usable) < 2:
        return None
    for i in usable:
        v = views[i]
        if _percentile(residual[i, v.confidence > 0], VIEW_PERCENTILE) > v.outlier_threshold_px:
            return None
    return usable


def _residuals_px(views: Sequence[CameraView], points_m: FloatArray) -> FloatArray:
    """(V, 21) pixel distances of ``points_m`` projected into each view from its keypoints."""
    return np.asarray(np.sqrt(_squared_residuals_px(views, points_m)), dtype=np.float64)


def _squared_residuals_px(views: Sequence[CameraView], points_m: FloatArray) -> FloatArray:
    """(V, 21) squared pixel distances (see :func:`_residuals_px`)."""
    st = _stacked(views)
    out = np.empty(st.observed.shape[:2])
    _squared_residuals_kernel(st.cfw, st.K, st.observed, _as_points(points_m), out)
    return out


def _as_points(points_m: FloatArray) -> FloatArray:
    """(21, 3) points as the kernels take them (contiguous float64)."""
    return np.ascontiguousarray(points_m, dtype=np.float64)


@numba.njit(cache=True)
def _squared_residuals_kernel(
    cfw: FloatArray, K: FloatArray, observed: FloatArray, points: FloatArray, out: FloatArray
) -> None:  # pragma: no cover - compiled
    """``out`` (V, 21): squared pixel distance of ``points`` through each view's ``K [R|t]``
    (``cfw`` (V, 4, 4), ``K`` (V, 3, 3)) from its ``observed`` (V, 21, 2) pixels."""
    for v in range(cfw.shape[0]):
        for k in range(points.shape[0]):
            x, y, z = points[k, 0], points[k, 1], points[k, 2]
            c0 = cfw[v, 0, 0] * x + cfw[v, 0, 1] * y + cfw[v, 0, 2] * z + cfw[v, 0, 3]
            c1 = cfw[v, 1, 0] * x + cfw[v, 1, 1] * y + cfw[v, 1, 2] * z + cfw[v, 1, 3]
            c2 = cfw[v, 2, 0] * x + cfw[v, 2, 1] * y + cfw[v, 2, 2] * z + cfw[v, 2, 3]
            depth = K[v, 2, 0] * c0 + K[v, 2, 1] * c1 + K[v, 2, 2] * c2
            u = (K[v, 0, 0] * c0 + K[v, 0, 1] * c1 + K[v, 0, 2] * c2) / depth
            w = (K[v, 1, 0] * c0 + K[v, 1, 1] * c1 + K[v, 1, 2] * c2) / depth
            out[v, k] = (u - observed[v, k, 0]) ** 2 + (w - observed[v, k, 1]) ** 2


@dataclass(frozen=True)
class _Stacked:
    """The arrays of several views stacked (V, ...), for the vectorised helpers."""

    views: tuple[CameraView, ...]  # (held: the cache below is keyed by their ids)
    K: FloatArray
    cfw: FloatArray
    observed: FloatArray
    rays: FloatArray
    centres: FloatArray
    focal: FloatArray
    confidence: FloatArray


# per thread (the daemon's two hands fit in their own threads)
_RECENT_STACKS = threading.local()


def _stacked(views: Sequence[CameraView]) -> _Stacked:
    """The views' arrays stacked; a round asks several helpers about the same views, so the
    last few stacks are kept (by the views' identity: a reweighted view is another object)."""
    key = tuple(views)
    recent: list[_Stacked] = _RECENT_STACKS.__dict__.setdefault("stacks", [])
    for st in recent:
        if len(st.views) == len(key) and all(a is b for a, b in zip(st.views, key, strict=True)):
            return st
    st = _Stacked(
        key,
        np.stack([v.K for v in views]),
        np.stack([v.camera_from_world for v in views]),
        np.stack([v.keypoints_px for v in views]),
        np.stack([v.rays() for v in views]),
        np.stack([v.centre_m for v in views]),
        np.array([v.focal_px for v in views]),
        np.stack([v.confidence for v in views]),
    )
    recent.insert(0, st)
    del recent[4:]
    return st


def _percentile(values: FloatArray, q: float) -> float:
    """``np.percentile(values, q)`` (linear interpolation) without its generic machinery:
    called for every view of every round on 21 numbers."""
    ordered = sorted(values.tolist())  # (a Python sort: faster than np.sort on 21 numbers)
    position = q / 100.0 * (len(ordered) - 1)
    lo = int(position)
    hi = min(lo + 1, len(ordered) - 1)
    t = position - lo
    a, b = ordered[lo], ordered[hi]
    # numpy's lerp: from the nearer end
    return b - (b - a) * (1.0 - t) if t >= 0.5 else a + (b - a) * t


def ray_targets(
    views: Sequence[CameraView], points_m: FloatArray, inliers: NDArray[np.generic] | None = None
) -> tuple[FloatArray, FloatArray]:
    """(21, 3) targets and (21,) weights in [0, 1]: the pixel-weighted mean of the feet of
    ``points_m`` on each view's rays (``inliers`` (V, 21), boolean or weights in [0, 1],
    masks or weighs keypoint-views)."""
    st = _stacked(views)
    factor = (
        np.ones(st.confidence.shape)
        if inliers is None
        else np.ascontiguousarray(inliers, dtype=np.float64)
    )
    targets = np.empty((st.rays.shape[1], 3))
    weight = np.empty(st.rays.shape[1])
    _ray_targets_kernel(
        st.rays, st.centres, st.focal, st.confidence, factor, _as_points(points_m), targets, weight
    )
    return targets, weight


@numba.njit(cache=True)
def _ray_targets_kernel(
    rays: FloatArray,
    centres: FloatArray,
    focal: FloatArray,
    confidence: FloatArray,
    factor: FloatArray,
    points: FloatArray,
    targets: FloatArray,
    weight: FloatArray,
) -> None:  # pragma: no cover - compiled
    """:func:`ray_targets` over stacked views: ``rays`` (V, 21, 3), ``centres`` (V, 3),
    ``focal`` (V,), ``confidence`` and ``factor`` (V, 21) into ``targets`` (21, 3) and
    ``weight`` (21,) (scaled to a maximum of 1)."""
    top = 0.0
    for k in range(points.shape[0]):
        tx = ty = tz = 0.0
        total = 0.0
        for v in range(rays.shape[0]):
            cx, cy, cz = centres[v, 0], centres[v, 1], centres[v, 2]
            rx, ry, rz = rays[v, k, 0], rays[v, k, 1], rays[v, k, 2]
            s = (points[k, 0] - cx) * rx + (points[k, 1] - cy) * ry + (points[k, 2] - cz) * rz
            s = max(s, 1e-3)
            w = confidence[v, k] * (focal[v] / s) ** 2 * factor[v, k]
            tx += w * (cx + rx * s)
            ty += w * (cy + ry * s)
            tz += w * (cz + rz * s)
            total += w
        if total > 0:
            targets[k, 0], targets[k, 1], targets[k, 2] = tx / total, ty / total, tz / total
        else:
            targets[k, 0] = targets[k, 1] = targets[k, 2] = 0.0
        weight[k] = total
        top = max(top, total)
    if top > 0:
        for k in range(points.shape[0]):
            weight[k] /= top


def robust_weights(
    views: Sequence[CameraView],
    points_m: FloatArray,
    size: HandSize,
    residual: FloatArray | None = None,
) -> tuple[list[int], FloatArray]:
    """The views that the fitted hand explains and their keypoint weights in [0, 1].

    ``points_m`` (21, 3) are the fitted model's keypoints. Each usable view's pixel residuals
    against them give its score (their :data:`VIEW_PERCENTILE` th percentile); a view beyond its
    outlier threshold, or beyond :data:`VIEW_OUTLIER_RATIO` times the median score of the views,
    is dropped (another hand, or
    MediaPipe's mirror image of this one); the others' keypoints weigh the Cauchy IRLS weight
    of their residual, times :data:`OCCLUDED_WEIGHT` where the model hides them from that
    camera. At least the two best views stay. ``residual`` (V, 21): the views' pixel residuals
    against ``points_m`` when the caller has them already (:func:`_residuals_px`).
    """
    if residual is None:
        residual = _residuals_px(views, points_m)  # (V, 21) pixels
    usable = [
        i for i, v in enumerate(views) if np.count_nonzero(v.confidence) >= MIN_VIEW_KEYPOINTS
    ]
    scores = np.full(len(views), np.inf)
    for i in usable:
        scores[i] = _percentile(residual[i, views[i].confidence > 0], VIEW_PERCENTILE)
    thresholds = np.array([v.outlier_threshold_px for v in views])
    typical = max(_percentile(scores[usable], 50.0), OUTLIER_MIN_PX)  # (their median)
    keep = [
        i
        for i in usable
        if scores[i] <= thresholds[i] and scores[i] <= VIEW_OUTLIER_RATIO * typical
    ]
    if len(keep) < 2:
        keep = sorted(sorted(usable, key=lambda i: scores[i] / thresholds[i])[:2])
    scale = CAUCHY_FRACTION * thresholds[keep][:, None]
    hidden = occluded(
        points_m, np.stack([views[i].centre_m for i in keep]), size.breadth_mm / 1000.0
    )
    weights = np.where(hidden, OCCLUDED_WEIGHT, 1.0) / (1.0 + (residual[keep] / scale) ** 2)
    return keep, weights


def weighted_triangulation(
    views: Sequence[CameraView], weights: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(21, 3) DLT points of the views with (V, 21) keypoint weights, and (21,) confidences in
    [0, 1] (0 where fewer than two views weigh in; those points are NaN)."""
    conf = np.stack([v.confidence for v in views]) * weights
    points = dlt_points(
        np.stack([v.camera_from_world[:3] for v in views]),
        np.stack([v.normalised_px_m[:, :2] for v in views]),
        conf,
    )
    total = np.where(np.all(np.isfinite(points), axis=1), conf.sum(axis=0), 0.0)
    return points, total / max(float(total.max()), 1e-12)


def reprojection_rms_px(
    views: Sequence[CameraView], points_m: FloatArray, inliers: NDArray[np.bool_] | None = None
) -> float:
    """RMS pixel distance of ``points_m`` projected into the views from their keypoints."""
    if not views:
        return float("nan")
    use = np.stack([v.confidence > 0 for v in views])
    if inliers is not None:
        use &= inliers
    both = _squared_residuals_px(views, points_m)[use]
    return float(np.sqrt(np.mean(both))) if len(both) else float("nan")


def _view_pose(view: ObservationView) -> FloatArray:
    assert view.camera.world_from_camera is not None  # the decoder requires it for views
    return view.camera.world_from_camera
