"""MediaPipe Hands as the vision system: frames in, 21 keypoints per hand out.

Uses the ``mediapipe.solutions.hands`` graph, whose palm-detection and hand-landmark models ship
inside the ``mediapipe`` wheel, so it runs with no network access (the newer Tasks API needs a
separately downloaded ``.task`` bundle).

What MediaPipe gives, and what we make of it (Google MediaPipe Hands documentation, as summarised
in ``hand_reference.yaml`` ``keypoints.mediapipe_21``):

- ``multi_hand_landmarks``: ``x, y`` normalised by the frame's width and height. We turn them into
  pixels with OpenCV's convention (pixel centres at integers): ``u = x w - 0.5``.
- ``multi_hand_world_landmarks``: the same 21 points in metres, origin near the hand's centre,
  axes parallel to the camera's. Sent as ``keypoints_m``.
- ``multi_handedness``: "Left"/"Right" and a score. MediaPipe labels hands *as if the frame were
  a mirrored selfie view*, so on a frame from an ordinary camera the label is the opposite of the
  subject's hand. :class:`MediaPipeHands` expects ordinary (non-mirrored) frames and swaps the
  label; a mirrored selfie stream is flipped back before detection by the bridge (``--mirrored``),
  which also keeps the 3D points' chirality that of a real hand.
- No per-landmark confidence: every keypoint gets the hand's score, and keypoints outside the
  frame get 0 (MediaPipe extrapolates them; that is a guess, not a measurement).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vhand_live.errors import ConfigError, DeviceError
from vhand_live.model.dofs import NUM_KEYPOINTS
from vhand_live.model.pose import Hand

FloatArray = NDArray[np.float64]
UInt8Array = NDArray[np.uint8]

# MediaPipe's label on a non-mirrored frame -> the subject's hand.
_UNMIRRORED_HAND: dict[str, Hand] = {"Left": "right", "Right": "left"}


@dataclass(frozen=True)
class HandDetection:
    """One hand found in one frame.

    Attributes
    ----------
    hand : the subject's hand, ``"right"`` or ``"left"`` (MediaPipe's label, un-mirrored).
    score : MediaPipe's handedness score in [0, 1].
    keypoints_px : (21, 2) image keypoints, pixels, MediaPipe order.
    keypoints_m : (21, 3) world landmarks, metres, camera-parallel axes, origin near the hand.
    confidence : (21,) ``score`` for keypoints inside the frame, 0 outside.
    """

    hand: Hand
    score: float
    keypoints_px: FloatArray
    keypoints_m: FloatArray
    confidence: FloatArray


class MediaPipeHands:
    """MediaPipe Hands on BGR frames (OpenCV's channel order) from an ordinary camera.

    Parameters
    ----------
    max_hands : how many hands to look for per frame.
    model_complexity : 0 (lite landmark model) or 1 (full, more accurate, slower).
    min_detection_confidence : palm detector threshold in [0, 1].
    min_tracking_confidence : landmark tracking threshold in [0, 1] (video mode only).
    static_images : True treats every frame on its own (image folders, unrelated frames);
        False tracks hands between frames (video, camera), which is faster.
    """

    def __init__(
        self,
        *,
        max_hands: int = 1,
        model_complexity: int = 1,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        static_images: bool = False,
    ) -> None:
        if model_complexity not in (0, 1):
            raise ConfigError(f"model complexity must be 0 or 1, got {model_complexity!r}")
        if not 1 <= max_hands <= 4:
            raise ConfigError(f"max hands must be 1..4, got {max_hands!r}")
        for name, value in (
            ("min detection confidence", min_detection_confidence),
            ("min tracking confidence", min_tracking_confidence),
        ):
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"{name} must be in [0, 1], got {value!r}")
        try:
            from mediapipe.python.solutions import hands as mp_hands
        except ImportError as exc:
            raise DeviceError(
                "MediaPipe is not installed; install the vision extra: "
                f"pip install 'vhand-live[vision]' ({exc})"
            ) from None
        self._hands: Any = mp_hands.Hands(
            static_image_mode=static_images,
            max_num_hands=max_hands,
            model_complexity=model_complexity,
            min_detection_confidence=min_detection_confidence,
            min_tracking_confidence=min_tracking_confidence,
        )

    def detect(self, image_bgr: UInt8Array) -> list[HandDetection]:
        """Hands in one (H, W, 3) uint8 BGR frame, best handedness score first."""
        import cv2

        if image_bgr.ndim != 3 or image_bgr.shape[2] != 3 or image_bgr.dtype != np.uint8:
            raise ConfigError(
                f"frames must be (H, W, 3) uint8 BGR, got {image_bgr.shape} {image_bgr.dtype}"
            )
        h, w = image_bgr.shape[:2]
        rgb = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2RGB)
        result = self._hands.process(rgb)
        if not result.multi_hand_landmarks:
            return []
        out = []
        for image_lm, world_lm, handedness in zip(
            result.multi_hand_landmarks,
            result.multi_hand_world_landmarks,
            result.multi_handedness,
            strict=True,
        ):
            norm = np.array([(p.x, p.y) for p in image_lm.landmark], dtype=np.float64)
            world = np.array([(p.x, p.y, p.z) for p in world_lm.landmark], dtype=np.float64)
            if norm.shape != (NUM_KEYPOINTS, 2) or world.shape != (NUM_KEYPOINTS, 3):
                continue
            best = handedness.classification[0]
            score = float(best.score)
            px = norm * np.array([w, h]) - 0.5
            inside = np.all((norm >= 0.0) & (norm <= 1.0), axis=1)
            out.append(
                HandDetection(
                    hand=_UNMIRRORED_HAND[best.label],
                    score=score,
                    keypoints_px=px,
                    keypoints_m=world,
                    confidence=np.where(inside, score, 0.0),
                )
            )
        out.sort(key=lambda d: -d.score)
        return out

    def close(self) -> None:
        self._hands.close()

    def __enter__(self) -> MediaPipeHands:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def select_hand(detections: list[HandDetection], hand: str = "any") -> HandDetection | None:
    """The detection to publish: the best-scoring one of ``hand`` ("right", "left" or "any")."""
    if hand not in ("right", "left", "any"):
        raise ConfigError(f"hand must be right, left or any, got {hand!r}")
    for det in detections:
        if hand in ("any", det.hand):
            return det
    return None
