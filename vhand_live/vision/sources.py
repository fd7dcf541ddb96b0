"""Frames for the vision system: a video file, a folder of images, one image, or a camera.

:func:`open_frames` picks the kind from the text the user typed: a whole number is a camera index,
a folder is read in file-name order, a file with an image extension is one frame, any other file
is a video. Every frame carries its index, a time on the source's clock (video timestamps; the
folder's nominal rate; the monotonic clock for a camera) and a name for output files.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from vhand_live.errors import ConfigError, DeviceError

UInt8Array = NDArray[np.uint8]
IMAGE_EXTENSIONS: Final = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


@dataclass(frozen=True)
class Frame:
    """One input frame.

    Attributes
    ----------
    index : 0, 1, 2, ... in reading order.
    time_s : seconds since the source's first frame.
    image_bgr : (H, W, 3) uint8, OpenCV channel order.
    name : a file-name stem for outputs (the image's own stem, or ``frame_000123``).
    """

    index: int
    time_s: float
    image_bgr: UInt8Array
    name: str


@dataclass(frozen=True)
class FrameSource:
    """An opened source: its kind, the path or index, and the frame iterator."""

    kind: str  # "camera", "folder", "image" or "video"
    location: str
    fps: float
    frames: Iterator[Frame]
    output_dir: Path | None  # where overlays go "next to the recording"; None for a camera


def open_frames(spec: str, *, fps: float = 30.0, limit: int | None = None) -> FrameSource:
    """Open a frame source from a camera index, a folder, an image or a video path.

    Parameters
    ----------
    spec : ``"0"`` (camera index), ``"shots/"`` (image folder), ``"hand.jpg"``, ``"clip.mp4"``.
    fps : the nominal rate of an image folder (its frames' ``time_s``).
    limit : stop after this many frames.

    Raises
    ------
    ConfigError
        The path does not exist, the folder has no images, the file is not readable.
    DeviceError
        The camera could not be opened.
    """
    if fps <= 0:
        raise ConfigError(f"frame rate must be > 0, got {fps!r}")
    if limit is not None and limit < 1:
        raise ConfigError(f"frame limit must be >= 1, got {limit!r}")
    kind = source_kind(spec)
    if kind == "camera":
        return _camera(int(spec), limit)
    path = Path(spec)
    if kind == "folder":
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS)
        if not files:
            raise ConfigError(
                f"image folder {spec!r} has no images ({', '.join(IMAGE_EXTENSIONS)})"
            )
        return FrameSource("folder", spec, fps, _images(files, fps, limit), path)
    if not path.is_file():
        raise ConfigError(
            f"input {spec!r} is neither a camera index, a folder, an image nor a video file"
        )
    if kind == "image":
        return FrameSource("image", spec, fps, _images([path], fps, limit), path.parent)
    return _video(path, limit)


def source_kind(spec: str) -> str:
    """What :func:`open_frames` makes of ``spec`` (``camera``, ``folder``, ``image`` or
    ``video``), without opening it: a process that hands the source to another one decides
    with it how to detect (a camera cannot be opened twice)."""
    if spec.strip().isdigit():
        return "camera"
    path = Path(spec)
    if path.is_dir():
        return "folder"
    return "image" if path.suffix.lower() in IMAGE_EXTENSIONS else "video"


def read_image(path: Path) -> UInt8Array:
    """A BGR uint8 image from a file; :class:`ConfigError` when it cannot be decoded."""
    import cv2

    # imdecode instead of imread: imread cannot open non-ASCII paths on every platform.
    data = np.fromfile(str(path), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        raise ConfigError(f"cannot decode image {str(path)!r}")
    return np.asarray(image, dtype=np.uint8)


def _images(files: list[Path], fps: float, limit: int | None) -> Iterator[Frame]:
    for i, p in enumerate(files):
        if limit is not None and i >= limit:
            return
        yield Frame(i, i / fps, read_image(p), p.stem)


def _video(path: Path, limit: int | None) -> FrameSource:
    import cv2

    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        cap.release()
        raise ConfigError(f"cannot open video {str(path)!r} (not a video OpenCV can decode)")
    fps = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0

    def frames() -> Iterator[Frame]:
        try:
            i = 0
            while limit is None or i < limit:
                ok, image = cap.read()
                if not ok:
                    return
                msec = float(cap.get(cv2.CAP_PROP_POS_MSEC))
                t = msec / 1000.0 if msec > 0 or i == 0 else i / fps
                yield Frame(i, t, np.asarray(image, dtype=np.uint8), f"{path.stem}_{i:06d}")
                i += 1
        finally:
            cap.release()

    return FrameSource("video", str(path), fps, frames(), path.parent)


def _camera(index: int, limit: int | None) -> FrameSource:
    import cv2

    cap: Any = cv2.VideoCapture(index)
    if not cap.isOpened():
        cap.release()
        raise DeviceError(f"cannot open camera {index} (no such device, or it is in use)")
    fps = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0

    def frames() -> Iterator[Frame]:
        t0 = time.monotonic()
        try:
            i = 0
            while limit is None or i < limit:
                ok, image = cap.read()
                if not ok:
                    raise DeviceError(f"camera {index} stopped delivering frames")
                yield Frame(i, time.monotonic() - t0, np.asarray(image), f"frame_{i:06d}")
                i += 1
        finally:
            cap.release()

    return FrameSource("camera", str(index), fps, frames(), None)
