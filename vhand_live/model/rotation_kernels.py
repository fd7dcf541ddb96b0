"""numba kernels of the rotation conversions: the one coding of quaternion <-> matrix.

The kernels that need a rotation (forward kinematics, the keypoint fitter) call the one-rotation
kernels (``*_into``) directly; :func:`vhand_live.model.rotations.quat_to_matrix` and
:func:`~vhand_live.model.rotations.matrix_to_quat` loop over them in a batch. They live apart
from :mod:`vhand_live.model.rotations` so that importing the rotation helpers (as the skeleton,
the database and ``vhand --help`` do) does not import numba.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from vhand_live.kernel_cache import guard_kernel_cache

guard_kernel_cache()  # before any kernel of this module loads from numba's cache

FloatArray = NDArray[np.float64]


@numba.njit(cache=True, inline="always")
def quat_to_matrix_into(w: float, x: float, y: float, z: float, out: FloatArray) -> None:
    """``out`` (3, 3) = the rotation of the unit quaternion ``(w, x, y, z)`` (not normalised
    here). The one coding of the conversion: the batched ``rotations.quat_to_matrix`` and the
    numba kernels (forward kinematics, the keypoint fitter) all call it."""
    out[0, 0] = 1 - 2 * (y * y + z * z)
    out[0, 1] = 2 * (x * y - w * z)
    out[0, 2] = 2 * (x * z + w * y)
    out[1, 0] = 2 * (x * y + w * z)
    out[1, 1] = 1 - 2 * (x * x + z * z)
    out[1, 2] = 2 * (y * z - w * x)
    out[2, 0] = 2 * (x * z - w * y)
    out[2, 1] = 2 * (y * z + w * x)
    out[2, 2] = 1 - 2 * (x * x + y * y)


@numba.njit(cache=True)
def matrix_to_quat_into(m: FloatArray, out: FloatArray) -> None:
    """``out`` (4,) = the unit quaternion ``[w, x, y, z]`` of the rotation ``m`` (3, 3).

    Shepperd's method: the branch of the largest of (trace, diagonal) keeps the division well
    conditioned. The sign is the branch's (its own component positive), not canonical; the
    batched :func:`~vhand_live.model.rotations.matrix_to_quat` makes ``w >= 0``.
    """
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr >= max(m[0, 0], m[1, 1], m[2, 2]):
        s = np.sqrt(1.0 + tr) * 2
        out[0] = 0.25 * s
        out[1] = (m[2, 1] - m[1, 2]) / s
        out[2] = (m[0, 2] - m[2, 0]) / s
        out[3] = (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        out[0] = (m[2, 1] - m[1, 2]) / s
        out[1] = 0.25 * s
        out[2] = (m[0, 1] + m[1, 0]) / s
        out[3] = (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] >= m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        out[0] = (m[0, 2] - m[2, 0]) / s
        out[1] = (m[0, 1] + m[1, 0]) / s
        out[2] = 0.25 * s
        out[3] = (m[1, 2] + m[2, 1]) / s
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        out[0] = (m[1, 0] - m[0, 1]) / s
        out[1] = (m[0, 2] + m[2, 0]) / s
        out[2] = (m[1, 2] + m[2, 1]) / s
        out[3] = 0.25 * s
    n = np.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2] + out[3] * out[3])
    for i in range(4):
        out[i] /= n


@numba.njit(cache=True)
def quat_to_matrix_batch(q: FloatArray, out: FloatArray) -> None:
    for k in range(q.shape[0]):
        w, x, y, z = q[k, 0], q[k, 1], q[k, 2], q[k, 3]
        n = np.sqrt(w * w + x * x + y * y + z * z)
        quat_to_matrix_into(w / n, x / n, y / n, z / n, out[k])


@numba.njit(cache=True)
def matrix_to_quat_batch(m: FloatArray, out: FloatArray) -> None:
    for k in range(m.shape[0]):
        matrix_to_quat_into(m[k], out[k])
        if out[k, 0] < 0:
            for i in range(4):
                out[k, i] = -out[k, i]
