"""The learned pose prior in the one-view fit (``ObservationFitter(one_view_pose_prior_mm=...)``):
synthetic views of plausible hands whose depth one camera cannot see."""

from __future__ import annotations

import numpy as np
import pytest

from vhand_live.db.builtins import builtin_gestures
from vhand_live.errors import ConfigError
from vhand_live.fitting.pose_prior import shipped_pose_prior
from vhand_live.model import HandPose, kinematics_for
from vhand_live.render.camera import CameraRig
from vhand_live.vision.fitting import ONE_VIEW_POSE_PRIOR_MM, CameraView, ObservationFitter
from vhand_live.vision.landmarks import LandmarkModel
from vhand_live.vision.rig import Rig

RIG = Rig.from_entries(CameraRig.default().rig_cameras())
# handshapes the shipped prior was made from (none of the closed loop's test gestures)
SHAPES = ("asl-letters/D", "asl-letters/E", "asl-letters/F", "asl-letters/K", "asl-numbers/3")


def one_view(pose: HandPose, seed: int) -> tuple[CameraView, np.ndarray]:
    """Camera 0's pixels of ``pose`` (2 px noise) and world landmarks as MediaPipe's err: the
    farther from the wrist, the more they are bent toward the lens."""
    kp = kinematics_for().keypoints(pose)[0]
    cam = RIG.cameras[0]
    camera_from_world = np.linalg.inv(cam.world_from_camera)
    pc = kp @ camera_from_world[:3, :3].T + camera_from_world[:3, 3]
    rng = np.random.default_rng(seed)
    px = (pc @ cam.K.T)[:, :2] / pc[:, 2:3] + rng.normal(0, 2.0, (21, 2))
    toward_lens = cam.world_from_camera[:3, 2]
    landmarks = kp - toward_lens * (0.4 * np.linalg.norm(kp - kp[0], axis=1))[:, None]
    return CameraView(px, cam.K, cam.world_from_camera, np.ones(21)), landmarks


def test_the_prior_brings_one_view_fits_of_plausible_hands_nearer_the_truth() -> None:
    poses = {f"{g}/{n}": p for g, n, p, _ in builtin_gestures()}
    errors: dict[float, list[float]] = {0.0: [], 2.5: []}
    for seed, name in enumerate(SHAPES):
        angles = poses[name].angles_deg.copy()
        angles[:, 21:] = 0.0
        truth = HandPose(angles, np.array([[0.0, 0.02, 0.0]]), np.array([[1.0, 0, 0, 0]]))
        view, landmarks = one_view(truth, seed)
        for weight_mm, found in errors.items():
            fitter = ObservationFitter(
                size="male-p50", landmarks=LandmarkModel.zero(), one_view_pose_prior_mm=weight_mm
            )
            fitted = fitter.fit_one_view(view, "right", landmarks_m=landmarks)
            d = fitted.pose.angles_deg[0, :21] - truth.angles_deg[0, :21]
            found.append(float(np.sqrt(np.mean(d**2))))
    # (measured: 8.4 -> 6.6 deg mean, every shape nearer)
    assert np.mean(errors[2.5]) < 0.9 * np.mean(errors[0.0])
    assert all(a <= b for a, b in zip(errors[2.5], errors[0.0], strict=True))


def test_the_prior_does_not_worsen_one_view_fits_of_the_gestures_it_left_out() -> None:
    """The held-out check of the test above: the built-in one-hand gestures the shipped prior
    was made without (its ``source["gestures_left_out"]``: the closed loop's test gestures and
    every gesture within a few degrees of one), one of each handshape (15; the two-handed
    signs' hands are these letters' handshapes), each with three draws of pixel noise. Seen by
    camera 0 alone, the fits with the shipped weight are on average no farther from the truth
    than without the prior: its gain on its own handshapes is not bought with a loss on
    others. Only "not worse" is asserted: measured 6.24 -> 6.17 deg mean, and 0.97 to 1.00 of
    the no-prior mean over other noise draws; the prior brings the curled shapes nearer (S,
    the fist: 9.5 -> 7.8 deg) and the flat ones farther (B: 1.8 -> 4.6 deg)."""
    left_out = set(shipped_pose_prior().source["gestures_left_out"])
    shapes: list[np.ndarray] = []
    for group, name, pose, _ in builtin_gestures():
        angles = pose.angles_deg[0]
        if f"{group}/{name}" in left_out and not any(np.allclose(angles, s) for s in shapes):
            shapes.append(angles)
    assert len(shapes) >= 10  # (the file's list is read, not an empty one)
    errors: dict[float, list[float]] = {0.0: [], ONE_VIEW_POSE_PRIOR_MM: []}
    draws = 3
    for k, shape in enumerate(shapes):
        angles = shape[None].copy()
        angles[:, 21:] = 0.0
        truth = HandPose(angles, np.array([[0.0, 0.02, 0.0]]), np.array([[1.0, 0, 0, 0]]))
        for draw in range(draws):
            view, landmarks = one_view(truth, draws * k + draw)
            for weight_mm, found in errors.items():
                fitter = ObservationFitter(
                    size="male-p50",
                    landmarks=LandmarkModel.zero(),
                    one_view_pose_prior_mm=weight_mm,
                )
                fitted = fitter.fit_one_view(view, "right", landmarks_m=landmarks)
                d = fitted.pose.angles_deg[0, :21] - truth.angles_deg[0, :21]
                found.append(float(np.sqrt(np.mean(d**2))))
    assert np.mean(errors[ONE_VIEW_POSE_PRIOR_MM]) <= np.mean(errors[0.0])


def test_the_daemon_and_the_fitter_default_to_the_same_weight() -> None:
    from vhand_live.daemon.config import SourceConfig

    assert SourceConfig().one_view_pose_prior_mm == ONE_VIEW_POSE_PRIOR_MM > 0


def test_a_bad_weight_is_refused_when_the_fitter_is_made() -> None:
    for bad in (-1.0, float("nan")):
        with pytest.raises(ConfigError, match="pose prior weight"):
            ObservationFitter(one_view_pose_prior_mm=bad)
