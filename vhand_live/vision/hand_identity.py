"""Which detected hand is the right one and which the left, kept steady across frames.

Hand detectors label handedness per frame from appearance, and the label is not reliable:
MediaPipe Hands swaps it on mirrored input and when the hands cross or overlap, and flickers on
hands seen edge-on. A twin that follows the labels blindly makes a hand jump between sides.
:class:`HandIdentityTracker` keeps one track per side and gives each new detection to the track
it continues, by where its wrist is (against the track's constant-velocity prediction) and by
its shape (the wrist-relative keypoints, scale-free), with the detector's claim as one more,
weaker vote. When no track is recent (the hands left the view), the claim decides again.

Pure: positions in any consistent frame (normalised image coordinates for one camera, metres
for a rig's triangulated keypoints); the costs are in units of :attr:`TrackerConfig.gate`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from vhand_live.errors import ConfigError
from vhand_live.model.pose import Hand

FloatArray = NDArray[np.float64]
SIDES: tuple[Hand, Hand] = ("right", "left")


@dataclass(frozen=True)
class HandCandidate:
    """One detected hand of a frame.

    Attributes
    ----------
    claimed : the detector's handedness label.
    score : the detector's confidence in that label, in [0, 1].
    wrist : (D,) the wrist position (D = 2 or 3), in the tracker's frame.
    keypoints : (21, D) all keypoints in the same frame, or None (then only the wrist counts).
    """

    claimed: Hand
    score: float
    wrist: FloatArray
    keypoints: FloatArray | None = None


@dataclass(frozen=True)
class TrackerConfig:
    """Weights of the assignment cost (documented in the README's two-hands section).

    gate : distance (frame units) at which a wrist's miss costs as much as one full label vote;
        for normalised image coordinates about a tenth of the frame.
    label_weight : cost of going against a claim made with score 1 (a score s costs s times it).
    shape_weight : cost per unit of mean scale-free keypoint distance to the track's last shape.
    new_track_cost : cost of starting a side that has no recent track, so that one hand whose
        label flickers stays on its track instead of following the claim to the empty side.
    stale_s : a track not seen for this long no longer holds its side.
    """

    gate: float = 0.1
    label_weight: float = 0.6
    shape_weight: float = 0.5
    new_track_cost: float = 1.0
    stale_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("gate", "stale_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"hand tracking {name} must be a positive number, got {value}")
        for name in ("label_weight", "shape_weight", "new_track_cost"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"hand tracking {name} must be >= 0, got {value}")


@dataclass
class _Track:
    wrist: FloatArray
    velocity: FloatArray
    shape: FloatArray | None
    stamp: float


def hand_shape(keypoints: FloatArray) -> FloatArray:
    """Wrist-relative keypoints divided by the wrist-to-middle-MCP length: a scale-free shape."""
    rel = keypoints - keypoints[0]
    scale = float(np.linalg.norm(rel[9]))
    return rel / scale if scale > 1e-12 else rel


@dataclass
class HandIdentityTracker:
    """Assigns each frame's detections to the right and left tracks (see the module's doc)."""

    config: TrackerConfig = field(default_factory=TrackerConfig)
    swaps: int = 0  # detections given to the side opposite their claim
    _tracks: dict[Hand, _Track] = field(default_factory=dict)

    def reset(self) -> None:
        self._tracks.clear()

    def _fresh(self, side: Hand, stamp: float) -> _Track | None:
        track = self._tracks.get(side)
        if track is None or not 0.0 <= stamp - track.stamp <= self.config.stale_s:
            return None
        return track

    def prediction(self, side: Hand, stamp: float) -> tuple[FloatArray, FloatArray] | None:
        """``(last wrist, wrist predicted at stamp)`` of a side's fresh track, or None."""
        track = self._fresh(side, stamp)
        if track is None:
            return None
        return track.wrist, track.wrist + track.velocity * (stamp - track.stamp)

    def _cost(self, candidate: HandCandidate, side: Hand, stamp: float) -> float:
        cfg = self.config
        cost = 0.0 if candidate.claimed == side else cfg.label_weight * candidate.score
        motion = self.prediction(side, stamp)
        if motion is None:
            return cost + cfg.new_track_cost
        track, predicted = self._tracks[side], motion[1]
        cost += float(np.linalg.norm(candidate.wrist - predicted)) / cfg.gate
        if candidate.keypoints is not None and track.shape is not None:
            shape = hand_shape(candidate.keypoints)
            cost += cfg.shape_weight * float(np.linalg.norm(shape - track.shape, axis=1).mean())
        return cost

    def assign(self, candidates: Sequence[HandCandidate], stamp: float) -> list[Hand]:
        """The side of each candidate (at most one per side; best scores first if more than two).

        Candidates beyond two get the side of their claim but update no track; the caller
        should drop them (a third hand is a false detection).
        """
        order = sorted(range(len(candidates)), key=lambda i: -candidates[i].score)
        kept = order[:2]
        best: tuple[float, tuple[Hand, ...]] = (math.inf, ())
        for sides in itertools.permutations(SIDES, len(kept)):
            total = sum(
                self._cost(candidates[i], side, stamp) for i, side in zip(kept, sides, strict=True)
            )
            if total < best[0]:
                best = (total, sides)
        result: list[Hand] = [c.claimed for c in candidates]
        for i, side in zip(kept, best[1], strict=True):
            result[i] = side
            self._update(side, candidates[i], stamp)
            if side != candidates[i].claimed:
                self.swaps += 1
        return result

    def _update(self, side: Hand, candidate: HandCandidate, stamp: float) -> None:
        wrist = np.asarray(candidate.wrist, np.float64)
        shape = None if candidate.keypoints is None else hand_shape(candidate.keypoints)
        track = self._fresh(side, stamp)
        velocity = np.zeros_like(wrist)
        if track is not None and stamp > track.stamp and track.wrist.shape == wrist.shape:
            velocity = (wrist - track.wrist) / (stamp - track.stamp)
        self._tracks[side] = _Track(wrist, velocity, shape, stamp)
