"""Output-platform step (1) and (2) of vHand 2006, section 5, for one observation.

(1) "Align the coordinate system of vHand's movable camera with that of the analysis system's
camera": :func:`aligned_camera` gives the movable camera the vision camera's ``K`` and image size
and, when the observation carries one, its ``world_from_camera``; otherwise the movable camera
stays where it is, and the hand is placed relative to it.

(2) "Transform vHand's virtual hand such that it matches the position and orientation of the hand
in the analysis system": :func:`place_observation` solves PnP of the fitted pose against the
observation's image keypoints (:func:`~vhand_live.vision.placement.place_hand`) and sets the
pose's root to ``world_from_camera @ camera_from_hand``.

After both, rendering the twin from the aligned camera reproduces the analysis system's view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vhand_live.errors import FitError
from vhand_live.model.pose import HandPose
from vhand_live.model.skeleton import HandSize
from vhand_live.render.camera import Camera
from vhand_live.vision.placement import place_hand, placed_pose, root_keypoints
from vhand_live.wire import CameraModel, Observation

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Placement:
    """A fitted pose placed where the vision camera saw the hand.

    Attributes
    ----------
    pose : the fitted angles with root ``world_from_camera @ camera_from_hand``.
    camera_from_hand : (4, 4) the hand's root frame in the OpenCV camera frame.
    world_from_camera : (4, 4) the vision camera in the twin's world.
    reprojection_error_px : RMS pixel distance of the placed model from the image keypoints.
    """

    pose: HandPose
    camera_from_hand: FloatArray
    world_from_camera: FloatArray
    reprojection_error_px: float


def aligned_camera(vision: CameraModel, movable: Camera) -> Camera:
    """A copy of ``movable`` with the vision camera's intrinsics, size and (if known) pose.

    The renderer's :class:`~vhand_live.render.camera.Camera` has square pixels and no skew, so a
    calibration with ``fx != fy`` is drawn with their mean (sub-percent for real cameras); the
    principal point is kept exactly.
    """
    K = np.asarray(vision.K, dtype=np.float64)
    f = float(K[0, 0] + K[1, 1]) / 2.0
    square = np.array([[f, 0.0, K[0, 2]], [0.0, f, K[1, 2]], [0.0, 0.0, 1.0]])
    pose = (
        movable.world_from_camera if vision.world_from_camera is None else vision.world_from_camera
    )
    entry = movable.to_dict()
    entry.update(
        {
            "K": square.tolist(),
            "size": list(vision.size),
            "world_from_camera": np.asarray(pose).tolist(),
        }
    )
    # The stored look-at point belongs to the old pose; let from_dict derive a fresh one.
    entry.pop("look_at_m", None)
    entry.pop("fov_y_deg", None)
    return Camera.from_dict(entry)


def place_observation(
    fitted: HandPose,
    observation: Observation,
    world_from_camera: FloatArray,
    *,
    size: str | HandSize | None = None,
) -> Placement:
    """Place a fitted pose in the world from the observation's image keypoints.

    Parameters
    ----------
    fitted : the constrained fit of the observation (only its angles are used).
    observation : with ``keypoints_px`` and ``camera``.
    world_from_camera : (4, 4) pose of the vision camera in the world (the aligned movable
        camera's, or the observation's own ``camera.world_from_camera``).
    size : hand size preset of the fitted model.

    Raises
    ------
    FitError
        The observation has no image keypoints, or PnP failed.
    """
    if observation.keypoints_px is None or observation.camera is None:
        raise FitError("placing the hand needs keypoints_px and a camera in the observation")
    camera_from_hand, err = place_hand(
        root_keypoints(fitted, size),
        observation.keypoints_px,
        observation.camera.K,
        confidence=observation.confidence,
    )
    return Placement(
        pose=placed_pose(fitted, camera_from_hand, world_from_camera),
        camera_from_hand=camera_from_hand,
        world_from_camera=np.asarray(world_from_camera, dtype=np.float64),
        reprojection_error_px=err,
    )
