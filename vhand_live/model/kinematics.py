"""Forward kinematics, vectorised over a batch of poses.

The chain (right hand, frames in :mod:`vhand_live.model.skeleton`)::

    world_from_root = root
    root_from_wrist = Ry(-wrist_rot) Rx(wrist_flex) Rz(wrist_dev)
    wrist_from_base_d  = T(base_offset_d) pre_d Rz(a1) Rx(f1) post_d
    base_from_mid_d    = T(0, l0, 0) Rz(a2) Rx(f2)
    mid_from_end_d     = T(0, l1, 0) Rx(f3);   tip = end + (0, l2, 0)

with, for fingers, ``a1 = sign * mcp_abd, f1 = mcp_flex, a2 = 0, f2 = pip, f3 = dip`` and for the
thumb ``a1 = cmc_flex, f1 = cmc_abd, a2 = mcp_abd, f2 = mcp_flex, f3 = ip_flex``. A left hand is
the same chain reflected through the root frame's ``x = 0`` plane.

One numba kernel, :func:`chain_frames`, runs this chain (optionally with its Jacobian with
respect to the digit angles) for both this module's API and the keypoint fitter
(:mod:`vhand_live.fitting.levenberg_marquardt`). It is compiled with numba: the single-pose call
must fit in the live loop's budget (tens of microseconds) and the batched call feeds dataset
generation at millions of poses/s.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from vhand_live.kernel_cache import guard_kernel_cache
from vhand_live.model.dofs import (
    DIP_FLEX,
    MCP_ABD,
    MCP_FLEX,
    NUM_KEYPOINTS,
    PIP_FLEX,
    THUMB_CMC_ABD,
    THUMB_CMC_FLEX,
    THUMB_IP_FLEX,
    THUMB_MCP_ABD,
    THUMB_MCP_FLEX,
    WRIST_DEV,
    WRIST_FLEX,
    WRIST_ROT,
)
from vhand_live.model.pose import HandPose
from vhand_live.model.rotation_kernels import quat_to_matrix_into
from vhand_live.model.skeleton import ABDUCTION_SIGN, HandSize, HandSkeleton

guard_kernel_cache()  # before any kernel of this module loads from numba's cache

FloatArray = NDArray[np.float64]

NUM_NODES = 22  # 21 keypoints (MediaPipe order) + the forearm's proximal end
FOREARM_NODE = 21
# The digit DOFs come first, the wrist's last (model.dofs); the Jacobian covers the digits.
NUM_DIGIT_ANGLES = WRIST_FLEX
# Per digit (thumb, index .. pinky), the DOF columns of the chain's five joint angles
# ``(a1, f1, a2, f2, f3)`` (module docstring); -1 where the joint has no such DOF (a finger's
# middle joint does not abduct).
JOINT_DOFS = np.array(
    [
        (THUMB_CMC_FLEX, THUMB_CMC_ABD, THUMB_MCP_ABD, THUMB_MCP_FLEX, THUMB_IP_FLEX),
        *((MCP_ABD[f], MCP_FLEX[f], -1, PIP_FLEX[f], DIP_FLEX[f]) for f in range(4)),
    ],
    dtype=np.int64,
)
# ``a1 = sign * DOF``: a finger's abduction is measured away from the middle finger.
A1_SIGN = np.array((1.0, *ABDUCTION_SIGN))


class SkeletonArrays(NamedTuple):
    """One :class:`HandSkeleton` as the numba kernels take it (contiguous float64)."""

    base_offset_m: FloatArray  # (5, 3)
    base_pre: FloatArray  # (5, 3, 3)
    base_post: FloatArray  # (5, 3, 3)
    segment_length_m: FloatArray  # (5, 3)
    forearm_length_m: float

    @classmethod
    def of(cls, skeleton: HandSkeleton) -> SkeletonArrays:
        return cls(
            np.ascontiguousarray(skeleton.base_offset_m, dtype=np.float64),
            np.ascontiguousarray(skeleton.base_pre, dtype=np.float64),
            np.ascontiguousarray(skeleton.base_post, dtype=np.float64),
            np.ascontiguousarray(skeleton.segment_length_m, dtype=np.float64),
            float(skeleton.forearm_length_m),
        )


# The 3x3 helpers below (``_rz_rx``, ``_mul``) and :func:`chain_frames` are also the building
# blocks of the keypoint fitter's kernels (:mod:`vhand_live.fitting.levenberg_marquardt`): one
# chain keeps the two models equal to the bit.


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


# chain_frames' scratch: three matrices, three more when it does not store the node rotations
CHAIN_WORKSPACE = 6


def chain_workspace() -> FloatArray:
    """Scratch for :func:`chain_frames`: allocate once, reuse for many poses."""
    return np.empty((CHAIN_WORKSPACE, 3, 3))


@numba.njit(cache=True)
def chain_frames(
    ang: FloatArray,
    root_from_wrist: FloatArray,
    sk: SkeletonArrays,
    pos: FloatArray,
    rot: FloatArray,
    jac: FloatArray,
    want_jac: bool,
    ws: FloatArray,
) -> None:
    """The chain of the module docstring for one right hand, in the root frame.

    Parameters
    ----------
    ang : (>= 21,) degrees; the digit angles are read through :data:`JOINT_DOFS`, the wrist
        is given as its rotation ``root_from_wrist`` (3, 3).
    pos, rot : (22, 3), (22, 3, 3) out: node origins (m) and ``root_from_node`` rotations.
        A ``rot`` of length 0 skips storing the rotations, for callers that want positions
        only (keypoints, the fitter); the positions are the same bits.
    jac : (21, 3, 21) out when ``want_jac``: ``d pos[k] / d ang[c]`` per degree for the 21
        digit angles (the wrist rotation is held).
    ws : (>= 3, 3, 3) scratch, (>= 6, 3, 3) without ``rot`` (:func:`chain_workspace`).
    """
    deg = np.pi / 180.0
    palm, rz, rb = ws[0], ws[1], ws[2]
    keep = rot.shape[0] > 0
    wrist = root_from_wrist
    pos[0, :] = 0.0
    if keep:
        rot[0] = root_from_wrist
        rot[FOREARM_NODE] = 0.0
        for i in range(3):
            rot[FOREARM_NODE, i, i] = 1.0
    pos[FOREARM_NODE, :] = 0.0
    pos[FOREARM_NODE, 1] = -sk.forearm_length_m
    if want_jac:
        jac[:, :, :] = 0.0
    for dg in range(5):
        cols = JOINT_DOFS[dg]
        s1 = A1_SIGN[dg]
        a1, f1 = s1 * ang[cols[0]], ang[cols[1]]
        a2 = ang[cols[2]] if cols[2] >= 0 else 0.0
        f2, f3 = ang[cols[3]], ang[cols[4]]
        seg = sk.segment_length_m[dg]
        node = 1 + 4 * dg
        # the bones' frames, in the output when it keeps them, else in scratch
        base = rot[node] if keep else ws[3]
        mid = rot[node + 1] if keep else ws[4]
        end = rot[node + 2] if keep else ws[5]
        # base joint: wrist pre Rz(a1) Rx(f1) post
        _mul(wrist, sk.base_pre[dg], palm)
        _rz_rx(a1 * deg, f1 * deg, rz)
        _mul(palm, rz, rb)
        _mul(rb, sk.base_post[dg], base)
        off = sk.base_offset_m[dg]
        for i in range(3):
            pos[node, i] = wrist[i, 0] * off[0] + wrist[i, 1] * off[1] + wrist[i, 2] * off[2]
        # middle joint: Rz(a2) Rx(f2)
        _rz_rx(a2 * deg, f2 * deg, rz)
        _mul(base, rz, mid)
        for i in range(3):
            pos[node + 1, i] = pos[node, i] + base[i, 1] * seg[0]
        # end joint and tip: Rx(f3)
        _rz_rx(0.0, f3 * deg, rz)
        _mul(mid, rz, end)
        if keep:
            rot[node + 3] = end
        for i in range(3):
            pos[node + 2, i] = pos[node + 1, i] + mid[i, 1] * seg[1]
            pos[node + 3, i] = pos[node + 2, i] + end[i, 1] * seg[2]
        if not want_jac:
            continue
        # joint angle q turns the nodes after its pivot about its axis: d p = axis x (p - pivot)
        for q in range(5):
            c = cols[q]
            if c < 0:
                continue
            if q == 0:  # a1 about the z axis of the rest frame
                u0, u1, u2, pivot = palm[0, 2], palm[1, 2], palm[2, 2], node
            elif q == 1:  # f1 about the x axis after Rz(a1)
                ca, sa = np.cos(a1 * deg), np.sin(a1 * deg)
                u0 = palm[0, 0] * ca + palm[0, 1] * sa
                u1 = palm[1, 0] * ca + palm[1, 1] * sa
                u2 = palm[2, 0] * ca + palm[2, 1] * sa
                pivot = node
            elif q == 2:  # a2 about the base bone's z axis
                u0, u1, u2, pivot = base[0, 2], base[1, 2], base[2, 2], node + 1
            elif q == 3:  # f2 about the x axis after Rz(a2)
                ca, sa = np.cos(a2 * deg), np.sin(a2 * deg)
                u0 = base[0, 0] * ca + base[0, 1] * sa
                u1 = base[1, 0] * ca + base[1, 1] * sa
                u2 = base[2, 0] * ca + base[2, 1] * sa
                pivot = node + 1
            else:  # f3 about the middle bone's x axis
                u0, u1, u2, pivot = mid[0, 0], mid[1, 0], mid[2, 0], node + 2
            scale = deg * (s1 if q == 0 else 1.0)
            for nd in range(pivot + 1, node + 4):
                v0 = pos[nd, 0] - pos[pivot, 0]
                v1 = pos[nd, 1] - pos[pivot, 1]
                v2 = pos[nd, 2] - pos[pivot, 2]
                jac[nd, 0, c] = (u1 * v2 - u2 * v1) * scale
                jac[nd, 1, c] = (u2 * v0 - u0 * v2) * scale
                jac[nd, 2, c] = (u0 * v1 - u1 * v0) * scale


@numba.njit(cache=True, inline="always")
def place_points(
    local: FloatArray,
    count: int,
    world_from_local: FloatArray,
    origin: FloatArray,
    mirror: bool,
    scale: float,
    out: FloatArray,
) -> None:
    """``out[j] = origin + R M (scale local[j])`` for ``j < count``, ``M = diag(-1, 1, 1)``
    for a left hand (the mirror image through the local ``x = 0`` plane). ``out`` may be
    ``local``."""
    R = world_from_local
    sx = -scale if mirror else scale
    for j in range(count):
        p0, p1, p2 = sx * local[j, 0], scale * local[j, 1], scale * local[j, 2]
        for i in range(3):
            out[j, i] = origin[i] + R[i, 0] * p0 + R[i, 1] * p1 + R[i, 2] * p2


@numba.njit(cache=True, inline="always")
def _root_and_wrist(
    ang: FloatArray, quat: FloatArray, root: FloatArray, wrist: FloatArray, ws: FloatArray
) -> None:
    """``world_from_root`` from the root quaternion (normalised here) and
    ``root_from_wrist = Ry(-rot) Rx(flex) Rz(dev)``; ``ws`` (>= 4, 3, 3) scratch."""
    deg = np.pi / 180.0
    ry, rx, rz, tmp = ws[0], ws[1], ws[2], ws[3]
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    n = np.sqrt(w * w + x * x + y * y + z * z)
    quat_to_matrix_into(w / n, x / n, y / n, z / n, root)
    ry[:, :] = 0.0
    r = -ang[WRIST_ROT] * deg
    ry[0, 0] = np.cos(r)
    ry[0, 2] = np.sin(r)
    ry[1, 1] = 1.0
    ry[2, 0] = -np.sin(r)
    ry[2, 2] = np.cos(r)
    _rz_rx(0.0, ang[WRIST_FLEX] * deg, rx)
    _rz_rx(ang[WRIST_DEV] * deg, 0.0, rz)
    _mul(ry, rx, tmp)
    _mul(tmp, rz, wrist)


@numba.njit(cache=True)
def _fk_one(
    ang: FloatArray,
    root_pos: FloatArray,
    quat: FloatArray,
    mirror: bool,
    sk: SkeletonArrays,
    no_jac: FloatArray,
    out_pos: FloatArray,
    out_rot: FloatArray,
) -> None:
    # One workspace per pose: allocation inside the kernel dominates its cost otherwise.
    ws = np.empty((8, 3, 3))
    root, tmp = ws[3], ws[7]
    # the wrist is built in the output's wrist node; local (root-frame, right-hand) frames
    # are built in the output arrays, then placed
    wrist = out_rot[0]
    _root_and_wrist(ang, quat, root, wrist, ws[4:8])
    chain_frames(ang, wrist, sk, out_pos, out_rot, no_jac, False, ws)
    place_points(out_pos, NUM_NODES, root, root_pos, mirror, 1.0, out_pos)
    for j in range(NUM_NODES):
        if mirror:
            out_rot[j, 0, 1] = -out_rot[j, 0, 1]
            out_rot[j, 0, 2] = -out_rot[j, 0, 2]
            out_rot[j, 1, 0] = -out_rot[j, 1, 0]
            out_rot[j, 2, 0] = -out_rot[j, 2, 0]
        _mul(root, out_rot[j], tmp)
        out_rot[j] = tmp


# keypoints_into's scratch: root, wrist, four for them, then chain_frames' without rotations
KEYPOINTS_WORKSPACE = 6 + CHAIN_WORKSPACE


@numba.njit(cache=True)
def keypoints_into(
    ang: FloatArray,
    root_pos: FloatArray,
    quat: FloatArray,
    mirror: bool,
    sk: SkeletonArrays,
    nodes: FloatArray,
    ws: FloatArray,
    out: FloatArray,
) -> None:
    """World keypoints (21, 3) of one pose into ``out``, without the node rotations: the
    daemon's per-sample path. The same bits as :meth:`HandKinematics.keypoints`, with no
    allocation: ``nodes`` (22, 3) and ``ws`` (>= :data:`KEYPOINTS_WORKSPACE`, 3, 3) scratch."""
    root, wrist = ws[0], ws[1]
    _root_and_wrist(ang, quat, root, wrist, ws[2:6])
    chain = ws[6 : 6 + CHAIN_WORKSPACE]
    empty = ws[0:0]  # no rotations, no Jacobian: zero-length views, not allocations
    chain_frames(ang, wrist, sk, nodes, empty, empty, False, chain)
    place_points(nodes, NUM_KEYPOINTS, root, root_pos, mirror, 1.0, out)


# The batch loop, twice: numba compiles ``parallel=True`` as a separate kernel, and its on-disk
# cache keys a compiled function by its source, not its flags, so the threaded and the serial
# loop must be two functions. Their bodies are the same (``prange`` is ``range`` when not
# parallel); keep them so.
@numba.njit(cache=True, parallel=True)
def _fk_batch(
    ang: FloatArray, root_pos: FloatArray, quat: FloatArray, mirror: bool, sk: SkeletonArrays,
    out_pos: FloatArray, out_rot: FloatArray,
) -> None:  # fmt: skip
    no_jac = np.empty((0, 0, 0))
    for i in numba.prange(ang.shape[0]):
        _fk_one(ang[i], root_pos[i], quat[i], mirror, sk, no_jac, out_pos[i], out_rot[i])


@numba.njit(cache=True)
def _fk_serial(
    ang: FloatArray, root_pos: FloatArray, quat: FloatArray, mirror: bool, sk: SkeletonArrays,
    out_pos: FloatArray, out_rot: FloatArray,
) -> None:  # fmt: skip
    no_jac = np.empty((0, 0, 0))
    for i in numba.prange(ang.shape[0]):
        _fk_one(ang[i], root_pos[i], quat[i], mirror, sk, no_jac, out_pos[i], out_rot[i])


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
        carries; tips share their distal joint's frame; the forearm node is in the root frame).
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
        self.arrays = SkeletonArrays.of(self.skeleton)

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
            self.arrays,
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
        kernel(angles_deg, root_position_m, root_quaternion_wxyz, left, self.arrays, pos, rot)
        return pos[:, :NUM_KEYPOINTS]


@lru_cache(maxsize=16)
def kinematics_for(size: str | HandSize | None = None) -> HandKinematics:
    """A shared :class:`HandKinematics` per hand size (building one is cheap, but not free)."""
    return HandKinematics(size)
