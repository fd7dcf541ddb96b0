"""Several calibrated views of one hand -> 3-D keypoints: weighted DLT with outlier views dropped.

Triangulation is the linear (DLT) method of Hartley & Zisserman, *Multiple View Geometry*
(2nd ed., section 12.2), in normalised image coordinates (``K^-1`` applied first, which
conditions the system as their section 4.4 advises), with each view's two rows scaled by its
keypoint confidence.

A view whose keypoints belong to something else (MediaPipe found another hand, or the other
side of the same one) is dropped, not averaged in: with three or more views the pair of
views proposes the hand (DLT of the two), and the proposal that the most views agree with
(median reprojection error within :func:`outlier_threshold_px`) wins, as in RANSAC over views;
then the same vote runs per keypoint among the agreeing views (a view can agree about the palm
and not about a finger that MediaPipe guessed), and each keypoint is triangulated from the views
that agree about it. When no two views agree (two views that disagree) the disagreement cannot be
attributed: the most confident view is kept alone and the hand is fitted as seen by one.

:func:`occluded` tells which keypoints a hand (the fitted model's keypoints) hides from a
camera: the fit (:func:`vhand_live.vision.fitting.robust_weights`) weighs those down, since
MediaPipe reports hidden keypoints as guesses that several views tend to share.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from itertools import combinations
from typing import TYPE_CHECKING, Final

import numba
import numpy as np
from numpy.typing import NDArray

from vhand_live.errors import FitError
from vhand_live.kernel_cache import guard_kernel_cache
from vhand_live.model.dofs import KEYPOINT_PARENTS
from vhand_live.model.pose import Hand

guard_kernel_cache()  # before any kernel of this module loads from numba's cache

if TYPE_CHECKING:
    from vhand_live.vision.fitting import CameraView

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# A keypoint-view is an outlier beyond this share of the hand's size in that image (its
# keypoints' bounding box, larger side), and never below OUTLIER_MIN_PX: MediaPipe's own 2-D
# error on our renders is 2-5 % of that size (README, closed-loop table).
OUTLIER_FRACTION: Final = 0.15
OUTLIER_MIN_PX: Final = 6.0
# a view must see this many keypoints to take part
MIN_VIEW_KEYPOINTS: Final = 6


@dataclass(frozen=True)
class Triangulation:
    """Fused keypoints of one hand.

    Attributes
    ----------
    keypoints_m : (21, 3) triangulated keypoints in the rig's world frame (NaN where fewer than
        two inlier views saw a keypoint; its confidence is then 0).
    confidence : (21,) mean confidence of the inlier views.
    views_used : indices (into the input) of the views kept.
    inliers : (len(views_used), 21) True where a kept view's keypoint agrees.
    view_error_px : (len(views),) median reprojection error of each input view against the
        final points (NaN for a view that saw too little).
    """

    keypoints_m: FloatArray
    confidence: FloatArray
    views_used: tuple[int, ...]
    inliers: BoolArray
    view_error_px: FloatArray


def outlier_threshold_px(keypoints_px: FloatArray, confidence: FloatArray) -> float:
    """The reprojection error beyond which a keypoint of this view is not the same hand."""
    seen = keypoints_px[confidence > 0]
    if len(seen) < 2:
        return OUTLIER_MIN_PX
    extent = float(np.max(seen.max(axis=0) - seen.min(axis=0)))
    return max(OUTLIER_MIN_PX, OUTLIER_FRACTION * extent)


def dlt_points(projections: FloatArray, normalised: FloatArray, weights: FloatArray) -> FloatArray:
    """(K, 3) points from V views: the weighted DLT solution per keypoint.

    Parameters
    ----------
    projections : (V, 3, 4) ``[R | t]`` camera_from_world of each view.
    normalised : (V, K, 2) keypoints in normalised image coordinates (``K^-1`` applied).
    weights : (V, K) row weights (0 leaves a view out of that keypoint).

    Keypoints with fewer than two weighted views come out NaN.
    """
    x, y = normalised[..., 0], normalised[..., 1]  # (V, K)
    P1, P2, P3 = projections[:, 0], projections[:, 1], projections[:, 2]  # (V, 4)
    rows_u = weights[..., None] * (x[..., None] * P3[:, None] - P1[:, None])  # (V, K, 4)
    rows_v = weights[..., None] * (y[..., None] * P3[:, None] - P2[:, None])
    A = np.concatenate([rows_u, rows_v], axis=0).transpose(1, 0, 2)  # (K, 2V, 4)
    _, _, vt = np.linalg.svd(A)
    h = vt[:, -1]  # (K, 4)
    with np.errstate(divide="ignore", invalid="ignore"):
        points = h[:, :3] / h[:, 3:4]
    enough = np.count_nonzero(weights > 0, axis=0) >= 2
    return np.where(enough[:, None], points, np.nan)


def _reprojection_px(
    projections: FloatArray, normalised: FloatArray, focal: FloatArray, points_m: FloatArray
) -> FloatArray:
    """(V, K) pixel error of ``points_m`` in every view (inf behind a camera or not finite).

    In normalised coordinates scaled by each view's (fx, fy): exact for a pinhole without skew.
    """
    ph = np.concatenate([points_m, np.ones((len(points_m), 1))], axis=1)
    pc = np.einsum("vij,kj->vki", projections, ph)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = (pc[..., :2] / pc[..., 2:3] - normalised) * focal[:, None, :]
        err = np.sqrt(np.sum(d * d, axis=2))
    return np.where(np.isfinite(err) & (pc[..., 2] > 0), err, np.inf)


def triangulate(views: Sequence[CameraView]) -> Triangulation:
    """Fuse the views' keypoints (see the module docstring); raises FitError below two views."""
    usable = [
        i for i, v in enumerate(views) if np.count_nonzero(v.confidence) >= MIN_VIEW_KEYPOINTS
    ]
    if len(usable) < 2:
        raise FitError(
            f"triangulation needs two views with {MIN_VIEW_KEYPOINTS} or more keypoints, "
            f"got {len(usable)}"
        )
    projections = np.stack([v.camera_from_world[:3] for v in views])
    normalised = np.stack([v.normalised_px_m[:, :2] for v in views])
    conf = np.stack([v.confidence for v in views])
    focal = np.array([[v.K[0, 0], v.K[1, 1]] for v in views])
    thresholds = np.array([outlier_threshold_px(v.keypoints_px, v.confidence) for v in views])
    used = list(usable)

    def solve(mask: BoolArray) -> FloatArray:
        w = np.where(mask, conf, 0.0)
        return dlt_points(projections[used], normalised[used], w[used])

    def errors(points: FloatArray) -> FloatArray:
        return _reprojection_px(projections, normalised, focal, points)

    def solve_with(subset: Sequence[int]) -> FloatArray:
        return dlt_points(projections[list(subset)], normalised[list(subset)], conf[list(subset)])

    def scores(err: FloatArray) -> FloatArray:
        return _medians_seen(err, conf) / thresholds

    seen = conf > 0
    # the common case first: every view agrees with the triangulation of all of them
    points = solve_with(usable)
    err = errors(points)
    if np.all((err <= thresholds[:, None])[usable] | ~seen[usable]):
        return _result(points, conf, usable, seen, err)
    # every pair of views proposes the hand; the proposal most views agree with wins
    pair_errors = {pair: errors(solve_with(pair)) for pair in combinations(usable, 2)}
    best: tuple[int, float, list[int]] | None = None
    for pair in combinations(usable, 2):
        s = scores(pair_errors[pair])
        agree = [i for i in usable if s[i] <= 1.0]
        key = (len(agree), -float(np.sum(np.minimum(s[usable], 10.0))))
        if best is None or key > best[:2]:
            best = (key[0], key[1], agree)
    assert best is not None
    used = best[2]
    if len(used) < 2:
        # no two views agree: the most confident one alone (the hand is fitted as one view)
        keep = max(usable, key=lambda i: float(conf[i].sum()))
        return Triangulation(
            np.full((conf.shape[1], 3), np.nan),
            np.zeros(conf.shape[1]),
            (keep,),
            (conf[keep] > 0)[None, :],
            np.full(len(views), np.nan),
        )
    # the same, keypoint by keypoint: a view can agree about the palm and not about a finger
    # (MediaPipe guessing a hidden one); each keypoint keeps the views of its best pair
    in_used = np.zeros(len(views), dtype=bool)
    in_used[used] = True
    best_count = np.full(conf.shape[1], -1)
    best_cost = np.full(conf.shape[1], np.inf)
    inlier_mask = np.zeros(conf.shape, dtype=bool)
    for pair in combinations(used, 2):
        err = pair_errors[pair]
        agreeing = (err <= thresholds[:, None]) & seen & in_used[:, None]
        count = np.count_nonzero(agreeing, axis=0)
        cost = np.sum(
            np.where(seen & in_used[:, None], np.minimum(err / thresholds[:, None], 10.0), 0.0),
            axis=0,
        )
        better = (count > best_count) | ((count == best_count) & (cost < best_cost))
        best_count = np.where(better, count, best_count)
        best_cost = np.where(better, cost, best_cost)
        inlier_mask[:, better] = agreeing[:, better]
    points = solve(inlier_mask)
    return _result(points, conf, used, inlier_mask, errors(points))


def _result(
    points: FloatArray, conf: FloatArray, used: list[int], inliers: BoolArray, err: FloatArray
) -> Triangulation:
    """The triangulation of ``used`` views' ``inliers`` (V, K) keypoints."""
    n_in = np.count_nonzero(inliers[used], axis=0)
    mean_conf = np.where(
        n_in >= 2,
        np.sum(np.where(inliers[used], conf[used], 0.0), axis=0) / np.maximum(n_in, 1),
        0.0,
    )
    points = np.where((mean_conf > 0)[:, None], points, np.nan)
    return Triangulation(
        points,
        mean_conf,
        tuple(used),
        inliers[used],
        _medians_seen(err, conf),
    )


def _medians_seen(err: FloatArray, conf: FloatArray) -> FloatArray:
    """(V,) median error of each view over the keypoints it saw (NaN for none)."""
    sorted_err = np.sort(np.where(conf > 0, err, np.inf), axis=1)
    n = np.count_nonzero(conf > 0, axis=1)
    lo = sorted_err[np.arange(len(n)), np.maximum((n - 1) // 2, 0)]
    hi = sorted_err[np.arange(len(n)), np.maximum(n // 2, 0)]
    return np.where(n > 0, 0.5 * (lo + hi), np.nan)


def vote_hand(votes: Iterable[tuple[Hand, float]]) -> Hand | None:
    """The handedness most views agree on, each view's vote weighted by its score; None for a
    tie or no votes (the fit then decides)."""
    totals: dict[str, float] = {"right": 0.0, "left": 0.0}
    for hand, score in votes:
        totals[hand] += float(score)
    if totals["right"] == totals["left"]:
        return None
    return "right" if totals["right"] > totals["left"] else "left"


# Self-occlusion. A finger bone is a capsule of radius FINGER_RADIUS_HB x hand breadth: half the
# mean phalanx thickness of hand_reference.yaml ``segment_thickness_ratios_of_hand_breadth``
# (0.15-0.23 HB, index proximal 0.229 -> radius ~0.1 HB); the palm is the fan of triangles
# between the wrist, the thumb CMC and the finger MCPs.
FINGER_RADIUS_HB: Final = 0.1
_BONES: Final = np.array([(p, c) for c, p in enumerate(KEYPOINT_PARENTS) if p >= 0])
_PALM_TRIANGLES: Final = np.array([(0, 1, 5), (0, 5, 9), (0, 9, 13), (0, 13, 17)])
# the part of the line of sight next to the keypoint itself is its own flesh, not an occluder
_OWN_NEIGHBOURHOOD_HB: Final = 0.15


def occluded(points_m: FloatArray, centre_m: FloatArray, breadth_m: float) -> BoolArray:
    """(21,) True where the hand itself hides a keypoint from a camera at ``centre_m`` (3,);
    (V, 21) for V cameras at ``centre_m`` (V, 3).

    ``points_m`` are the model's 21 keypoints (a fitted hand) in the camera's world: a keypoint
    is hidden when its line of sight passes through another bone's capsule or through the palm
    before reaching it. MediaPipe still reports hidden keypoints, as guesses that several
    views tend to share; the fit weighs them down where a camera cannot see them. (A numba
    kernel, :func:`_occluded_kernel`: the robust rounds ask once per round; the NumPy
    :func:`occluded_reference` is the same test, kept as its check.)
    """
    centres = np.atleast_2d(np.asarray(centre_m, dtype=np.float64))  # (V, 3)
    out = np.empty((len(centres), len(points_m)), dtype=np.bool_)
    _occluded_kernel(
        np.ascontiguousarray(points_m, dtype=np.float64),
        np.ascontiguousarray(centres),
        FINGER_RADIUS_HB * breadth_m,
        _OWN_NEIGHBOURHOOD_HB * breadth_m,
        _BONES,
        _PALM_TRIANGLES,
        out,
    )
    return out[0] if np.ndim(centre_m) == 1 else out


@numba.njit(cache=True, inline="always")
def _dot(ax: float, ay: float, az: float, bx: float, by: float, bz: float) -> float:
    return ax * bx + ay * by + az * bz  # pragma: no cover - compiled


@numba.njit(cache=True)
def _segment_distance(
    p0: FloatArray, p1: FloatArray, q0: FloatArray, q1: FloatArray
) -> float:  # pragma: no cover - compiled
    """Shortest distance between segments p0p1 and q0q1 (as :func:`_segment_distances`;
    scalar arithmetic, no temporaries)."""
    d1x, d1y, d1z = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    d2x, d2y, d2z = q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2]
    rx, ry, rz = p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]
    a = _dot(d1x, d1y, d1z, d1x, d1y, d1z)
    e = _dot(d2x, d2y, d2z, d2x, d2y, d2z)
    f = _dot(d2x, d2y, d2z, rx, ry, rz)
    c = _dot(d1x, d1y, d1z, rx, ry, rz)
    b = _dot(d1x, d1y, d1z, d2x, d2y, d2z)
    denom = a * e - b * b
    s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > 1e-18 else 0.0
    t = (b * s + f) / e if e > 1e-18 else 0.0
    t = min(max(t, 0.0), 1.0)
    s = min(max((b * t - c) / a, 0.0), 1.0) if a > 1e-18 else 0.0
    gx = rx + d1x * s - d2x * t
    gy = ry + d1y * s - d2y * t
    gz = rz + d1z * s - d2z * t
    return float(np.sqrt(gx * gx + gy * gy + gz * gz))


@numba.njit(cache=True)
def _segment_crosses(
    origin: FloatArray, end: FloatArray, v0: FloatArray, v1: FloatArray, v2: FloatArray
) -> bool:  # pragma: no cover - compiled
    """Segment origin -> end crosses triangle v0 v1 v2 (Moller-Trumbore, as :func:`_crosses`)."""
    e1x, e1y, e1z = v1[0] - v0[0], v1[1] - v0[1], v1[2] - v0[2]
    e2x, e2y, e2z = v2[0] - v0[0], v2[1] - v0[1], v2[2] - v0[2]
    dx, dy, dz = end[0] - origin[0], end[1] - origin[1], end[2] - origin[2]
    px, py, pz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
    det = _dot(px, py, pz, e1x, e1y, e1z)
    if abs(det) <= 1e-12:
        return False
    inv = 1.0 / det
    tx, ty, tz = origin[0] - v0[0], origin[1] - v0[1], origin[2] - v0[2]
    u = _dot(tx, ty, tz, px, py, pz) * inv
    qx, qy, qz = ty * e1z - tz * e1y, tz * e1x - tx * e1z, tx * e1y - ty * e1x
    v = _dot(dx, dy, dz, qx, qy, qz) * inv
    hit = _dot(e2x, e2y, e2z, qx, qy, qz) * inv
    return u >= 0 and v >= 0 and u + v <= 1 and 0 < hit < 1


@numba.njit(cache=True)
def _occluded_kernel(
    points: FloatArray,
    centres: FloatArray,
    radius: float,
    own_length: float,
    bones: NDArray[np.int64],
    triangles: NDArray[np.int64],
    out: BoolArray,
) -> None:  # pragma: no cover - compiled
    end = np.empty(3)
    for v in range(centres.shape[0]):
        origin = centres[v]
        for k in range(points.shape[0]):
            length = np.sqrt(
                (points[k, 0] - origin[0]) ** 2
                + (points[k, 1] - origin[1]) ** 2
                + (points[k, 2] - origin[2]) ** 2
            )
            stop = max(length - own_length, 0.0) / length
            for i in range(3):
                end[i] = origin[i] + (points[k, i] - origin[i]) * stop
            hidden = False
            for b in range(bones.shape[0]):
                if bones[b, 0] == k or bones[b, 1] == k:
                    continue
                if _segment_distance(origin, end, points[bones[b, 0]], points[bones[b, 1]]) < (
                    radius
                ):
                    hidden = True
                    break
            if not hidden:
                for t in range(triangles.shape[0]):
                    tri = triangles[t]
                    if _segment_crosses(
                        origin, end, points[tri[0]], points[tri[1]], points[tri[2]]
                    ):
                        hidden = True
                        break
            out[v, k] = hidden


def occluded_reference(points_m: FloatArray, centre_m: FloatArray, breadth_m: float) -> BoolArray:
    """:func:`occluded` in NumPy, array by array: the check of its compiled kernel."""
    centres = np.atleast_2d(np.asarray(centre_m, dtype=np.float64))  # (V, 3)
    n = len(points_m)
    radius = FINGER_RADIUS_HB * breadth_m
    sight = points_m[None, :, :] - centres[:, None, :]  # (V, K, 3) camera -> keypoint
    length = np.linalg.norm(sight, axis=2, keepdims=True)
    stop = np.maximum(length - _OWN_NEIGHBOURHOOD_HB * breadth_m, 0.0) / length
    origins = np.broadcast_to(centres[:, None, :], sight.shape).reshape(-1, 3)
    ends = (centres[:, None, :] + sight * stop).reshape(-1, 3)  # (V K, 3)
    # capsules: distance between each line of sight and each bone segment
    dist = _segment_distances(origins, ends, points_m[_BONES[:, 0]], points_m[_BONES[:, 1]])
    keypoint = np.tile(np.arange(n), len(centres))[:, None]
    own = (_BONES[None, :, 0] == keypoint) | (_BONES[None, :, 1] == keypoint)
    hidden = np.any((dist < radius) & ~own, axis=1)
    # the palm: a line of sight that crosses one of its triangles
    hits = _crosses(origins, ends, points_m[_PALM_TRIANGLES])
    out = (hidden | np.any(hits, axis=1)).reshape(len(centres), n)
    return np.asarray(out[0] if np.ndim(centre_m) == 1 else out, dtype=bool)


def _segment_distances(
    p0: FloatArray, p1: FloatArray, q0: FloatArray, q1: FloatArray
) -> FloatArray:
    """(N, B) shortest distances between segments p0p1 (N of them) and q0q1 (B of them)."""
    d1 = (p1 - p0)[:, None, :]
    d2 = (q1 - q0)[None, :, :]
    r = p0[:, None, :] - q0[None, :, :]
    a = np.sum(d1 * d1, axis=2)
    e = np.sum(d2 * d2, axis=2)
    f = np.sum(d2 * r, axis=2)
    c = np.sum(d1 * r, axis=2)
    b = np.sum(d1 * d2, axis=2)
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > 1e-18, np.clip((b * f - c * e) / denom, 0.0, 1.0), 0.0)
        t = np.where(e > 1e-18, (b * s + f) / e, 0.0)
        t = np.clip(t, 0.0, 1.0)
        s = np.where(a > 1e-18, np.clip((b * t - c) / a, 0.0, 1.0), 0.0)
    gap = r + d1 * s[..., None] - d2 * t[..., None]
    return np.asarray(np.sqrt(np.sum(gap * gap, axis=2)), dtype=np.float64)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross product over the last axis (broadcast; np.cross is slow on small arrays)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _crosses(origins: FloatArray, ends: FloatArray, triangles: FloatArray) -> BoolArray:
    """(N, T) True where segment origins[n] -> ends[n] crosses triangle t (Moller-Trumbore)."""
    v0, v1, v2 = triangles[:, 0], triangles[:, 1], triangles[:, 2]  # (T, 3)
    e1, e2 = v1 - v0, v2 - v0
    d = (ends - origins)[:, None, :]  # not normalised: the hit parameter is then in [0, 1]
    p = _cross(d, e2[None])  # (N, T, 3)
    det = np.sum(p * e1[None], axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        tvec = origins[:, None, :] - v0[None]  # (N, T, 3)
        u = np.sum(tvec * p, axis=2) * inv
        q = _cross(tvec, e1[None])
        v = np.sum(d * q, axis=2) * inv
        hit = np.sum(e2[None] * q, axis=2) * inv
    return np.asarray(
        (np.abs(det) > 1e-12) & (u >= 0) & (v >= 0) & (u + v <= 1) & (hit > 0) & (hit < 1),
        dtype=bool,
    )


# Two hands in several views. Pairing a detection with a group costs its disagreement with the
# group's members (median reprojection error over the outlier threshold, capped here, plus the
# share of the whole hand's keypoints that disagree, at WHOLE_HAND_WEIGHT); opening a second
# group costs NEW_GROUP_COST, so a detection joins a group it agrees with and starts the other
# hand when it disagrees with every group.
NEW_GROUP_COST: Final = 1.0
_PAIR_COST_CAP: Final = 10.0
# Where the hands overlap, half of one hand's keypoints can agree with the other hand's in
# another view (the median then passes): the share of all 21 keypoints whose rays disagree
# (beyond either view's outlier threshold) is added at this weight (0.5 lost views of one hand
# whose hidden keypoints MediaPipe guessed: BOOK's left, README two-hand rig table).
WHOLE_HAND_WEIGHT: Final = 0.25
# The previous instant: a detection that lies where a hand's prior (its last detection in the
# same view, moved by the tracker's predicted wrist motion) says costs its mean keypoint
# distance over the outlier threshold (capped at _PRIOR_COST_CAP), at PRIOR_WEIGHT; a label that
# differs from the prior's side adds LABEL_WEIGHT times its score (a weak vote: MediaPipe's
# labels differ between views and flip when the hands cross).
PRIOR_WEIGHT: Final = 1.0
_PRIOR_COST_CAP: Final = 3.0
LABEL_WEIGHT: Final = 0.25


@dataclass(frozen=True)
class GroupPrior:
    """What the previous instant says about one hand, for :func:`group_hands`.

    Attributes
    ----------
    side : the hand's side after tracking.
    keypoints_px : per view, (21, 2) undistorted pixels where the hand is expected in that view
        now (None where nothing is known for that view).
    """

    side: Hand
    keypoints_px: Sequence[FloatArray | None]


def pair_disagreement(a: CameraView, b: CameraView) -> float:
    """How much two views' keypoints disagree about being one hand: the DLT of the two,
    reprojected, median error per view over its outlier threshold, averaged (<= 1: same hand),
    plus :data:`WHOLE_HAND_WEIGHT` times the share of the keypoints both saw that disagree."""
    views = (a, b)
    projections = np.stack([v.camera_from_world[:3] for v in views])
    normalised = np.stack([v.normalised_px_m[:, :2] for v in views])
    conf = np.stack([v.confidence for v in views])
    both = (conf > 0).all(axis=0)
    if np.count_nonzero(both) < MIN_VIEW_KEYPOINTS:
        return _PAIR_COST_CAP
    focal = np.array([[v.K[0, 0], v.K[1, 1]] for v in views])
    points = dlt_points(projections, normalised, conf)
    err = _reprojection_px(projections, normalised, focal, points)
    thresholds = np.array([v.outlier_threshold_px for v in views])
    score = float(np.mean(_medians_seen(err, conf) / thresholds))
    if not np.isfinite(score):
        return _PAIR_COST_CAP
    disagreeing = np.asarray((err > thresholds[:, None]).any(axis=0))[both]
    score += WHOLE_HAND_WEIGHT * float(np.mean(disagreeing))
    return min(score, _PAIR_COST_CAP)


def prior_disagreement(view: CameraView, expected_px: FloatArray | None) -> float:
    """How far a detection lies from where a hand was expected in its view: mean distance of
    the keypoints it saw over its outlier threshold, capped (0 when nothing was expected)."""
    if expected_px is None:
        return 0.0
    seen = (view.confidence > 0) & np.all(np.isfinite(expected_px), axis=1)
    if not seen.any():
        return 0.0
    dist = np.linalg.norm(view.keypoints_px[seen] - expected_px[seen], axis=1)
    return min(float(dist.mean()) / view.outlier_threshold_px, _PRIOR_COST_CAP)


def group_hands(
    per_view: Sequence[Sequence[CameraView]],
    priors: Sequence[GroupPrior] = (),
    labels: Sequence[Sequence[tuple[Hand, float]]] | None = None,
) -> list[tuple[list[tuple[int, int]], Hand | None]]:
    """Up to two hands from several views' detections (each view up to two): groups of
    ``(view index, detection index)``, at most one detection of a view per group.

    The view with the most (then the most confident) detections seeds the groups; every other
    view's detections go to the groups they agree with geometrically
    (:func:`pair_disagreement` against each of the group's members, averaged), trying every
    assignment of that view (a detection may open the second group, at
    :data:`NEW_GROUP_COST`). A detection that fits no group once both exist is left out.

    ``priors`` (the previous instant's hands, at most two) open the groups, in their order:
    a detection's cost to join one adds :func:`prior_disagreement` (:data:`PRIOR_WEIGHT`) and,
    when ``labels`` (per view and detection, MediaPipe's label and score) name the other
    side, :data:`LABEL_WEIGHT` times the score. Labels play no other part: MediaPipe's can
    differ between views of one hand. Groups that no detection joined are dropped; the others
    keep their order (a prior's group first), each with its prior's side (None for a new one).
    """
    order = sorted(
        range(len(per_view)),
        key=lambda i: (
            -min(len(per_view[i]), 2),
            -sum(float(v.confidence.sum()) for v in per_view[i]),
        ),
    )
    priors = list(priors)[:2]
    groups: list[list[tuple[int, int]]] = [[] for _ in priors]
    members: list[list[CameraView]] = [[] for _ in priors]

    def join_cost(i: int, d: int, det: CameraView, s: int) -> float:
        cost = 0.0
        if members[s]:
            cost += float(np.mean([pair_disagreement(det, m) for m in members[s]]))
        if s < len(priors):
            prior = priors[s]
            expected = prior.keypoints_px[i] if i < len(prior.keypoints_px) else None
            cost += PRIOR_WEIGHT * prior_disagreement(det, expected)
            if labels is not None and labels[i][d][0] != prior.side:
                cost += LABEL_WEIGHT * float(np.clip(labels[i][d][1], 0.0, 1.0))
        return cost

    # each detection's slot: an existing group, a new one, or None (left out, at twice
    # NEW_GROUP_COST so that it is the last resort; with priors also above the most a prior
    # can add, so that only geometry leaves a detection out)
    left_out = 2.0 * NEW_GROUP_COST
    if priors:
        left_out += PRIOR_WEIGHT * _PRIOR_COST_CAP + LABEL_WEIGHT
    for i in order:
        dets = list(per_view[i])[:2]
        if not dets:
            continue
        best: tuple[float, tuple[int | None, ...]] = (np.inf, ())
        slots: list[int | None] = [*range(2), None]
        # each detection's cost to join each existing group, shared by the assignments
        joins = [
            [join_cost(i, d, det, s) for s in range(len(groups))] for d, det in enumerate(dets)
        ]
        for choice in _assignments(len(dets), slots):
            opened = sorted(s for s in choice if s is not None and s >= len(groups))
            if opened != list(range(len(groups), len(groups) + len(opened))):
                continue  # new groups are numbered on from the existing ones
            cost = 0.0
            for d, s in enumerate(choice):
                if s is None:
                    cost += left_out
                elif s < len(groups):
                    cost += joins[d][s]
                else:
                    cost += NEW_GROUP_COST
            if cost < best[0]:
                best = (cost, choice)
        for d, s in enumerate(best[1]):
            if s is None:
                continue
            if s >= len(groups):
                groups.append([])
                members.append([])
            groups[s].append((i, d))
            members[s].append(dets[d])
    sides = [p.side for p in priors] + [None] * (len(groups) - len(priors))
    return [(g, side) for g, side in zip(groups, sides, strict=True) if g]


def _assignments(n: int, slots: Sequence[int | None]) -> list[tuple[int | None, ...]]:
    """Every way to give ``n`` detections a slot each, no group slot twice."""
    out: list[tuple[int | None, ...]] = []
    for first in slots:
        if n == 1:
            out.append((first,))
            continue
        for second in slots:
            if first is not None and first == second:
                continue
            out.append((first, second))
    return out
