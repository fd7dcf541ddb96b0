"""Keyframe reduction for takes: keep only the frames that interpolation cannot reproduce.

A take arrives as a dense stream (tens of frames per second from a glove or a vision system).
Stored as is it cannot be edited by hand; stored as keyframes it is an ordinary animation. The
reduction is the Ramer-Douglas-Peucker scheme applied to the pose trajectory under the
playback interpolation itself (linear angles and position, slerp orientation): a segment
between two kept frames is split at its worst frame until every dropped frame is reproduced
within the tolerance. So playing the reduced take back is guaranteed to stay within
``tolerance_deg`` of every captured joint angle and root orientation, and within
``tolerance_m`` of every root position.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from vhand_live.db.playback import interpolate_keyframes, select_poses
from vhand_live.db.posejson import HandPoses
from vhand_live.db.records import Keyframe
from vhand_live.errors import DatabaseError
from vhand_live.model.pose import Hand, HandPose
from vhand_live.model.rotations import quat_slerp

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


def _rotation_error_deg(a: FloatArray, b: FloatArray) -> FloatArray:
    dot = np.clip(np.abs(np.sum(a * b, axis=1)), 0.0, 1.0)
    return np.degrees(2.0 * np.arccos(dot))


def reduce_keyframes(
    times_s: FloatArray,
    poses: HandPose | Sequence[HandPose],
    tolerance_deg: float = 1.0,
    tolerance_m: float = 0.001,
) -> IntArray:
    """Indices of the frames to keep (first and last always kept), increasing.

    Parameters
    ----------
    times_s : (N,) strictly increasing capture times.
    poses : batch of N poses, or one batch of N per hand (a two-hand take): a frame is then
        kept when either hand needs it, so every hand is reproduced within the tolerances.
    tolerance_deg : largest joint-angle or root-rotation error a dropped frame may have.
    tolerance_m : largest root-position error a dropped frame may have.
    """
    times_s = np.asarray(times_s, dtype=np.float64)
    hands = [poses] if isinstance(poses, HandPose) else list(poses)
    if not hands:
        raise DatabaseError("a take needs the poses of at least one hand")
    n = len(hands[0])
    for batch in hands:
        if len(batch) != n or times_s.shape != (n,):
            raise DatabaseError(
                f"times_s must have shape ({len(batch)},) like the poses, got {times_s.shape}"
            )
    if n == 0:
        raise DatabaseError("a take needs at least one frame")
    if not np.all(np.isfinite(times_s)) or np.any(np.diff(times_s) <= 0):
        raise DatabaseError("take times must be finite and strictly increasing")
    if not (tolerance_deg >= 0 and tolerance_m >= 0):
        raise DatabaseError(
            f"tolerances must be >= 0, got {tolerance_deg!r} deg and {tolerance_m!r} m"
        )
    if n <= 2:
        return np.arange(n, dtype=np.intp)
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        lo, hi = stack.pop()
        if hi - lo < 2:
            continue
        inner = np.arange(lo + 1, hi)
        u = ((times_s[inner] - times_s[lo]) / (times_s[hi] - times_s[lo]))[:, None]
        excess = np.max(
            [_segment_excess(b, lo, hi, inner, u, tolerance_deg, tolerance_m) for b in hands],
            axis=0,
        )
        worst = int(np.argmax(excess))
        if excess[worst] > 1.0:
            mid = int(inner[worst])
            keep[mid] = True
            stack.append((lo, mid))
            stack.append((mid, hi))
    return np.flatnonzero(keep).astype(np.intp)


def _segment_excess(
    poses: HandPose,
    lo: int,
    hi: int,
    inner: IntArray,
    u: FloatArray,
    tolerance_deg: float,
    tolerance_m: float,
) -> FloatArray:
    """(len(inner),) each inner frame's interpolation error between frames ``lo`` and ``hi``
    over its tolerance (> 1: not reproduced)."""
    a, p, q = poses.angles_deg, poses.root_position_m, poses.root_quaternion_wxyz
    angle = np.max(np.abs((1 - u) * a[lo] + u * a[hi] - a[inner]), axis=1)
    pos = np.linalg.norm((1 - u) * p[lo] + u * p[hi] - p[inner], axis=1)
    slerped = quat_slerp(np.repeat(q[lo : lo + 1], inner.size, 0), q[hi], u[:, 0])
    rot = _rotation_error_deg(slerped, q[inner])
    # Normalise each error by its tolerance so one number says "reproduced or not".
    return np.asarray(
        np.maximum(
            np.maximum(angle, rot) / max(tolerance_deg, 1e-12), pos / max(tolerance_m, 1e-12)
        )
    )


def _in_order(times_s: FloatArray) -> NDArray[np.bool_]:
    """(N,) the frames stamped after every earlier one."""
    return np.concatenate([[True], times_s[1:] > np.maximum.accumulate(times_s)[:-1]])


def merge_hand_streams(
    streams: Mapping[Hand, tuple[Sequence[float] | FloatArray, HandPose]],
) -> tuple[FloatArray, dict[Hand, HandPose]]:
    """The captured streams of two hands (each its own times: two gloves do not sample
    together) on one timeline: every time either hand has a frame, each hand's pose there
    interpolated between its own frames (held before its first and after its last).

    Returns ``(times_s, {hand: batch})``, what :func:`take_keyframes` takes; a hand's frames
    out of time order are dropped first, as there.
    """
    cleaned: dict[Hand, tuple[FloatArray, HandPose]] = {}
    for hand, (times, poses) in streams.items():
        t = np.asarray(times, dtype=np.float64)
        if t.shape != (len(poses),) or t.size == 0 or not np.all(np.isfinite(t)):
            raise DatabaseError(
                f"{hand} hand: a take needs one finite time per pose: {t.shape} times for "
                f"{len(poses)} poses"
            )
        order = _in_order(t)
        cleaned[hand] = (t[order], select_poses(poses, np.flatnonzero(order)))
    timeline = np.unique(np.concatenate([t for t, _ in cleaned.values()]))
    return timeline, {
        hand: interpolate_keyframes(t, poses, timeline) for hand, (t, poses) in cleaned.items()
    }


def take_keyframes(
    times_s: Sequence[float] | FloatArray,
    poses: HandPose | HandPoses,
    tolerance_deg: float,
    tolerance_m: float,
    *,
    label: str = "take",
) -> list[Keyframe]:
    """The keyframes a captured stream is stored as: in time order, reduced, starting at 0.

    ``poses`` is one hand's batch, or ``{"right": batch, "left": batch}`` on the same times
    (:func:`merge_hand_streams`): two-hand keyframes. A frame stamped at or before an earlier
    one (clock jitter) is dropped; frames that interpolation reproduces within the tolerances
    are dropped (:func:`reduce_keyframes`).
    """
    t = np.asarray(times_s, dtype=np.float64)
    hands: dict[str, HandPose] = (
        {str(h): b for h, b in poses.items()} if isinstance(poses, Mapping) else {poses.hand: poses}
    )
    for batch in hands.values():
        if t.shape != (len(batch),) or not np.all(np.isfinite(t)):
            raise DatabaseError(
                f"a take needs one finite time per pose: {t.shape} times for {len(batch)} poses"
            )
    # Device clocks jitter: a frame stamped at or before an earlier one cannot be placed on
    # the timeline, so it is dropped (the frames around it carry the motion).
    in_order = _in_order(t)
    if not np.all(in_order):
        log.info("%s: dropped %d out-of-order frame(s)", label, int(np.sum(~in_order)))
    index = np.flatnonzero(in_order)
    t = t[in_order]
    streams = {hand: select_poses(batch, index) for hand, batch in hands.items()}
    keep = reduce_keyframes(t, list(streams.values()), tolerance_deg, tolerance_m)
    t0 = t[0]
    return [
        Keyframe.of_hands(float(t[i] - t0), {hand: s[int(i)] for hand, s in streams.items()})
        for i in keep
    ]
