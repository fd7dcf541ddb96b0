"""A detected hand as a ``vhand.observation/1`` message (pure: no sockets, no MediaPipe)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vhand_live.vision.detector import HandDetection
from vhand_live.vision.intrinsics import CameraIntrinsics
from vhand_live.wire import encode_observation

FloatArray = NDArray[np.float64]


def observation_frames(
    detection: HandDetection,
    intrinsics: CameraIntrinsics,
    *,
    seq: int,
    stamp: float,
    world_from_camera: FloatArray | None = None,
    undistorted_px: FloatArray | None = None,
) -> list[bytes]:
    """The ``[b"observation", payload]`` frames for one detected hand.

    Parameters
    ----------
    detection : keypoints from the detector, in the pixels of frames ``intrinsics`` describes.
    intrinsics : the vision camera; a distorting lens's keypoints are undistorted here, since the
        wire's ``camera.K`` is a pinhole.
    seq : message counter (+1 per message).
    stamp : the frame's capture time, seconds since the Unix epoch.
    world_from_camera : (4, 4) the camera's pose in the twin's world (OpenCV axes), when known;
        without it the daemon keeps its movable camera where it is and aligns only ``K``.
    undistorted_px : (21, 2) the detection's keypoints already undistorted by ``intrinsics``
        (a caller that undistorted them for its own use, as the rig's bridge does): sent as
        they are, not undistorted a second time.
    """
    return encode_observation(
        seq=seq,
        stamp=stamp,
        hand=detection.hand,
        keypoints_m=detection.keypoints_m,
        keypoints_px=(
            intrinsics.undistort_px(detection.keypoints_px)
            if undistorted_px is None
            else undistorted_px
        ),
        camera=intrinsics.camera_model(world_from_camera),
        confidence=np.clip(detection.confidence, 0.0, 1.0),
    )
