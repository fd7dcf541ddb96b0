"""Ground truth of one frame: keypoints in the world, in each camera, in pixels, with visibility.

Pure functions on arrays. Two projections are provided so that a recording can be checked
against either set of saved matrices:

- OpenCV: ``x_cam = camera_from_world @ x_world`` (``+x`` right, ``+y`` down, ``+z`` forward),
  ``[u, v, 1] ~ K @ x_cam``; pixel ``(0, 0)`` is the *centre* of the top-left pixel.
- OpenGL: ``clip = projection @ modelview @ x_world``, ``ndc = clip[:3] / clip[3]``, and the
  viewport maps ``ndc_x = -1`` to the left *edge* of the image and ``ndc_y = +1`` to its top edge,
  so ``u = (ndc_x + 1) / 2 * W - 0.5`` and ``v = (1 - ndc_y) / 2 * H - 0.5`` in the same
  pixel-centre convention as OpenCV.

Visibility (the rule the manifest names ``"depth"``): a keypoint is visible when its projection
falls inside the image, it lies in front of the camera, and the rendered depth at its nearest
pixel is background or no more than ``tolerance_m`` in front of the keypoint. Keypoints are joint
centres, so the skin the camera sees is about half a bone thickness in front of them; the
tolerance per keypoint is the thickness of the bone it sits on (one full diameter, from
``HandSkeleton.thickness_m``) plus a 3 mm margin for depth quantisation and mesh tessellation.
A finger in front is at least one more bone diameter nearer, which the test separates. Without a
depth buffer the rule degrades to ``"bounds"`` (inside the image and in front of the camera).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vhand_live.model.skeleton import HandSkeleton

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
VISIBILITY_MARGIN_M = 0.003


def project_opencv(
    points_world_m: FloatArray, K: FloatArray, world_from_camera: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Project ``(N, 3)`` world points with OpenCV intrinsics and extrinsics.

    Returns
    -------
    pixels : (N, 2) ``u, v`` in pixels (pixel-centre convention).
    points_camera_m : (N, 3) the points in the camera frame (OpenCV axes), metres.
    """
    pts = np.asarray(points_world_m, np.float64)
    w2c = np.linalg.inv(np.asarray(world_from_camera, np.float64))
    cam = pts @ w2c[:3, :3].T + w2c[:3, 3]
    hom = cam @ np.asarray(K, np.float64).T
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        pixels = hom[:, :2] / hom[:, 2:3]
    return pixels, cam


def project_opengl(
    points_world_m: FloatArray,
    projection: FloatArray,
    modelview: FloatArray,
    size: tuple[int, int],
) -> tuple[FloatArray, FloatArray]:
    """Project ``(N, 3)`` world points with an OpenGL projection/modelview pair.

    Returns
    -------
    pixels : (N, 2) ``u, v`` in pixels (pixel-centre convention, ``v`` down).
    depth_m : (N,) distance along the viewing axis (``-z_eye``), metres.
    """
    width, height = size
    pts = np.asarray(points_world_m, np.float64)
    hom = np.concatenate([pts, np.ones((pts.shape[0], 1))], axis=1)
    eye = hom @ np.asarray(modelview, np.float64).T
    clip = eye @ np.asarray(projection, np.float64).T
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ndc = clip[:, :3] / clip[:, 3:4]
    u = (ndc[:, 0] + 1.0) * 0.5 * width - 0.5
    v = (1.0 - ndc[:, 1]) * 0.5 * height - 0.5
    return np.stack([u, v], axis=1), -eye[:, 2]


def keypoint_tolerance_m(skeleton: HandSkeleton) -> FloatArray:
    """(21,) occlusion tolerance per keypoint: the thickness of its bone plus a margin.

    Keypoint ``1 + 4 d + j`` (digit ``d``, joint ``j`` = 0..3) sits at the start of segment ``j``
    (the tip, ``j = 3``, at the end of the distal segment); the wrist sits inside the palm, whose
    thickness is taken as the thickest bone's.
    """
    thick = np.asarray(skeleton.thickness_m, np.float64)
    tol = np.empty(21)
    tol[0] = float(thick.max())
    for d in range(5):
        for j in range(4):
            tol[1 + 4 * d + j] = thick[d, min(j, 2)]
    return tol + VISIBILITY_MARGIN_M


def nearest_pixels(
    pixels: FloatArray, size: tuple[int, int]
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(N,) columns and (N,) rows of the pixels nearest to projections, clamped to the image
    (non-finite projections give pixel 0): where :func:`visibility` reads the rendered depth."""
    width, height = size
    finite = np.all(np.isfinite(pixels), axis=1)
    u = np.where(finite, pixels[:, 0], -1.0)
    v = np.where(finite, pixels[:, 1], -1.0)
    col = np.clip(np.rint(u).astype(np.int64), 0, width - 1)
    row = np.clip(np.rint(v).astype(np.int64), 0, height - 1)
    return col, row


def visibility(
    pixels: FloatArray,
    depth_m: FloatArray,
    size: tuple[int, int],
    depth_buffer_m: NDArray[np.floating] | None = None,
    tolerance_m: FloatArray | float = 0.0,
    surface_m: NDArray[np.floating] | None = None,
) -> BoolArray:
    """(N,) visibility of projected points (the rule in the module docstring).

    Parameters
    ----------
    pixels : (N, 2) projections, pixel-centre convention.
    depth_m : (N,) the points' depth along the optical axis.
    size : image ``(width, height)``.
    depth_buffer_m : (H, W) rendered depth, metres; 0, inf or NaN where no surface. ``None``
        (and no ``surface_m``) uses the bounds-only rule.
    tolerance_m : scalar or (N,) how far a surface may lie in front of a point that is visible.
    surface_m : (N,) the rendered depth already read at :func:`nearest_pixels`, instead of a
        whole ``depth_buffer_m``.
    """
    width, height = size
    finite = np.all(np.isfinite(pixels), axis=1) & np.isfinite(depth_m)
    u = np.where(finite, pixels[:, 0], -1.0)
    v = np.where(finite, pixels[:, 1], -1.0)
    inside = finite & (depth_m > 0) & (u > -0.5) & (u < width - 0.5) & (v > -0.5)
    inside &= v < height - 0.5
    if surface_m is not None:
        surface = np.asarray(surface_m, np.float64).reshape(-1)
    elif depth_buffer_m is not None:
        col, row = nearest_pixels(pixels, size)
        surface = np.asarray(depth_buffer_m)[row, col].astype(np.float64)
    else:
        return inside
    background = ~np.isfinite(surface) | (surface <= 0)
    unoccluded = background | (depth_m - surface <= tolerance_m)
    return inside & unoccluded
