"""Where a detector's landmarks sit on the model: a per-landmark offset in the bone frames.

MediaPipe Hands was trained on its own annotation of the 21 landmarks; they are not the model's
joint centres. Its "THUMB_CMC" sits near the thumb's base on the skin, its MCP landmarks on the
knuckles, its wrist between the styloids. Multi-view body capture meets the same gap between a
detector's keypoints and a body model's joints and closes it with a per-dataset joint regressor;
for a hand with rigid bones a fixed offset per landmark in the frame of the bones around it does
the same: the detector's landmark ``k`` is modelled as

    L_k = X_k + R_parent(k) a_k + R_own(k) b_k

with ``X_k`` the model's keypoint, ``R_own(k)`` the frame of the bone that starts at ``k`` (a tip:
its distal phalanx) and ``R_parent(k)`` the frame of the bone that ends there (the wrist's: the
root), so a knuckle's landmark can follow the palm, the phalanx, or share between them. The
offsets are in metres for the hand length they were fitted at and scale with the hand length.

:func:`fit_landmark_model` finds ``a, b`` by linear least squares: a landmark must lie on the ray
through its pixel, and the distance from a ray is linear in the point, so every detection in
every view adds linear equations (weighted by ``(f / depth)^2``, so the residual is in pixels,
reweighted by a Cauchy loss against wrong detections). ``scripts/fit_landmark_model.py`` fits
the shipped model (``data/mediapipe_landmarks.json``) on renders of random poses drawn from the
constraint set, none of them a built-in gesture, and records how (its ``source``); the closed
loop's gestures are the held-out test.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Final

import numba
import numpy as np
from numpy.typing import NDArray

from vhand_live.errors import ConfigError
from vhand_live.kernel_cache import guard_kernel_cache
from vhand_live.model.dofs import KEYPOINT_PARENTS, NUM_KEYPOINTS
from vhand_live.model.kinematics import HandFrames, kinematics_for
from vhand_live.model.pose import HandPose
from vhand_live.model.skeleton import HandSize

guard_kernel_cache()  # before any kernel of this module loads from numba's cache

FloatArray = NDArray[np.float64]

SCHEMA: Final = "vhand.landmark-model/1"
DEFAULT_PATH: Final = Path(__file__).with_name("data") / "mediapipe_landmarks.json"
# The root frame is node 21 (the forearm node carries it): the wrist landmark's parent frame.
_ROOT_NODE: Final = 21
_PARENT_NODES: Final = np.array([_ROOT_NODE if p < 0 else p for p in KEYPOINT_PARENTS])
# A left hand is the mirror image of a right one: its node frames are M R M with M = diag(-1, 1,
# 1) (checked in tests/vision/test_landmarks.py), so a right hand's local offset o is M o there.
_MIRROR: Final = np.array([-1.0, 1.0, 1.0])


@numba.njit(cache=True)
def _turn_offsets(
    rot: FloatArray,
    parent_nodes: NDArray[np.int64],
    parent: FloatArray,
    own: FloatArray,
    out: FloatArray,
) -> None:
    """``out[n, k] = rot[n, parent_nodes[k]] @ parent[k] + rot[n, k] @ own[k]``: the fit asks
    for this a few times per frame, and NumPy's einsum costs ~10x the arithmetic here."""
    for n in range(rot.shape[0]):
        for k in range(out.shape[1]):
            p = parent_nodes[k]
            for i in range(3):
                acc = 0.0
                for j in range(3):
                    acc += rot[n, p, i, j] * parent[k, j] + rot[n, k, i, j] * own[k, j]
                out[n, k, i] = acc


@dataclass(frozen=True)
class LandmarkModel:
    """Per-landmark offsets from the model's keypoints (see the module docstring).

    Attributes
    ----------
    parent_m : (21, 3) offsets in the frame of the bone ending at each keypoint, metres.
    own_m : (21, 3) offsets in the frame of the bone starting at each keypoint, metres.
    hand_length_mm : the hand length the offsets were fitted at (they scale with it).
    source : how the model was made (detector, training poses, cameras, residuals).
    """

    parent_m: FloatArray
    own_m: FloatArray
    hand_length_mm: float
    source: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def zero(cls, hand_length_mm: float = 193.0) -> LandmarkModel:
        """The identity model: the landmarks are the model's keypoints."""
        z = np.zeros((NUM_KEYPOINTS, 3))
        return cls(z, z.copy(), hand_length_mm)

    def offsets_m(self, frames: HandFrames, size: HandSize, left: bool) -> FloatArray:
        """(N, 21, 3) world offsets of the landmarks from the keypoints of ``frames``."""
        rot = frames.rotation  # (N, 22, 3, 3) world_from_node
        scale = size.length_mm / self.hand_length_mm
        parent = self.parent_m * (_MIRROR if left else 1.0) * scale
        own = self.own_m * (_MIRROR if left else 1.0) * scale
        out = np.empty((rot.shape[0], NUM_KEYPOINTS, 3))
        _turn_offsets(np.ascontiguousarray(rot), _PARENT_NODES, parent, own, out)
        return out

    def landmarks_m(self, pose: HandPose, size: HandSize) -> FloatArray:
        """(N, 21, 3) where the detector's landmarks of ``pose`` lie in the world."""
        frames = kinematics_for(size).frames(pose)
        return frames.keypoints_m + self.offsets_m(frames, size, pose.hand == "left")

    def to_json(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "hand_length_mm": self.hand_length_mm,
            "parent_mm": np.round(self.parent_m * 1000.0, 2).tolist(),
            "own_mm": np.round(self.own_m * 1000.0, 2).tolist(),
            "source": self.source,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> LandmarkModel:
        if data.get("schema") != SCHEMA:
            raise ConfigError(
                f"a landmark model needs schema {SCHEMA!r}, got {data.get('schema')!r}"
            )
        try:
            parent = np.asarray(data["parent_mm"], np.float64) / 1000.0
            own = np.asarray(data["own_mm"], np.float64) / 1000.0
            length = float(data["hand_length_mm"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"malformed landmark model: {exc}") from None
        shape = (NUM_KEYPOINTS, 3)
        if parent.shape != shape or own.shape != shape:
            raise ConfigError("a landmark model has (21, 3) parent and own offsets")
        if not (np.all(np.isfinite(parent)) and np.all(np.isfinite(own))) or length <= 0:
            raise ConfigError("a landmark model's offsets must be finite, its hand length > 0")
        return cls(parent, own, length, dict(data.get("source", {})))

    @classmethod
    def load(cls, path: str | Path) -> LandmarkModel:
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cannot read landmark model {path}: {exc}") from None
        return cls.from_json(data)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1) + "\n")


@lru_cache(maxsize=1)
def mediapipe_landmarks() -> LandmarkModel:
    """The shipped model of MediaPipe Hands' landmarks (identity if the data file is absent)."""
    if not DEFAULT_PATH.exists():
        return LandmarkModel.zero()
    return LandmarkModel.load(DEFAULT_PATH)


def landmark_model(name: str) -> LandmarkModel:
    """``"mediapipe"`` (the shipped model), ``"joints"`` (identity) or a model file's path."""
    if name == "mediapipe":
        return mediapipe_landmarks()
    if name == "joints":
        return LandmarkModel.zero()
    return LandmarkModel.load(name)


@dataclass(frozen=True)
class LandmarkSample:
    """One detection of a known pose in one calibrated view (for :func:`fit_landmark_model`).

    ``keypoints_px`` (21, 2) undistorted pixels, ``confidence`` (21,) (0: not used), ``K``
    (3, 3), ``world_from_camera`` (4, 4), ``pose`` the true pose in that world at ``size``.
    """

    pose: HandPose
    size: HandSize
    keypoints_px: FloatArray
    confidence: FloatArray
    K: FloatArray
    world_from_camera: FloatArray


def _ray_system(
    samples: Sequence[LandmarkSample],
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Per sample and keypoint: the projector off the ray P (S, 21, 3, 3), the design A
    (S, 21, 3, 6), the keypoint minus the camera centre r (S, 21, 3) and the pixel weight
    (S, 21) ``confidence * (f / depth)^2``."""
    projectors, designs, rel, weights = [], [], [], []
    for s in samples:
        frames = kinematics_for(s.size).frames(s.pose)
        left = s.pose.hand == "left"
        rot = frames.rotation[0]
        mirror = _MIRROR if left else np.ones(3)
        design = np.concatenate(
            [rot[_PARENT_NODES] * mirror, rot[:NUM_KEYPOINTS] * mirror], axis=2
        )  # (21, 3, 6): offset (a, b) in the right hand's local axes
        px = np.column_stack([s.keypoints_px, np.ones(NUM_KEYPOINTS)])
        d = px @ np.linalg.inv(s.K).T @ s.world_from_camera[:3, :3].T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        centre = s.world_from_camera[:3, 3]
        kp = frames.keypoints_m[0]
        depth = np.maximum(np.einsum("kj,kj->k", kp - centre, d), 1e-3)
        focal = float(s.K[0, 0] + s.K[1, 1]) / 2.0
        projectors.append(np.eye(3)[None] - d[:, :, None] * d[:, None, :])
        designs.append(design)
        rel.append(kp - centre)
        weights.append(np.clip(s.confidence, 0.0, 1.0) * (focal / depth) ** 2)
    return np.stack(projectors), np.stack(designs), np.stack(rel), np.stack(weights)


def fit_landmark_model(
    samples: Sequence[LandmarkSample],
    *,
    cauchy_px: float = 8.0,
    rounds: int = 5,
    ridge_samples: float = 1.0,
    source: dict[str, Any] | None = None,
) -> tuple[LandmarkModel, dict[str, Any]]:
    """Fit the offsets to detections of known poses (least squares on the rays, robust).

    ``ridge_samples``: the offsets are pulled towards zero as much as this many typical
    samples pull them (the tips' parent and own frames coincide, so their split is otherwise
    free). Returns the model and the fit's report: per keypoint the RMS
    pixel distance of the landmarks from their rays before and after, RMS and median.
    """
    if not samples:
        raise ConfigError("fitting a landmark model needs at least one sample")
    length = samples[0].size.length_mm
    if any(s.size.length_mm != length for s in samples):
        raise ConfigError("fit a landmark model on samples of one hand size")
    P, A, r, w = _ray_system(samples)
    PA = np.einsum("skij,skjm->skim", P, A)  # (S, 21, 3, 6)
    Pr = np.einsum("skij,skj->ski", P, r)  # (S, 21, 3): the keypoint's miss of its ray
    x = np.zeros((NUM_KEYPOINTS, 6))
    ridge = ridge_samples * float(np.median(w[w > 0]))
    robust = np.ones_like(w)
    for _ in range(rounds):
        wr = w * robust
        lhs = np.einsum("sk,skim,skin->kmn", wr, PA, PA)
        rhs = -np.einsum("sk,skim,ski->km", wr, PA, Pr)
        x = np.linalg.solve(lhs + ridge * np.eye(6)[None], rhs[..., None])[..., 0]
        miss = Pr + np.einsum("skim,km->ski", PA, x)
        err_px = np.sqrt(np.einsum("ski,ski->sk", miss, miss) * w)
        robust = 1.0 / (1.0 + (err_px / cauchy_px) ** 2)
    before = np.sqrt(np.einsum("ski,ski->sk", Pr, Pr) * w)
    after = np.sqrt(np.einsum("ski,ski->sk", miss, miss) * w)
    used = w > 0
    rms_before = np.array([np.sqrt(np.mean(before[used[:, k], k] ** 2)) for k in range(21)])
    rms_after = np.array([np.sqrt(np.mean(after[used[:, k], k] ** 2)) for k in range(21)])
    med_before = np.array([np.median(before[used[:, k], k]) for k in range(21)])
    med_after = np.array([np.median(after[used[:, k], k]) for k in range(21)])
    model = LandmarkModel(x[:, :3], x[:, 3:], length, dict(source or {}))
    report = {
        "samples": len(samples),
        "rms_px_before": np.round(rms_before, 2).tolist(),
        "rms_px_after": np.round(rms_after, 2).tolist(),
        "median_px_before": np.round(med_before, 2).tolist(),
        "median_px_after": np.round(med_after, 2).tolist(),
    }
    return model, report
