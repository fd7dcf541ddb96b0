"""The twin drawn over the vision system's frame, and writers for the result.

Two styles:

- ``wireframe``: the placed model's 21 keypoints projected with the vision camera's ``K`` and
  joined along the hand's bones (OpenCV drawing only; works without OpenGL).
- ``translucent``: the renderer's image of the twin from the aligned camera, blended over the
  frame where the twin's mask is set.

:func:`side_by_side` puts the input (with MediaPipe's landmarks) next to the twin, for the window
and for videos. Images are BGR uint8 throughout, OpenCV's order.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from vhand_live.errors import ConfigError, RecordingError
from vhand_live.model.dofs import KEYPOINT_PARENTS

FloatArray = NDArray[np.float64]
UInt8Array = NDArray[np.uint8]
BoolArray = NDArray[np.bool_]

OVERLAY_STYLES: Final = ("wireframe", "translucent")
TWIN_COLOR_BGR: Final = (60, 200, 255)  # the twin: amber
VISION_COLOR_BGR: Final = (80, 220, 80)  # what the vision system saw: green


def draw_skeleton(
    image_bgr: UInt8Array,
    keypoints_px: FloatArray,
    color_bgr: tuple[int, int, int] = TWIN_COLOR_BGR,
    thickness: int = 2,
) -> UInt8Array:
    """A copy of ``image_bgr`` with the 21 keypoints (21, 2) joined along the hand's bones."""
    import cv2

    out = image_bgr.copy()
    if not np.all(np.isfinite(keypoints_px)):
        return out
    # Sub-pixel drawing: cv2 takes fixed-point coordinates with `shift` fractional bits.
    shift = 4
    pts = np.round((keypoints_px + 0.0) * (1 << shift)).astype(np.int64)
    for child, parent in enumerate(KEYPOINT_PARENTS):
        if parent >= 0:
            p, c = pts[parent], pts[child]
            cv2.line(
                out,
                (int(p[0]), int(p[1])),
                (int(c[0]), int(c[1])),
                color_bgr,
                thickness,
                cv2.LINE_AA,
                shift,
            )
    for p in pts:
        cv2.circle(
            out, (int(p[0]), int(p[1])), (thickness + 1) << shift, color_bgr, -1, cv2.LINE_AA, shift
        )
    return out


def blend_twin(
    image_bgr: UInt8Array, twin_rgb: UInt8Array, mask: BoolArray, alpha: float = 0.6
) -> UInt8Array:
    """``image_bgr`` with the rendered twin (RGB, same size) blended in where ``mask`` is set."""
    if twin_rgb.shape[:2] != image_bgr.shape[:2] or mask.shape != image_bgr.shape[:2]:
        raise ConfigError(
            f"twin render {twin_rgb.shape[:2]} / mask {mask.shape} must match the frame "
            f"{image_bgr.shape[:2]}"
        )
    if not 0.0 <= alpha <= 1.0:
        raise ConfigError(f"overlay alpha must be in [0, 1], got {alpha!r}")
    out = image_bgr.astype(np.float32)
    twin_bgr = twin_rgb[..., ::-1].astype(np.float32)
    out[mask] = (1.0 - alpha) * out[mask] + alpha * twin_bgr[mask]
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def side_by_side(left_bgr: UInt8Array, right_bgr: UInt8Array) -> UInt8Array:
    """The two images next to each other, the right one scaled to the left one's height."""
    import cv2

    h = left_bgr.shape[0]
    if right_bgr.shape[0] != h:
        w = max(1, round(right_bgr.shape[1] * h / right_bgr.shape[0]))
        right_bgr = np.asarray(
            cv2.resize(right_bgr, (w, h), interpolation=cv2.INTER_AREA), dtype=np.uint8
        )
    return np.ascontiguousarray(np.concatenate([left_bgr, right_bgr], axis=1))


def label(image_bgr: UInt8Array, text: str) -> UInt8Array:
    """A copy with a short status line in the top-left corner."""
    import cv2

    out = image_bgr.copy()
    cv2.putText(out, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return out


class OverlayWriter:
    """Writes overlay frames as ``<name>_overlay.png`` images or one ``<stem>_overlay.avi`` video.

    Parameters
    ----------
    out_dir : the folder (created if missing); by default the input's own folder, so overlays
        sit "next to the recording".
    kind : ``"images"`` or ``"video"`` (Motion-JPEG AVI: every OpenCV build can write it).
    stem : the video's file-name stem.
    fps : the video's frame rate.
    """

    def __init__(
        self, out_dir: Path, kind: str = "images", stem: str = "vision", fps: float = 30.0
    ):
        if kind not in ("images", "video"):
            raise ConfigError(f"overlay output must be 'images' or 'video', got {kind!r}")
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RecordingError(f"cannot create overlay folder {str(out_dir)!r}: {exc}") from None
        self.out_dir = out_dir
        self.kind = kind
        self.stem = stem
        self.fps = fps
        self._video: Any = None
        self.written: list[Path] = []

    def write(self, image_bgr: UInt8Array, name: str) -> None:
        import cv2

        if self.kind == "images":
            path = self.out_dir / f"{name}_overlay.png"
            if not cv2.imwrite(str(path), image_bgr):
                raise RecordingError(f"cannot write overlay image {str(path)!r}")
            self.written.append(path)
            return
        if self._video is None:
            path = self.out_dir / f"{self.stem}_overlay.avi"
            h, w = image_bgr.shape[:2]
            self._video = cv2.VideoWriter(
                str(path), cv2.VideoWriter.fourcc(*"MJPG"), self.fps, (w, h)
            )
            if not self._video.isOpened():
                raise RecordingError(f"cannot open overlay video {str(path)!r} for writing")
            self.written.append(path)
        self._video.write(image_bgr)

    def close(self) -> None:
        if self._video is not None:
            self._video.release()
            self._video = None
