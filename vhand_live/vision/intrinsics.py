"""Camera intrinsics of the vision system: ``K`` from a field of view or a calibration file.

Conventions are OpenCV's (RDF): pixel ``(u, v)`` with ``u`` right and ``v`` down, the camera's
``+x`` right, ``+y`` down, ``+z`` forward; ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` maps a
camera-frame point to homogeneous pixels. Pixel centres are at integer coordinates, so the image
centre of a ``w x h`` frame is ``((w - 1) / 2, (h - 1) / 2)``.

Two ways to get ``K``:

- :func:`intrinsics_from_fov`: a frame size and a field of view (square pixels, centred principal
  point, no distortion). Good enough for PnP placement when nothing better is known; a wrong field
  of view scales the hand's distance, not its shape.
- :func:`load_calibration`: a file written by OpenCV calibration (``cv2.FileStorage`` YAML/XML
  with ``camera_matrix``, ``distortion_coefficients``, ``image_width``, ``image_height``) or a JSON
  map ``{"K": 3x3, "size": [w, h], "dist": [k1, k2, p1, p2, k3, ...]}``. A calibration taken at
  another resolution of the same sensor is rescaled with :meth:`CameraIntrinsics.scaled_to`.

The wire carries a pinhole ``K`` only, so keypoints from a distorting lens are undistorted
(:meth:`CameraIntrinsics.undistort_px`) before they are published.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vhand_live.errors import ConfigError
from vhand_live.wire import CameraModel

FloatArray = NDArray[np.float64]

# A typical webcam / phone main camera spans 60-70 degrees horizontally; 60 is used when the
# user gives neither a field of view nor a calibration file (documented in the README).
DEFAULT_HFOV_DEG: Final = 60.0


@dataclass(frozen=True)
class CameraIntrinsics:
    """A calibrated (or assumed) pinhole camera with optional lens distortion.

    Attributes
    ----------
    K : (3, 3) float64 OpenCV intrinsics, pixels.
    size : (width, height) of the frames ``K`` belongs to, pixels.
    dist_coeffs : (k,) OpenCV distortion coefficients (k in 0, 4, 5, 8, 12, 14); empty = none.
    """

    K: FloatArray
    size: tuple[int, int]
    dist_coeffs: FloatArray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        K = np.array(self.K, dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise ConfigError(f"camera K must be a finite 3x3 matrix, got shape {K.shape}")
        if K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1.0 or np.any(K[[1, 2, 2], [0, 0, 1]]):
            raise ConfigError(
                "camera K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, "
                f"got {K.tolist()}"
            )
        w, h = (int(v) for v in self.size)
        if w <= 0 or h <= 0:
            raise ConfigError(f"camera size must be positive [width, height], got {self.size}")
        dist = np.array(self.dist_coeffs, dtype=np.float64).reshape(-1)
        if dist.size not in (0, 4, 5, 8, 12, 14) or not np.all(np.isfinite(dist)):
            raise ConfigError(
                f"distortion needs 4, 5, 8, 12 or 14 finite coefficients, got {dist.size}"
            )
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "size", (w, h))
        object.__setattr__(self, "dist_coeffs", dist)

    @property
    def has_distortion(self) -> bool:
        return bool(self.dist_coeffs.size and np.any(self.dist_coeffs != 0.0))

    def fov_deg(self) -> tuple[float, float]:
        """(horizontal, vertical) field of view in degrees, from ``K`` and ``size``."""
        w, h = self.size
        return (
            math.degrees(2.0 * math.atan(w / (2.0 * self.K[0, 0]))),
            math.degrees(2.0 * math.atan(h / (2.0 * self.K[1, 1]))),
        )

    def scaled_to(self, size: tuple[int, int]) -> CameraIntrinsics:
        """The same camera at another resolution (same sensor, same aspect ratio).

        Raises :class:`ConfigError` when the aspect ratios differ by more than 1 %: a crop, not
        a rescale, which ``K`` alone cannot describe.
        """
        w, h = self.size
        nw, nh = int(size[0]), int(size[1])
        if (nw, nh) == (w, h):
            return self
        sx, sy = nw / w, nh / h
        if abs(sx / sy - 1.0) > 0.01:
            raise ConfigError(
                f"calibration is for {w}x{h} but frames are {nw}x{nh}: a different aspect "
                "ratio (crop) cannot be rescaled; calibrate at this resolution"
            )
        # Pixel centres at integers: u' + 0.5 = s (u + 0.5).
        K = self.K.copy()
        K[0, 0] *= sx
        K[0, 1] *= sx
        K[1, 1] *= sy
        K[0, 2] = sx * (K[0, 2] + 0.5) - 0.5
        K[1, 2] = sy * (K[1, 2] + 0.5) - 0.5
        return CameraIntrinsics(K, (nw, nh), self.dist_coeffs)

    def undistort_px(self, points_px: ArrayLike) -> FloatArray:
        """(n, 2) pixels as an ideal pinhole with the same ``K`` would see them."""
        pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
        if not self.has_distortion:
            return pts.copy()
        import cv2

        out = cv2.undistortPoints(pts.reshape(-1, 1, 2), self.K, self.dist_coeffs, P=self.K)
        return np.asarray(out, dtype=np.float64).reshape(-1, 2)

    def camera_model(self, world_from_camera: FloatArray | None = None) -> CameraModel:
        """The wire form (``camera`` map of ``vhand.observation/1``)."""
        return CameraModel(K=self.K, size=self.size, world_from_camera=world_from_camera)

    def to_json(self) -> dict[str, Any]:
        """The JSON calibration map that :func:`load_calibration` reads."""
        return {"K": self.K.tolist(), "size": list(self.size), "dist": self.dist_coeffs.tolist()}


def intrinsics_from_fov(
    size: tuple[int, int], fov_deg: float = DEFAULT_HFOV_DEG, *, axis: str = "horizontal"
) -> CameraIntrinsics:
    """A distortion-free camera with square pixels and a centred principal point.

    Parameters
    ----------
    size : (width, height) of the frames, pixels.
    fov_deg : the full field of view across ``axis``, degrees, in (0, 180).
    axis : ``"horizontal"`` (across the width), ``"vertical"`` or ``"diagonal"``.
    """
    w, h = int(size[0]), int(size[1])
    if w <= 0 or h <= 0:
        raise ConfigError(f"image size must be positive [width, height], got {size}")
    if not (isinstance(fov_deg, (int, float)) and 0.0 < fov_deg < 180.0):
        raise ConfigError(f"field of view must be in (0, 180) degrees, got {fov_deg!r}")
    extent = {"horizontal": w, "vertical": h, "diagonal": math.hypot(w, h)}.get(axis)
    if extent is None:
        raise ConfigError(
            f"field-of-view axis must be horizontal, vertical or diagonal, got {axis!r}"
        )
    f = extent / (2.0 * math.tan(math.radians(fov_deg) / 2.0))
    K = np.array([[f, 0.0, (w - 1) / 2.0], [0.0, f, (h - 1) / 2.0], [0.0, 0.0, 1.0]])
    return CameraIntrinsics(K, (w, h))


def load_calibration(path: str | Path) -> CameraIntrinsics:
    """Read a camera calibration (JSON, or OpenCV FileStorage ``.yaml``/``.yml``/``.xml``).

    Raises :class:`ConfigError` naming the file and the missing or malformed key.
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"calibration file {str(p)!r} does not exist")
    if p.suffix.lower() == ".json":
        return _load_json_calibration(p)
    if p.suffix.lower() in (".yaml", ".yml", ".xml"):
        return _load_opencv_calibration(p)
    raise ConfigError(
        f"calibration file {str(p)!r}: expected .json, .yaml, .yml or .xml, got {p.suffix!r}"
    )


def _load_json_calibration(p: Path) -> CameraIntrinsics:
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"calibration file {str(p)!r} is not readable JSON: {exc}") from None
    if not isinstance(data, dict) or "K" not in data or "size" not in data:
        raise ConfigError(f"calibration file {str(p)!r} needs keys 'K' (3x3) and 'size' [w, h]")
    try:
        size_raw = data["size"]
        if not (isinstance(size_raw, list) and len(size_raw) == 2):
            raise ValueError(f"size must be [width, height], got {size_raw!r}")
        return CameraIntrinsics(
            np.array(data["K"], dtype=np.float64),
            (int(size_raw[0]), int(size_raw[1])),
            np.array(data.get("dist", []), dtype=np.float64),
        )
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"calibration file {str(p)!r}: {exc}") from None


def _load_opencv_calibration(p: Path) -> CameraIntrinsics:
    import cv2

    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    try:
        if not fs.isOpened():
            raise ConfigError(f"calibration file {str(p)!r} is not an OpenCV FileStorage file")
        K = fs.getNode("camera_matrix").mat()
        if K is None:
            raise ConfigError(f"calibration file {str(p)!r} has no 'camera_matrix' node")
        dist = fs.getNode("distortion_coefficients").mat()
        w, h = fs.getNode("image_width").real(), fs.getNode("image_height").real()
        if not (w > 0 and h > 0):
            raise ConfigError(
                f"calibration file {str(p)!r} needs 'image_width' and 'image_height' nodes"
            )
        return CameraIntrinsics(
            np.asarray(K, dtype=np.float64),
            (round(w), round(h)),
            np.zeros(0) if dist is None else np.asarray(dist, dtype=np.float64).reshape(-1),
        )
    finally:
        fs.release()
