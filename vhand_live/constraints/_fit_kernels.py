"""Numba kernels of the keypoint fitter: local FK with its Jacobian, analytic angles, LM.

The fitted model is the chain of :mod:`vhand_live.model.kinematics` with the wrist angles at
zero (a keypoint set without a forearm cannot tell the wrist from the root), so the root is
``world_from_wrist``. Parameters: the 21 digit angles (degrees, DOF columns 0..20), a root
rotation increment (radians, left-multiplied: ``R <- exp([d]) R``) and the root position (m).

Local positions are those of a right hand in the wrist frame; a left hand is the mirror image
``M = diag(-1, 1, 1)`` of it, so world = ``t + R M p`` and every derivative carries ``R M``.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from vhand_live.constraints._kernels import project_one_ws, workspace
from vhand_live.model.kinematics import _mul, _quat_to_matrix, _rz_rx

FloatArray = NDArray[np.float64]

NUM_FIT_ANGLES = 21
NUM_PARAMS = 27
_DEG = np.pi / 180.0


@numba.njit(cache=True, inline="always")
def _cross_into(
    u: FloatArray, v0: float, v1: float, v2: float, scale: float, out: FloatArray
) -> None:
    out[0] = (u[1] * v2 - u[2] * v1) * scale
    out[1] = (u[2] * v0 - u[0] * v2) * scale
    out[2] = (u[0] * v1 - u[1] * v0) * scale


@numba.njit(cache=True)
def local_fk_jacobian(
    ang: FloatArray,
    base_offset: FloatArray,
    base_pre: FloatArray,
    base_post: FloatArray,
    seg: FloatArray,
    abd_sign: FloatArray,
    pos: FloatArray,
    jac: FloatArray,
    want_jac: bool,
) -> None:
    """Right-hand keypoints in the wrist frame, ``pos`` (21, 3), and ``jac`` (21, 3, 21):
    d pos / d angle (per degree) for the 21 digit angles (wrist angles zero)."""
    if want_jac:
        jac[:, :, :] = 0.0
    pos[0, :] = 0.0
    rz = np.empty((3, 3))
    tmp = np.empty((3, 3))
    rb = np.empty((3, 3))
    rm = np.empty((3, 3))
    re = np.empty((3, 3))
    ax = np.empty((6, 3))  # axes of a1, f1, a2, f2, f3
    col = np.empty(3)
    for dg in range(5):
        if dg == 0:
            a1, f1 = ang[0], ang[1]
            a2, f2, f3 = ang[3], ang[2], ang[4]
            cols = (0, 1, 3, 2, 4)
            s1 = 1.0
        else:
            k = 5 + 4 * (dg - 1)
            a1, f1 = abd_sign[dg - 1] * ang[k + 1], ang[k]
            a2, f2, f3 = 0.0, ang[k + 2], ang[k + 3]
            cols = (k + 1, k, -1, k + 2, k + 3)
            s1 = abd_sign[dg - 1]
        node = 1 + 4 * dg
        pre = base_pre[dg]
        # base joint: pre Rz(a1) Rx(f1) post
        for i in range(3):
            ax[0, i] = pre[i, 2]
        _rz_rx(a1 * _DEG, 0.0, rz)
        _mul(pre, rz, tmp)
        for i in range(3):
            ax[1, i] = tmp[i, 0]
        _rz_rx(a1 * _DEG, f1 * _DEG, rz)
        _mul(pre, rz, tmp)
        _mul(tmp, base_post[dg], rb)
        for i in range(3):
            pos[node, i] = base_offset[dg, i]
            pos[node + 1, i] = pos[node, i] + rb[i, 1] * seg[dg, 0]
        # middle joint: Rz(a2) Rx(f2)
        for i in range(3):
            ax[2, i] = rb[i, 2]
        _rz_rx(a2 * _DEG, 0.0, rz)
        _mul(rb, rz, tmp)
        for i in range(3):
            ax[3, i] = tmp[i, 0]
        _rz_rx(a2 * _DEG, f2 * _DEG, rz)
        _mul(rb, rz, rm)
        for i in range(3):
            pos[node + 2, i] = pos[node + 1, i] + rm[i, 1] * seg[dg, 1]
        # end joint: Rx(f3)
        for i in range(3):
            ax[4, i] = rm[i, 0]
        _rz_rx(0.0, f3 * _DEG, rz)
        _mul(rm, rz, re)
        for i in range(3):
            pos[node + 3, i] = pos[node + 2, i] + re[i, 1] * seg[dg, 2]
        if not want_jac:
            continue
        # joint q (0..4 = a1, f1, a2, f2, f3) turns nodes after its pivot about its axis
        for q in range(5):
            c = cols[q]
            if c < 0:
                continue
            pivot = node if q < 2 else (node + 1 if q < 4 else node + 2)
            scale = _DEG * (s1 if q == 0 else 1.0)
            for nd in range(pivot + 1, node + 4):
                _cross_into(
                    ax[q],
                    pos[nd, 0] - pos[pivot, 0],
                    pos[nd, 1] - pos[pivot, 1],
                    pos[nd, 2] - pos[pivot, 2],
                    scale,
                    col,
                )
                for i in range(3):
                    jac[nd, i, c] = col[i]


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
    base_pre: FloatArray,
    base_post: FloatArray,
    abd_sign: FloatArray,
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
        if dg == 0:
            ia1, if1, ia2, if2, if3 = 0, 1, 3, 2, 4
            s1 = 1.0
        else:
            k = 5 + 4 * (dg - 1)
            ia1, if1, ia2, if2, if3 = k + 1, k, -1, k + 2, k + 3
            s1 = abd_sign[dg - 1]
        pre = base_pre[dg]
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
        _mul(tmp, base_post[dg], rb)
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
def _world_cost(
    ang: FloatArray,
    quat: FloatArray,
    t: FloatArray,
    y: FloatArray,
    wk: FloatArray,
    mirror: bool,
    base_offset: FloatArray,
    base_pre: FloatArray,
    base_post: FloatArray,
    seg: FloatArray,
    abd_sign: FloatArray,
    prior_w: FloatArray,
    ratio: float,
    scale: float,
    pos: FloatArray,
    jac: FloatArray,
    world: FloatArray,
) -> float:
    """Weighted squared keypoint error plus the DIP ~ ratio * PIP prior; fills ``world``."""
    local_fk_jacobian(ang, base_offset, base_pre, base_post, seg, abd_sign, pos, jac, False)
    R = np.empty((3, 3))
    _quat_to_matrix(quat[0], quat[1], quat[2], quat[3], R)
    sx = -scale if mirror else scale
    cost = 0.0
    for k in range(21):
        px, py, pz = sx * pos[k, 0], scale * pos[k, 1], scale * pos[k, 2]
        for i in range(3):
            world[k, i] = t[i] + R[i, 0] * px + R[i, 1] * py + R[i, 2] * pz
            e = world[k, i] - y[k, i]
            cost += wk[k] * e * e
    for f in range(4):
        if prior_w[f] > 0:
            k = 5 + 4 * f
            e = ang[k + 3] - ratio * ang[k + 2]
            cost += prior_w[f] * e * e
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
    y: FloatArray,
    wk: FloatArray,
    mirror: bool,
    base_offset: FloatArray,
    base_pre: FloatArray,
    base_post: FloatArray,
    seg: FloatArray,
    abd_sign: FloatArray,
    prior_w: FloatArray,
    ratio: float,
    constrain: bool,
    lim: FloatArray,
    tol: FloatArray,
    inter: bool,
    bounds: FloatArray,
    infl: FloatArray,
    mid_max: float,
    gap: float,
    weights: FloatArray,
    max_iter: int,
    step_tol: float,
    scale: FloatArray,
    fit_scale: bool,
    cost_out: FloatArray,
    box: FloatArray,
) -> int:
    """Minimise the weighted keypoint error over (angles, root) in place; returns iterations.

    With ``constrain`` the start and every trial step are projected onto the constraint set
    (static limits and dynamic constraints, ``_kernels.project_one_ws``) in the metric of the
    current ``J^T J`` diagonal (``weights`` only for the wrist), so the iterate stays
    feasible. ``scale`` (1,) multiplies the skeleton; with ``fit_scale`` it is a 28th
    parameter (hand size estimation), else it is held. The final cost goes to ``cost_out``.
    Without ``constrain`` the angles are kept in ``box`` (21, 2) (a loose box: the same bone
    directions are reached by flipped or wound-up angle sets, which must not be chosen).
    """
    npar = NUM_PARAMS + 1 if fit_scale else NUM_PARAMS
    pos = np.empty((21, 3))
    jac = np.empty((21, 3, 21))
    world = np.empty((21, 3))
    R = np.empty((3, 3))
    H = np.empty((npar, npar))
    g = np.empty(npar)
    delta = np.empty(npar)
    Jk = np.zeros((3, npar))
    full = np.zeros(24)
    proj = np.empty(24)
    trial_ang = np.empty(21)
    trial_q = np.empty(4)
    trial_t = np.empty(3)
    cost = _world_cost(
        ang, quat, t, y, wk, mirror, base_offset, base_pre, base_post, seg, abd_sign,
        prior_w, ratio, scale[0], pos, jac, world,
    )  # fmt: skip
    mu = 1e-3
    it = 0
    metric = weights.copy()
    pws, piw = workspace()
    started = not constrain
    while it < max_iter:
        it += 1
        local_fk_jacobian(ang, base_offset, base_pre, base_post, seg, abd_sign, pos, jac, True)
        _quat_to_matrix(quat[0], quat[1], quat[2], quat[3], R)
        H[:, :] = 0.0
        g[:] = 0.0
        sc = scale[0]
        sx = -sc if mirror else sc
        for k in range(21):
            if wk[k] <= 0:
                continue
            px, py, pz = sx * pos[k, 0], sc * pos[k, 1], sc * pos[k, 2]
            v0 = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz
            v1 = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz
            v2 = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz
            # angles: s R M d(local)
            for c in range(21):
                jx, jy, jz = sx * jac[k, 0, c], sc * jac[k, 1, c], sc * jac[k, 2, c]
                for i in range(3):
                    Jk[i, c] = R[i, 0] * jx + R[i, 1] * jy + R[i, 2] * jz
            if fit_scale:
                Jk[0, 27], Jk[1, 27], Jk[2, 27] = v0 / sc, v1 / sc, v2 / sc
            # rotation increment: d(exp([d]) v) = d x v = -[v]x d
            Jk[0, 21], Jk[0, 22], Jk[0, 23] = 0.0, v2, -v1
            Jk[1, 21], Jk[1, 22], Jk[1, 23] = -v2, 0.0, v0
            Jk[2, 21], Jk[2, 22], Jk[2, 23] = v1, -v0, 0.0
            for i in range(3):
                for c in range(24, 27):
                    Jk[i, c] = 1.0 if c - 24 == i else 0.0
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
            if prior_w[f] > 0:
                kd = 5 + 4 * f + 3
                kp = kd - 1
                e = ang[kd] - ratio * ang[kp]
                pw = prior_w[f]
                g[kd] += pw * e
                g[kp] += -ratio * pw * e
                H[kd, kd] += pw
                H[kp, kp] += pw * ratio * ratio
                H[kp, kd] += -pw * ratio
        for a in range(npar):
            for b in range(a):
                H[a, b] = H[b, a]
        if constrain:
            # Project in the fit's own metric (the diagonal of J^T J): a correction goes to
            # the angles the keypoints say least about, e.g. DIP before PIP.
            hmax = 0.0
            for c in range(21):
                hmax = max(hmax, H[c, c])
            for c in range(21):
                metric[c] = H[c, c] + 1e-6 * hmax + 1e-300
        if not started:
            # start from the projection of the unconstrained fit
            started = True
            for c in range(21):
                full[c] = ang[c]
            project_one_ws(
                full, -1, lim, ratio, tol, inter, bounds, infl, mid_max, gap, metric, proj,
                pws, piw,
            )  # fmt: skip
            for c in range(21):
                ang[c] = proj[c]
            cost = _world_cost(
                ang, quat, t, y, wk, mirror, base_offset, base_pre, base_post, seg, abd_sign,
                prior_w, ratio, scale[0], pos, jac, world,
            )  # fmt: skip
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
            for c in range(21):
                trial_ang[c] = min(max(ang[c] - delta[c], box[c, 0]), box[c, 1])
            if constrain:
                for c in range(21):
                    full[c] = trial_ang[c]
                project_one_ws(
                    full, -1, lim, ratio, tol, inter, bounds, infl, mid_max, gap, metric, proj,
                    pws, piw,
                )  # fmt: skip
                for c in range(21):
                    trial_ang[c] = proj[c]
            _rotate_quat(quat, -delta[21:24], trial_q)
            for i in range(3):
                trial_t[i] = t[i] - delta[24 + i]
            trial_s = scale[0] - delta[27] if fit_scale else scale[0]
            trial_cost = _world_cost(
                trial_ang, trial_q, trial_t, y, wk, mirror, base_offset, base_pre, base_post,
                seg, abd_sign, prior_w, ratio, trial_s, pos, jac, world,
            )  # fmt: skip
            if trial_cost <= cost:
                step = 0.0
                for c in range(21):
                    step = max(step, abs(trial_ang[c] - ang[c]))
                    ang[c] = trial_ang[c]
                for i in range(4):
                    quat[i] = trial_q[i]
                for i in range(3):
                    t[i] = trial_t[i]
                scale[0] = trial_s
                converged = cost - trial_cost <= 1e-14 + 1e-9 * cost or step < step_tol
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
    ang: FloatArray,
    quat: FloatArray,
    t: FloatArray,
    mirror: bool,
    base_offset: FloatArray,
    base_pre: FloatArray,
    base_post: FloatArray,
    seg: FloatArray,
    abd_sign: FloatArray,
) -> FloatArray:
    """(21, 3) world keypoints of the fitted model (wrist angles zero)."""
    pos = np.empty((21, 3))
    jac = np.empty((21, 3, 21))
    world = np.empty((21, 3))
    wk = np.zeros(21)
    _world_cost(
        ang, quat, t, np.zeros((21, 3)), wk, mirror, base_offset, base_pre, base_post, seg,
        abd_sign, np.zeros(4), 0.0, 1.0, pos, jac, world,
    )  # fmt: skip
    return world
