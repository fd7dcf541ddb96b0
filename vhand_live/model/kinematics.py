"""Forward kinematics, vectorised over a batch of poses.

The chain (right hand, frames in :mod:`vhand_live.model.skeleton`)::

    world_from_forearm = root
    forearm_from_wrist = Ry(-wrist_rot) Rx(wrist_flex) Rz(wrist_dev)
    wrist_from_base_d  = T(base_offset_d) pre_d Rz(a1) Rx(f1) post_d
    base_from_mid_d    = T(0, l0, 0) Rz(a2) Rx(f2)
    mid_from_end_d     = T(0, l1, 0) Rx(f3);   tip = end + (0, l2, 0)

with, for fingers, ``a1 = sign * mcp_abd, f1 = mcp_flex, a2 = 0, f2 = pip, f3 = dip`` and for the
thumb ``a1 = cmc_flex, f1 = cmc_abd, a2 = mcp_abd, f2 = mcp_flex, f3 = ip_flex``. A left hand is
the same chain reflected through the forearm frame's ``x = 0`` plane.

The kernels are compiled with numba: the single-pose call must fit in the live loop's budget
(tens of microseconds) and the batched call feeds dataset generation at millions of poses/s.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numba
import numpy as np
from numpy.typing import NDArray

from vhand_live.model.dofs import NUM_KEYPOINTS
from vhand_live.model.pose import HandPose
from vhand_live.model.skeleton import ABDUCTION_SIGN, HandSize, HandSkeleton

FloatArray = NDArray[np.float64]

NUM_NODES = 22  # 21 keypoints (MediaPipe order) + the forearm's proximal end
FOREARM_NODE = 21
_ABD_SIGN = np.array(ABDUCTION_SIGN)

# The 3x3 helpers below (``_rz_rx``, ``_mul``, ``_quat_to_matrix``) are also the building blocks
# of the keypoint fitter's kernels (:mod:`vhand_live.constraints._fit_kernels`), which run the
# same chain: one definition keeps the two models equal to the bit.


@numba.njit(cache=True, fastmath=False, inline="always")
def _rz_rx(a: float, f: float, out: FloatArray) -> None:
    ca, sa, cf, sf = np.cos(a), np.sin(a), np.cos(f), np.sin(f)
    out[0, 0] = ca
    out[0, 1] = -sa * cf
    out[0, 2] = sa * sf
    out[1, 0] = sa
    out[1, 1] = ca * cf
    out[1, 2] = -ca * sf
    out[2, 0] = 0.0
    out[2, 1] = sf
    out[2, 2] = cf


@numba.njit(cache=True, inline="always")
def _mul(a: FloatArray, b: FloatArray, out: FloatArray) -> None:
    for r in range(3):
        for c in range(3):
            out[r, c] = a[r, 0] * b[0, c] + a[r, 1] * b[1, c] + a[r, 2] * b[2, c]


@numba.njit(cache=True, inline="always")
def _quat_to_matrix(w: float, x: float, y: float, z: float, out: FloatArray) -> None:
    """``out`` (3, 3) = the rotation of the unit quaternion ``(w, x, y, z)``."""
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
def _fk_one(
    ang: FloatArray,
    root_pos: FloatArray,
    quat: FloatArray,
    mirror: bool,
    base_offset: FloatArray,
    base_pre: FloatArray,
    base_post: FloatArray,
    seg: FloatArray,
    abd_sign: FloatArray,
    forearm_len: float,
    out_pos: FloatArray,
    out_rot: FloatArray,
) -> None:
    deg = np.pi / 180.0
    # One workspace per pose: allocation inside the kernel dominates its cost otherwise.
    ws = np.empty((8, 3, 3))
    root, tmp, tmp2, ry, rx, rz, wrist, rb = ws[0], ws[1], ws[2], ws[3], ws[4], ws[5], ws[6], ws[7]
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    n = np.sqrt(w * w + x * x + y * y + z * z)
    _quat_to_matrix(w / n, x / n, y / n, z / n, root)

    # Local (forearm-frame, right-hand) frames are built in the output arrays, then placed.
    loc_pos, loc_rot = out_pos, out_rot
    # wrist: Ry(-rot) Rx(flex) Rz(dev)
    ry[:, :] = 0.0
    r = -ang[23] * deg
    ry[0, 0] = np.cos(r)
    ry[0, 2] = np.sin(r)
    ry[1, 1] = 1.0
    ry[2, 0] = -np.sin(r)
    ry[2, 2] = np.cos(r)
    _rz_rx(0.0, ang[21] * deg, rx)
    _rz_rx(ang[22] * deg, 0.0, rz)
    _mul(ry, rx, tmp)
    _mul(tmp, rz, wrist)
    loc_rot[0] = wrist
    loc_pos[0, :] = 0.0
    loc_rot[FOREARM_NODE] = 0.0
    for i in range(3):
        loc_rot[FOREARM_NODE, i, i] = 1.0
    loc_pos[FOREARM_NODE, :] = 0.0
    loc_pos[FOREARM_NODE, 1] = -forearm_len

    for dg in range(5):
        if dg == 0:
            a1, f1 = ang[0], ang[1]
            a2, f2, f3 = ang[3], ang[2], ang[4]
        else:
            k = 5 + 4 * (dg - 1)
            a1, f1 = abd_sign[dg - 1] * ang[k + 1], ang[k]
            a2, f2, f3 = 0.0, ang[k + 2], ang[k + 3]
        node = 1 + 4 * dg
        # base joint
        _mul(wrist, base_pre[dg], tmp)
        _rz_rx(a1 * deg, f1 * deg, tmp2)
        _mul(tmp, tmp2, rb)
        _mul(rb, base_post[dg], loc_rot[node])
        rb = loc_rot[node]
        for i in range(3):
            loc_pos[node, i] = (
                wrist[i, 0] * base_offset[dg, 0]
                + wrist[i, 1] * base_offset[dg, 1]
                + wrist[i, 2] * base_offset[dg, 2]
            )
        # middle joint
        _rz_rx(a2 * deg, f2 * deg, tmp2)
        _mul(rb, tmp2, loc_rot[node + 1])
        for i in range(3):
            loc_pos[node + 1, i] = loc_pos[node, i] + rb[i, 1] * seg[dg, 0]
        # end joint and tip
        _rz_rx(0.0, f3 * deg, tmp2)
        _mul(loc_rot[node + 1], tmp2, loc_rot[node + 2])
        loc_rot[node + 3] = loc_rot[node + 2]
        for i in range(3):
            loc_pos[node + 2, i] = loc_pos[node + 1, i] + loc_rot[node + 1, i, 1] * seg[dg, 1]
            loc_pos[node + 3, i] = loc_pos[node + 2, i] + loc_rot[node + 2, i, 1] * seg[dg, 2]
        rb = ws[7]

    # mirror (left hand) then place in the world
    for j in range(NUM_NODES):
        if mirror:
            loc_pos[j, 0] = -loc_pos[j, 0]
            loc_rot[j, 0, 1] = -loc_rot[j, 0, 1]
            loc_rot[j, 0, 2] = -loc_rot[j, 0, 2]
            loc_rot[j, 1, 0] = -loc_rot[j, 1, 0]
            loc_rot[j, 2, 0] = -loc_rot[j, 2, 0]
        p0, p1, p2 = loc_pos[j, 0], loc_pos[j, 1], loc_pos[j, 2]
        for i in range(3):
            out_pos[j, i] = root_pos[i] + root[i, 0] * p0 + root[i, 1] * p1 + root[i, 2] * p2
        _mul(root, loc_rot[j], tmp)
        out_rot[j] = tmp


# The batch loop, twice: numba compiles ``parallel=True`` as a separate kernel, and its on-disk
# cache keys a compiled function by its source, not its flags, so the threaded and the serial
# loop must be two functions. Their bodies are the same (``prange`` is ``range`` when not
# parallel); keep them so.
@numba.njit(cache=True, parallel=True)
def _fk_batch(
    ang: FloatArray, root_pos: FloatArray, quat: FloatArray, mirror: bool,
    base_offset: FloatArray, base_pre: FloatArray, base_post: FloatArray, seg: FloatArray,
    abd_sign: FloatArray, forearm_len: float, out_pos: FloatArray, out_rot: FloatArray,
) -> None:  # fmt: skip
    for i in numba.prange(ang.shape[0]):
        _fk_one(ang[i], root_pos[i], quat[i], mirror, base_offset, base_pre, base_post, seg,
                abd_sign, forearm_len, out_pos[i], out_rot[i])  # fmt: skip


@numba.njit(cache=True)
def _fk_serial(
    ang: FloatArray, root_pos: FloatArray, quat: FloatArray, mirror: bool,
    base_offset: FloatArray, base_pre: FloatArray, base_post: FloatArray, seg: FloatArray,
    abd_sign: FloatArray, forearm_len: float, out_pos: FloatArray, out_rot: FloatArray,
) -> None:  # fmt: skip
    for i in numba.prange(ang.shape[0]):
        _fk_one(ang[i], root_pos[i], quat[i], mirror, base_offset, base_pre, base_post, seg,
                abd_sign, forearm_len, out_pos[i], out_rot[i])  # fmt: skip


# Below this batch size the thread pool's start-up costs more than it saves.
_PARALLEL_MIN_BATCH = 256


@dataclass(frozen=True)
class HandFrames:
    """World frames of every node for ``N`` poses.

    Attributes
    ----------
    position_m : (N, 22, 3) node origins in the world, metres: the 21 keypoints in MediaPipe
        order, then the forearm's proximal end.
    rotation : (N, 22, 3, 3) ``world_from_node`` rotations (the frame of the bone each node
        carries; tips share their distal joint's frame; the forearm node is the root frame).
    """

    position_m: FloatArray
    rotation: FloatArray

    @property
    def keypoints_m(self) -> FloatArray:
        """(N, 21, 3) keypoints in MediaPipe Hands order."""
        return self.position_m[:, :NUM_KEYPOINTS]

    def world_from_node(self) -> FloatArray:
        """(N, 22, 4, 4) homogeneous ``world_from_node`` transforms."""
        n = self.position_m.shape[0]
        out = np.zeros((n, NUM_NODES, 4, 4))
        out[..., :3, :3] = self.rotation
        out[..., :3, 3] = self.position_m
        out[..., 3, 3] = 1.0
        return out


class HandKinematics:
    """Forward kinematics of one hand size (see the module docstring for the chain)."""

    def __init__(self, size: str | HandSize | None = None) -> None:
        self.skeleton = HandSkeleton.from_size(size)
        sk = self.skeleton
        self._args = (
            np.ascontiguousarray(sk.base_offset_m),
            np.ascontiguousarray(sk.base_pre),
            np.ascontiguousarray(sk.base_post),
            np.ascontiguousarray(sk.segment_length_m),
            _ABD_SIGN,
            float(sk.forearm_length_m),
        )

    def frames(self, pose: HandPose) -> HandFrames:
        """World frames of all 22 nodes for every pose in the batch."""
        n = len(pose)
        pos = np.empty((n, NUM_NODES, 3))
        rot = np.empty((n, NUM_NODES, 3, 3))
        kernel = _fk_batch if n >= _PARALLEL_MIN_BATCH else _fk_serial
        kernel(
            pose.angles_deg,
            pose.root_position_m,
            pose.root_quaternion_wxyz,
            pose.hand == "left",
            *self._args,
            pos,
            rot,
        )
        return HandFrames(pos, rot)

    def keypoints(self, pose: HandPose) -> FloatArray:
        """(N, 21, 3) world keypoints (metres) in MediaPipe Hands order."""
        return self.frames(pose).keypoints_m

    def keypoints_from_arrays(
        self,
        angles_deg: FloatArray,
        root_position_m: FloatArray,
        root_quaternion_wxyz: FloatArray,
        left: bool = False,
    ) -> FloatArray:
        """Fast path for hot loops that already hold validated ``(N, ...)`` float64 arrays."""
        n = angles_deg.shape[0]
        pos = np.empty((n, NUM_NODES, 3))
        rot = np.empty((n, NUM_NODES, 3, 3))
        kernel = _fk_batch if n >= _PARALLEL_MIN_BATCH else _fk_serial
        kernel(angles_deg, root_position_m, root_quaternion_wxyz, left, *self._args, pos, rot)
        return pos[:, :NUM_KEYPOINTS]


@lru_cache(maxsize=16)
def kinematics_for(size: str | HandSize | None = None) -> HandKinematics:
    """A shared :class:`HandKinematics` per hand size (building one is cheap, but not free)."""
    return HandKinematics(size)
