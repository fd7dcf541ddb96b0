"""Numba kernels of the keypoint fitter: analytic angles and Levenberg-Marquardt.

The fitted model is the chain of :mod:`vhand_live.model.kinematics`, run by its own kernel
(:func:`~vhand_live.model.kinematics.chain_frames`, with its Jacobian) with the wrist angles
at zero (a keypoint set without a forearm cannot tell the wrist from the root), so the wrist
frame is the root frame. Parameters: the 21 digit angles (degrees, DOF columns 0..20), a root
rotation increment (radians, left-multiplied: ``R <- exp([d]) R``), the root position (m) and
optionally the skeleton's scale.

Local positions are those of a right hand in the wrist frame; a left hand is the mirror image
``M = diag(-1, 1, 1)`` of it, so world = ``t + R M s p`` and every derivative carries ``R M``.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from vhand_live.constraints.nearest_feasible import project_one_ws, workspace
from vhand_live.kernel_cache import guard_kernel_cache
from vhand_live.model.dofs import DIP_FLEX, NUM_DOFS, NUM_KEYPOINTS, PIP_FLEX
from vhand_live.model.kinematics import (
    A1_SIGN,
    JOINT_DOFS,
    NUM_DIGIT_ANGLES,
    NUM_NODES,
    SkeletonArrays,
    _mul,
    _rz_rx,
    chain_frames,
    place_points,
)
from vhand_live.model.rotation_kernels import quat_to_matrix_into

guard_kernel_cache()  # before any kernel of this module loads from numba's cache

FloatArray = NDArray[np.float64]

NUM_FIT_ANGLES = NUM_DIGIT_ANGLES
# The parameter vector: the digit angles, then the root rotation increment and position, then
# (when fitted) the skeleton's scale.
ROTATION_PARAM = NUM_FIT_ANGLES
POSITION_PARAM = ROTATION_PARAM + 3
NUM_PARAMS = POSITION_PARAM + 3
SCALE_PARAM = NUM_PARAMS
_DEG = np.pi / 180.0
_PIP = np.array(PIP_FLEX)
_DIP = np.array(DIP_FLEX)
_WRIST_AT_ZERO = np.eye(3)


class FitTarget(NamedTuple):
    """What one frame's fit matches: keypoints, their weights, the coupling prior and the
    learned pose prior (``fitting.pose_prior.PriorTerms``; no component: none)."""

    keypoints_m: FloatArray  # (21, 3) observed keypoints, world
    weights: FloatArray  # (21,) confidence weights, 0 = missing
    mirror: bool  # a left hand
    coupling_prior: FloatArray  # (4,) weight of DIP ~ ratio * PIP per finger (index .. pinky)
    dip_pip_ratio: float
    pose_means: FloatArray  # (K, 21) degrees
    pose_precisions: FloatArray  # (K, 21, 21) weighted precisions, cost per deg^2
    pose_offsets: FloatArray  # (K,) weighted component offsets, cost


class Projection(NamedTuple):
    """The constraint set as ``nearest_feasible.project_one_ws`` takes it (engine.kernel_args)."""

    lim: FloatArray
    ratio: float
    tol: FloatArray
    inter: bool
    bounds: FloatArray
    infl: FloatArray
    mid_max: float
    gap: float
    weights: FloatArray


class Controls(NamedTuple):
    """How one LM run goes."""

    constrain: bool  # project the start and every step onto the constraint set
    max_iter: int
    step_tol_deg: float
    fit_scale: bool  # the skeleton's scale is a parameter (else held)
    box: FloatArray  # (21, 2) angle box of the unconstrained stage


class Buffers(NamedTuple):
    """Scratch of the model evaluation, allocated once per LM run."""

    pos: FloatArray  # (22, 3) local node positions
    rot: FloatArray  # (22, 3, 3) local node rotations
    jac: FloatArray  # (21, 3, 21) d local keypoint / d angle
    world: FloatArray  # (21, 3) world keypoints
    world_from_root: FloatArray  # (3, 3)
    chain: FloatArray  # (3, 3, 3) chain_frames scratch


@numba.njit(cache=True)
def _buffers() -> Buffers:
    return Buffers(
        np.empty((NUM_NODES, 3)),
        np.empty((NUM_NODES, 3, 3)),
        np.empty((NUM_KEYPOINTS, 3, NUM_FIT_ANGLES)),
        np.empty((NUM_KEYPOINTS, 3)),
        np.empty((3, 3)),
        np.empty((3, 3, 3)),
    )


@numba.njit(cache=True)
def local_fk_jacobian(ang: FloatArray, sk: SkeletonArrays, buf: Buffers, want_jac: bool) -> None:
    """Right-hand keypoints in the wrist frame, ``buf.pos``, and (``want_jac``) ``buf.jac``:
    d pos / d angle (per degree) for the 21 digit angles (wrist angles zero)."""
    chain_frames(ang, _WRIST_AT_ZERO, sk, buf.pos, buf.rot, buf.jac, want_jac, buf.chain)


@numba.njit(cache=True, inline="always")
def _angle_about_x(ux: float, uy: float, uz: float) -> float:
    return np.arctan2(uz, uy) / _DEG


@numba.njit(cache=True, inline="always")
def _rz_rx_angles(u0: float, u1: float, u2: float, n: float) -> tuple[float, float]:
    """``(a, f)`` degrees of the ``Rz(a) Rx(f)`` joint that turns +y into ``u`` (norm ``n``)."""
    return np.arctan2(-u0, u1) / _DEG, np.arcsin(min(1.0, max(-1.0, u2 / n))) / _DEG


@numba.njit(cache=True, inline="always")
def _bone_in_frame(
    kp: FloatArray, start: int, end: int, frame: FloatArray
) -> tuple[float, float, float]:
    """The bone ``kp[end] - kp[start]`` in the coordinates of ``frame`` (``frame^T v``)."""
    v0 = kp[end, 0] - kp[start, 0]
    v1 = kp[end, 1] - kp[start, 1]
    v2 = kp[end, 2] - kp[start, 2]
    return (
        frame[0, 0] * v0 + frame[1, 0] * v1 + frame[2, 0] * v2,
        frame[0, 1] * v0 + frame[1, 1] * v1 + frame[2, 1] * v2,
        frame[0, 2] * v0 + frame[1, 2] * v1 + frame[2, 2] * v2,
    )


@numba.njit(cache=True)
def analytic_angles(
    local_kp: FloatArray,
    valid: FloatArray,
    sk: SkeletonArrays,
    fallback: FloatArray,
    out: FloatArray,
) -> None:
    """Closed-form digit angles from right-hand keypoints in the wrist frame.

    Each bone's direction, expressed in the frame of its parent joint, gives that joint's
    angles (``(-sin a cos f, cos a cos f, sin f)`` for a ``Rz(a) Rx(f)`` joint). A bone with a
    missing end keeps ``fallback``'s angles and the chain continues from the model's frame.
    """
    for j in range(NUM_FIT_ANGLES):
        out[j] = fallback[j]
    rz = np.empty((3, 3))
    tmp = np.empty((3, 3))
    rb = np.empty((3, 3))
    rm = np.empty((3, 3))
    for dg in range(5):
        node = 1 + 4 * dg
        cols = JOINT_DOFS[dg]
        ia1, if1, ia2, if2, if3 = cols[0], cols[1], cols[2], cols[3], cols[4]
        s1 = A1_SIGN[dg]
        pre = sk.base_pre[dg]
        # base joint
        a1 = s1 * out[ia1]
        f1 = out[if1]
        if valid[node] > 0 and valid[node + 1] > 0:
            u0, u1, u2 = _bone_in_frame(local_kp, node, node + 1, pre)
            n = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
            if n > 0:
                a1, f1 = _rz_rx_angles(u0, u1, u2, n)
                out[ia1] = a1 * s1
                out[if1] = f1
        _rz_rx(a1 * _DEG, f1 * _DEG, rz)
        _mul(pre, rz, tmp)
        _mul(tmp, sk.base_post[dg], rb)
        # middle joint
        a2 = out[ia2] if ia2 >= 0 else 0.0
        f2 = out[if2]
        if valid[node + 1] > 0 and valid[node + 2] > 0:
            u0, u1, u2 = _bone_in_frame(local_kp, node + 1, node + 2, rb)
            n = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
            if n > 0:
                if ia2 >= 0:
                    a2, f2 = _rz_rx_angles(u0, u1, u2, n)
                    out[ia2] = a2
                else:
                    f2 = _angle_about_x(u0, u1, u2)
                out[if2] = f2
        _rz_rx(a2 * _DEG, f2 * _DEG, rz)
        _mul(rb, rz, rm)
        # end joint
        if valid[node + 2] > 0 and valid[node + 3] > 0:
            u0, u1, u2 = _bone_in_frame(local_kp, node + 2, node + 3, rm)
            if u0 * u0 + u1 * u1 + u2 * u2 > 0:
                out[if3] = _angle_about_x(u0, u1, u2)


@numba.njit(cache=True)
def _rotate_quat(q: FloatArray, d: FloatArray, out: FloatArray) -> None:
    """``out = exp(d) * q`` (rotation vector ``d`` applied in the world frame), normalised."""
    th = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    if th < 1e-12:
        dw, dx, dy, dz = 1.0, 0.5 * d[0], 0.5 * d[1], 0.5 * d[2]
    else:
        s = np.sin(0.5 * th) / th
        dw, dx, dy, dz = np.cos(0.5 * th), d[0] * s, d[1] * s, d[2] * s
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0] = dw * w - dx * x - dy * y - dz * z
    out[1] = dw * x + dx * w + dy * z - dz * y
    out[2] = dw * y - dx * z + dy * w + dz * x
    out[3] = dw * z + dx * y - dy * x + dz * w
    n = np.sqrt(out[0] ** 2 + out[1] ** 2 + out[2] ** 2 + out[3] ** 2)
    for i in range(4):
        out[i] /= n


@numba.njit(cache=True)
def pose_prior_cost(ang: FloatArray, target: FitTarget) -> tuple[float, int]:
    """The pose prior's cost at ``ang`` and its best component (-1 without a prior):
    ``min_k (a - mu_k)^T P_k (a - mu_k) + c_k``."""
    best_cost = 0.0
    best = -1
    mu, P, c = target.pose_means, target.pose_precisions, target.pose_offsets
    for k in range(mu.shape[0]):
        total = c[k]
        for i in range(NUM_FIT_ANGLES):
            di = ang[i] - mu[k, i]
            row = 0.0
            for j in range(NUM_FIT_ANGLES):
                row += P[k, i, j] * (ang[j] - mu[k, j])
            total += di * row
        if best < 0 or total < best_cost:
            best_cost, best = total, k
    return best_cost, best


@numba.njit(cache=True)
def _world_cost(
    ang: FloatArray,
    quat: FloatArray,
    t: FloatArray,
    scale: float,
    target: FitTarget,
    sk: SkeletonArrays,
    buf: Buffers,
) -> float:
    """Weighted squared keypoint error plus the DIP ~ ratio * PIP prior; fills ``buf.world``."""
    local_fk_jacobian(ang, sk, buf, False)
    R = buf.world_from_root
    quat_to_matrix_into(quat[0], quat[1], quat[2], quat[3], R)
    place_points(buf.pos, NUM_KEYPOINTS, R, t, target.mirror, scale, buf.world)
    y, wk = target.keypoints_m, target.weights
    cost = 0.0
    for k in range(NUM_KEYPOINTS):
        for i in range(3):
            e = buf.world[k, i] - y[k, i]
            cost += wk[k] * e * e
    for f in range(4):
        pw = target.coupling_prior[f]
        if pw > 0:
            e = ang[_DIP[f]] - target.dip_pip_ratio * ang[_PIP[f]]
            cost += pw * e * e
    if target.pose_means.shape[0] > 0:
        cost += pose_prior_cost(ang, target)[0]
    return cost


@numba.njit(cache=True)
def _cholesky_solve(H: FloatArray, g: FloatArray, out: FloatArray) -> bool:
    n = H.shape[0]
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = H[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if s <= 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    z = np.empty(n)
    for i in range(n):
        s = g[i]
        for k in range(i):
            s -= L[i, k] * z[k]
        z[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = z[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]
    return True


@numba.njit(cache=True)
def levenberg_marquardt(
    ang: FloatArray,
    quat: FloatArray,
    t: FloatArray,
    scale: FloatArray,
    target: FitTarget,
    sk: SkeletonArrays,
    projection: Projection,
    controls: Controls,
    cost_out: FloatArray,
) -> int:
    """Minimise the weighted keypoint error over (angles, root) in place; returns iterations.

    With ``controls.constrain`` the start and every trial step are projected onto the constraint
    set (static limits and dynamic constraints, ``nearest_feasible.project_one_ws``) in the
    metric of the current ``J^T J`` diagonal (``projection.weights`` only for the wrist), so the
    iterate stays feasible. ``scale`` (1,) multiplies the skeleton; with ``controls.fit_scale``
    it is a 28th parameter (hand size estimation), else it is held. The final cost goes to
    ``cost_out``. Without ``constrain`` the angles are kept in ``controls.box`` (21, 2) (a loose
    box: the same bone directions are reached by flipped or wound-up angle sets, which must not
    be chosen).
    """
    p = projection
    constrain, box = controls.constrain, controls.box
    y, wk, ratio = target.keypoints_m, target.weights, target.dip_pip_ratio
    fit_scale = controls.fit_scale
    npar = NUM_PARAMS + 1 if fit_scale else NUM_PARAMS
    buf = _buffers()
    pos, jac, R = buf.pos, buf.jac, buf.world_from_root
    H = np.empty((npar, npar))
    g = np.empty(npar)
    delta = np.empty(npar)
    Jk = np.zeros((3, npar))
    full = np.zeros(NUM_DOFS)
    proj = np.empty(NUM_DOFS)
    trial_ang = np.empty(NUM_FIT_ANGLES)
    trial_q = np.empty(4)
    trial_t = np.empty(3)
    cost = _world_cost(ang, quat, t, scale[0], target, sk, buf)
    mu = 1e-3
    it = 0
    metric = p.weights.copy()
    pws, piw = workspace()
    started = not constrain
    while it < controls.max_iter:
        it += 1
        local_fk_jacobian(ang, sk, buf, True)
        quat_to_matrix_into(quat[0], quat[1], quat[2], quat[3], R)
        H[:, :] = 0.0
        g[:] = 0.0
        sc = scale[0]
        sx = -sc if target.mirror else sc
        for k in range(NUM_KEYPOINTS):
            if wk[k] <= 0:
                continue
            px, py, pz = sx * pos[k, 0], sc * pos[k, 1], sc * pos[k, 2]
            v0 = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz
            v1 = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz
            v2 = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz
            # angles: s R M d(local)
            for c in range(NUM_FIT_ANGLES):
                jx, jy, jz = sx * jac[k, 0, c], sc * jac[k, 1, c], sc * jac[k, 2, c]
                for i in range(3):
                    Jk[i, c] = R[i, 0] * jx + R[i, 1] * jy + R[i, 2] * jz
            if fit_scale:
                Jk[0, SCALE_PARAM], Jk[1, SCALE_PARAM], Jk[2, SCALE_PARAM] = (
                    v0 / sc,
                    v1 / sc,
                    v2 / sc,
                )
            # rotation increment: d(exp([d]) v) = d x v = -[v]x d
            r = ROTATION_PARAM
            Jk[0, r], Jk[0, r + 1], Jk[0, r + 2] = 0.0, v2, -v1
            Jk[1, r], Jk[1, r + 1], Jk[1, r + 2] = -v2, 0.0, v0
            Jk[2, r], Jk[2, r + 1], Jk[2, r + 2] = v1, -v0, 0.0
            for i in range(3):
                for c in range(POSITION_PARAM, POSITION_PARAM + 3):
                    Jk[i, c] = 1.0 if c - POSITION_PARAM == i else 0.0
            e0 = t[0] + v0 - y[k, 0]
            e1 = t[1] + v1 - y[k, 1]
            e2 = t[2] + v2 - y[k, 2]
            w = wk[k]
            for a in range(npar):
                ja0, ja1, ja2 = Jk[0, a], Jk[1, a], Jk[2, a]
                if ja0 == 0.0 and ja1 == 0.0 and ja2 == 0.0:
                    continue
                g[a] += w * (ja0 * e0 + ja1 * e1 + ja2 * e2)
                for b in range(a, npar):
                    H[a, b] += w * (ja0 * Jk[0, b] + ja1 * Jk[1, b] + ja2 * Jk[2, b])
        for f in range(4):
            pw = target.coupling_prior[f]
            if pw > 0:
                kd, kp = _DIP[f], _PIP[f]
                e = ang[kd] - ratio * ang[kp]
                g[kd] += pw * e
                g[kp] += -ratio * pw * e
                H[kd, kd] += pw
                H[kp, kp] += pw * ratio * ratio
                H[kp, kd] += -pw * ratio
        if target.pose_means.shape[0] > 0:
            # the best component's quadratic (exact: the penalty is quadratic near it)
            best = pose_prior_cost(ang, target)[1]
            prec, centre = target.pose_precisions[best], target.pose_means[best]
            for a in range(NUM_FIT_ANGLES):
                for b in range(NUM_FIT_ANGLES):
                    g[a] += prec[a, b] * (ang[b] - centre[b])
                    if b >= a:
                        H[a, b] += prec[a, b]
        for a in range(npar):
            for b in range(a):
                H[a, b] = H[b, a]
        if constrain:
            # Project in the fit's own metric (the diagonal of J^T J): a correction goes to
            # the angles the keypoints say least about, e.g. DIP before PIP.
            hmax = 0.0
            for c in range(NUM_FIT_ANGLES):
                hmax = max(hmax, H[c, c])
            for c in range(NUM_FIT_ANGLES):
                metric[c] = H[c, c] + 1e-6 * hmax + 1e-300
        if not started:
            # start from the projection of the unconstrained fit
            started = True
            for c in range(NUM_FIT_ANGLES):
                full[c] = ang[c]
            project_one_ws(
                full, -1, p.lim, p.ratio, p.tol, p.inter, p.bounds, p.infl, p.mid_max, p.gap,
                metric, proj, pws, piw,
            )  # fmt: skip
            for c in range(NUM_FIT_ANGLES):
                ang[c] = proj[c]
            cost = _world_cost(ang, quat, t, scale[0], target, sk, buf)
            continue
        improved = False
        converged = False
        for _attempt in range(8):
            Hd = H.copy()
            for a in range(npar):
                # Marquardt scaling, plus a floor so unobserved DOFs (no keypoint) stay put
                Hd[a, a] += mu * H[a, a] + 1e-12
            if not _cholesky_solve(Hd, g, delta):
                mu *= 10.0
                continue
            for c in range(NUM_FIT_ANGLES):
                trial_ang[c] = min(max(ang[c] - delta[c], box[c, 0]), box[c, 1])
            if constrain:
                for c in range(NUM_FIT_ANGLES):
                    full[c] = trial_ang[c]
                project_one_ws(
                    full, -1, p.lim, p.ratio, p.tol, p.inter, p.bounds, p.infl, p.mid_max,
                    p.gap, metric, proj, pws, piw,
                )  # fmt: skip
                for c in range(NUM_FIT_ANGLES):
                    trial_ang[c] = proj[c]
            _rotate_quat(quat, -delta[ROTATION_PARAM : ROTATION_PARAM + 3], trial_q)
            for i in range(3):
                trial_t[i] = t[i] - delta[POSITION_PARAM + i]
            trial_s = scale[0] - delta[SCALE_PARAM] if fit_scale else scale[0]
            trial_cost = _world_cost(trial_ang, trial_q, trial_t, trial_s, target, sk, buf)
            if trial_cost <= cost:
                step = 0.0
                for c in range(NUM_FIT_ANGLES):
                    step = max(step, abs(trial_ang[c] - ang[c]))
                    ang[c] = trial_ang[c]
                for i in range(4):
                    quat[i] = trial_q[i]
                for i in range(3):
                    t[i] = trial_t[i]
                scale[0] = trial_s
                converged = cost - trial_cost <= 1e-14 + 1e-9 * cost or step < controls.step_tol_deg
                cost = trial_cost
                mu = max(mu / 3.0, 1e-9)
                improved = True
                break
            mu *= 4.0
        if not improved or converged:
            break
    cost_out[0] = cost
    return it


@numba.njit(cache=True)
def world_keypoints(
    ang: FloatArray, quat: FloatArray, t: FloatArray, mirror: bool, sk: SkeletonArrays
) -> FloatArray:
    """(21, 3) world keypoints of the fitted model (wrist angles zero, scale 1)."""
    buf = _buffers()
    local_fk_jacobian(ang, sk, buf, False)
    quat_to_matrix_into(quat[0], quat[1], quat[2], quat[3], buf.world_from_root)
    place_points(buf.pos, NUM_KEYPOINTS, buf.world_from_root, t, mirror, 1.0, buf.world)
    return buf.world


@numba.njit(cache=True)
def two_stage_fit(
    ang: FloatArray,
    quat: FloatArray,
    t: FloatArray,
    stage1_ang: FloatArray,
    stage1_quat: FloatArray,
    stage1_t: FloatArray,
    target1: FitTarget,
    target2: FitTarget,
    sk: SkeletonArrays,
    projection: Projection,
    controls1: Controls,
    controls2: Controls,
    lost_cost: float,
    keypoints_out: FloatArray,
    out: FloatArray,
) -> bool:
    """Both stages of one frame's fit in one call (the skeleton's scale held at 1).

    From the start ``ang, quat, t``: the unconstrained LM (``target1``, ``controls1``) into
    ``stage1_*``; when its cost is beyond ``lost_cost`` (the fit lost track) it stops there and
    returns False, the caller deciding whether a cold start does better. Else the constrained LM
    (``target2``, ``controls2``) from stage 1 into ``ang, quat, t`` in place, their keypoints
    into ``keypoints_out`` (21, 3), and True. ``out`` (4,): stage 1's cost and iterations,
    stage 2's iterations, the mean keypoint distance over the weighted keypoints.
    """
    for c in range(NUM_FIT_ANGLES):
        stage1_ang[c] = ang[c]
    for i in range(4):
        stage1_quat[i] = quat[i]
    for i in range(3):
        stage1_t[i] = t[i]
    scale = np.ones(1)
    cost = np.zeros(1)
    it1 = levenberg_marquardt(
        stage1_ang, stage1_quat, stage1_t, scale, target1, sk, projection, controls1, cost
    )
    out[0] = cost[0]
    out[1] = it1
    if cost[0] > lost_cost:
        return False
    for c in range(NUM_FIT_ANGLES):
        ang[c] = stage1_ang[c]
    for i in range(4):
        quat[i] = stage1_quat[i]
    for i in range(3):
        t[i] = stage1_t[i]
    out[2] = levenberg_marquardt(ang, quat, t, scale, target2, sk, projection, controls2, cost)
    kp = world_keypoints(ang, quat, t, target2.mirror, sk)
    y, wk = target2.keypoints_m, target2.weights
    total = 0.0
    used = 0
    for k in range(NUM_KEYPOINTS):
        keypoints_out[k, 0], keypoints_out[k, 1], keypoints_out[k, 2] = kp[k, 0], kp[k, 1], kp[k, 2]
        if wk[k] > 0:
            used += 1
            total += np.sqrt(
                (kp[k, 0] - y[k, 0]) ** 2 + (kp[k, 1] - y[k, 1]) ** 2 + (kp[k, 2] - y[k, 2]) ** 2
            )
    out[3] = total / max(used, 1)
    return True
