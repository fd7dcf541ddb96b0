"""Dual-quaternion skinning (Kavan et al. 2007): the CPU reference of the vertex shader.

Blending rigid transforms as unit dual quaternions keeps the skin's volume where linear blend
skinning collapses it (the "candy wrapper" of a pronated wrist). ``shaders/skin.vert`` runs the
same arithmetic on the GPU; the tests hold the two equal.

A dual quaternion is stored as 8 numbers ``[rw, rx, ry, rz, dw, dx, dy, dz]``: the rotation
``r`` and the dual part ``d = t r / 2`` with ``t = (0, translation)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vhand_live.model.rotations import matrix_to_quat, quat_multiply

FloatArray = NDArray[np.float64]


def dual_quaternions(transforms: FloatArray) -> FloatArray:
    """(..., 8) unit dual quaternions of rigid (..., 4, 4) transforms."""
    real = matrix_to_quat(transforms[..., :3, :3])
    t = np.zeros(real.shape)
    t[..., 1:] = transforms[..., :3, 3]
    dual = 0.5 * quat_multiply(t, real)
    return np.concatenate([real, dual], axis=-1)


def blend_dual_quaternions(
    dq: FloatArray, joints: NDArray[np.int64], weights: FloatArray
) -> FloatArray:
    """Per-vertex blended, normalised dual quaternions.

    Parameters
    ----------
    dq : (J, 8) per-node dual quaternions.
    joints : (V, 4) node indices; weights : (V, 4), rows summing to 1.

    Returns
    -------
    (V, 8)
    """
    picked = dq[joints]  # (V, 4, 8)
    pivot = picked[:, 0, :4]
    sign = np.where(np.sum(picked[..., :4] * pivot[:, None], axis=-1) < 0, -1.0, 1.0)
    blended = np.sum((weights * sign)[..., None] * picked, axis=1)
    norm = np.linalg.norm(blended[:, :4], axis=1, keepdims=True)
    out: FloatArray = blended / norm
    return out


def apply_dual_quaternions(
    dq: FloatArray, points: FloatArray, normals: FloatArray | None = None
) -> tuple[FloatArray, FloatArray | None]:
    """Transform (V, 3) points (and optionally normals) by per-vertex unit dual quaternions."""
    rw, rv = dq[:, :1], dq[:, 1:4]
    dw, dv = dq[:, 4:5], dq[:, 5:8]
    translation = 2.0 * (rw * dv - dw * rv + np.cross(rv, dv))

    def rotate(v: FloatArray) -> FloatArray:
        c = np.cross(rv, v)
        out: FloatArray = v + 2.0 * rw * c + 2.0 * np.cross(rv, c)
        return out

    moved = rotate(points) + translation
    return moved, (rotate(normals) if normals is not None else None)
