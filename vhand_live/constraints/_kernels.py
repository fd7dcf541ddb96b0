"""Numba kernels of the constraint engine: an exact weighted projection, batched.

The constraint set splits into independent blocks of joint-space variables:

- the four finger MCP flexions (inter-finger bounds, subrange dependent),
- each finger's (PIP, DIP) pair (the DIP ~ ratio * PIP band),
- (ring, pinky) MCP abduction (the pinky may not spread more than a gap from the ring),
- every other DOF on its own (a box, plus the middle finger's abduction bound).

The weighted nearest point of a product of sets is the product of the blocks' nearest points,
so each block is solved on its own. A block with linear inequalities is a tiny strictly convex
QP (diagonal Hessian), solved exactly by the Goldfarb-Idnani dual active-set method (finite,
no tolerance-driven iteration: the result satisfies the active constraints to round-off).

The MCP block (symmetric rule, used when no joint is active: every finger acts on every
other, ``|mcp_p - mcp_a| <= factor[a, p, subrange(mcp_a)]`` for all ordered pairs) is not
convex: each finger's influence factor depends on which subrange its own flexion is in.
The feasible set is the union of 81 closed convex cells (one subrange per finger, boundaries
closed on both sides, a boundary value taking the looser lower subrange when the pose is
tested). The exact nearest point is the best of the cells' nearest points; cells whose box
distance alone exceeds the best so far are skipped, which leaves a handful in practice.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# A constraint counts as violated above this many degrees; the QP makes the active ones hold
# to round-off (~1e-13 deg), so results are feasible to far better than the tests' 1e-9.
VIOLATION_TOL = 1e-10
_MCP = np.array([5, 9, 13, 17], dtype=np.int64)
_PIP = np.array([7, 11, 15, 19], dtype=np.int64)
_DIP = np.array([8, 12, 16, 20], dtype=np.int64)
_MIDDLE_ABD = 10
_RING_ABD = 14
_PINKY_ABD = 18
_NUM_CELLS = 81


@numba.njit(cache=True)
def _solve_small(M: FloatArray, rhs: FloatArray, n: int, out: FloatArray) -> bool:
    """Solve the leading ``n x n`` system ``M out = rhs`` by Gaussian elimination (pivoting)."""
    a = M[:n, :n].copy()
    v = rhs[:n].copy()
    for c in range(n):
        piv = c
        for r in range(c + 1, n):
            if abs(a[r, c]) > abs(a[piv, c]):
                piv = r
        if abs(a[piv, c]) < 1e-300:
            return False
        if piv != c:
            for k in range(n):
                a[c, k], a[piv, k] = a[piv, k], a[c, k]
            v[c], v[piv] = v[piv], v[c]
        for r in range(c + 1, n):
            f = a[r, c] / a[c, c]
            for k in range(c, n):
                a[r, k] -= f * a[c, k]
            v[r] -= f * v[c]
    for c in range(n - 1, -1, -1):
        s = v[c]
        for k in range(c + 1, n):
            s -= a[c, k] * out[k]
        out[c] = s / a[c, c]
    return True


@numba.njit(cache=True)
def qp_diag(
    x0: FloatArray, w: FloatArray, A: FloatArray, b: FloatArray, m: int, x: FloatArray
) -> bool:
    """Minimise ``sum_j w_j (x_j - x0_j)^2`` subject to ``A[:m] x <= b[:m]``.

    Goldfarb-Idnani dual active-set method for a diagonal Hessian. Returns False when the
    constraints are infeasible (``x`` is then meaningless). ``n = len(x0) <= 4``.
    """
    n = x0.shape[0]
    for j in range(n):
        x[j] = x0[j]
    winv = 1.0 / w
    act = np.empty(n + 1, dtype=np.int64)
    is_act = np.zeros(m, dtype=np.bool_)
    u = np.zeros(m)
    M = np.empty((n, n))
    rhs = np.empty(n)
    r = np.zeros(n)
    z = np.empty(n)
    na = 0
    for _outer in range(8 * m + 8):
        p = -1
        worst = VIOLATION_TOL
        for i in range(m):
            if is_act[i]:
                continue
            s = -b[i]
            for j in range(n):
                s += A[i, j] * x[j]
            if s > worst:
                worst = s
                p = i
        if p < 0:
            return True
        norm_p = 0.0
        for j in range(n):
            norm_p += A[p, j] * A[p, j] * winv[j]
        if norm_p == 0.0:
            return False  # a violated constant row: 0 <= b fails
        up = 0.0
        added = False
        for _inner in range(8 * m + 8):
            for k in range(na):
                ik = act[k]
                acc = 0.0
                for j in range(n):
                    acc += A[ik, j] * winv[j] * A[p, j]
                rhs[k] = acc
                for ll in range(na):
                    il = act[ll]
                    acc = 0.0
                    for j in range(n):
                        acc += A[ik, j] * winv[j] * A[il, j]
                    M[k, ll] = acc
            if na > 0 and not _solve_small(M, rhs, na, r):
                return False
            for j in range(n):
                acc = A[p, j]
                for k in range(na):
                    acc -= A[act[k], j] * r[k]
                z[j] = winv[j] * acc
            az = 0.0
            s = -b[p]
            for j in range(n):
                az += A[p, j] * z[j]
                s += A[p, j] * x[j]
            t2 = np.inf
            if az > 1e-12 * norm_p:
                t2 = max(s, 0.0) / az
            t1 = np.inf
            kdrop = -1
            for k in range(na):
                if r[k] > 1e-12:
                    ratio = u[act[k]] / r[k]
                    if ratio < t1:
                        t1 = ratio
                        kdrop = k
            if t1 == np.inf and t2 == np.inf:
                return False
            t = min(t1, t2)
            if t2 < np.inf:
                for j in range(n):
                    x[j] -= t * z[j]
            for k in range(na):
                u[act[k]] -= t * r[k]
            up += t
            if t2 <= t1:
                act[na] = p
                na += 1
                is_act[p] = True
                u[p] = up
                added = True
                break
            dropped = act[kdrop]
            is_act[dropped] = False
            u[dropped] = 0.0
            for k in range(kdrop, na - 1):
                act[k] = act[k + 1]
            na -= 1
        if not added:
            return False
    return False


@numba.njit(cache=True, inline="always")
def _subrange(theta: float, bounds: FloatArray) -> int:
    if theta <= bounds[0]:
        return 0
    if theta <= bounds[1]:
        return 1
    return 2


@numba.njit(cache=True)
def _mcp_violation(x: FloatArray, bounds: FloatArray, infl: FloatArray) -> float:
    """Largest inter-finger violation (deg) of four MCP flexions."""
    worst = 0.0
    for a in range(4):
        sa = _subrange(x[a], bounds)
        for p in range(4):
            if p != a:
                v = abs(x[p] - x[a]) - infl[a, p, sa]
                if v > worst:
                    worst = v
    return worst


@numba.njit(cache=True)
def _cell_interval(lo: float, hi: float, s: int, bounds: FloatArray) -> tuple[float, float]:
    if s == 0:
        return lo, min(hi, bounds[0])
    if s == 1:
        return max(lo, bounds[0]), min(hi, bounds[1])
    return max(lo, bounds[1]), hi


@numba.njit(cache=True)
def _project_mcp(
    x0: FloatArray,
    w: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    bounds: FloatArray,
    infl: FloatArray,
    out: FloatArray,
) -> bool:
    """Exact weighted nearest point of the four MCP flexions under the symmetric rule."""
    # The box holds every cell, so its nearest point (the clipped input), when feasible, is
    # the answer: the common case for streams, and for every input inside the limits.
    for k in range(4):
        out[k] = min(max(x0[k], lo[k]), hi[k])
    if _mcp_violation(out, bounds, infl) <= VIOLATION_TOL:
        return True
    A = np.zeros((20, 4))
    b = np.zeros(20)
    x = np.empty(4)
    cell_lo = np.empty(4)
    cell_hi = np.empty(4)
    best = np.inf
    found = False
    sub = np.empty(4, dtype=np.int64)
    first = 0
    scale = 1
    for k in range(4):
        first += _subrange(out[k], bounds) * scale
        scale *= 3
    for step in range(_NUM_CELLS):
        # Visit the clipped input's own cell first: it is usually the best, and its cost then
        # prunes most other cells by their box distance alone.
        cell = first if step == 0 else (step - 1 if step - 1 < first else step)
        code = cell
        lower_bound = 0.0
        empty = False
        for k in range(4):
            sub[k] = code % 3
            code //= 3
            clo, chi = _cell_interval(lo[k], hi[k], sub[k], bounds)
            if clo > chi:
                empty = True
                break
            cell_lo[k] = clo
            cell_hi[k] = chi
            if x0[k] < clo:
                lower_bound += w[k] * (clo - x0[k]) ** 2
            elif x0[k] > chi:
                lower_bound += w[k] * (x0[k] - chi) ** 2
        if empty or lower_bound >= best:
            continue
        A[:, :] = 0.0
        m = 0
        for k in range(4):
            A[m, k] = 1.0
            b[m] = cell_hi[k]
            A[m + 1, k] = -1.0
            b[m + 1] = -cell_lo[k]
            m += 2
        for i in range(4):
            for j in range(i + 1, 4):
                bound = min(infl[i, j, sub[i]], infl[j, i, sub[j]])
                if bound == np.inf:
                    continue
                A[m, j], A[m, i], b[m] = 1.0, -1.0, bound
                A[m + 1, j], A[m + 1, i], b[m + 1] = -1.0, 1.0, bound
                m += 2
        if not qp_diag(x0, w, A, b, m, x):
            continue
        cost = 0.0
        for k in range(4):
            # Round-off may leave x a hair outside its cell, where the pose test would use
            # another subrange: clip it in.
            x[k] = min(max(x[k], cell_lo[k]), cell_hi[k])
            cost += w[k] * (x[k] - x0[k]) ** 2
        if cost < best:
            best = cost
            found = True
            for k in range(4):
                out[k] = x[k]
    return found


@numba.njit(cache=True)
def _project_pair(
    x0a: float,
    x0b: float,
    wa: float,
    wb: float,
    A: FloatArray,
    b: FloatArray,
    m: int,
    pinned: int,
    out: FloatArray,
) -> bool:
    """Nearest point of a two-variable block ``A[:m] (xa, xb) <= b``; ``pinned`` = 0, 1 or -1."""
    x0 = np.array([x0a, x0b])
    w = np.array([wa, wb])
    if pinned < 0:
        # Nearest point of the box first: when it also satisfies the coupling it is the answer.
        out[0] = min(max(x0a, -b[1]), b[0])
        out[1] = min(max(x0b, -b[3]), b[2])
        feasible = True
        for row in range(4, m):
            if A[row, 0] * out[0] + A[row, 1] * out[1] - b[row] > VIOLATION_TOL:
                feasible = False
        if feasible:
            return True
    else:
        for row in range(m):
            b[row] -= A[row, pinned] * x0[pinned]
            A[row, pinned] = 0.0
    return qp_diag(x0, w, A, b, m, out)


@numba.njit(cache=True)
def pinned_range(
    dof: int,
    lim: FloatArray,
    ratio: float,
    tol: FloatArray,
    mid_max: float,
    gap: float,
) -> tuple[float, float]:
    """The values the held DOF can take for which the rest of its block can be satisfied."""
    lo, hi = lim[dof, 0], lim[dof, 1]
    for k in range(4):
        t = tol[k]
        if t == np.inf:
            continue
        p, d = _PIP[k], _DIP[k]
        if dof == p:
            lo = max(lo, (lim[d, 0] - t) / ratio)
            hi = min(hi, (lim[d, 1] + t) / ratio)
        elif dof == d:
            lo = max(lo, ratio * lim[p, 0] - t)
            hi = min(hi, ratio * lim[p, 1] + t)
    if dof == _MIDDLE_ABD:
        lo = max(lo, -mid_max)
        hi = min(hi, mid_max)
    if gap != np.inf:
        if dof == _RING_ABD:
            lo = max(lo, lim[_PINKY_ABD, 0] - gap)
        elif dof == _PINKY_ABD:
            hi = min(hi, lim[_RING_ABD, 1] + gap)
    return lo, hi


@numba.njit(cache=True)
def project_one(
    ang: FloatArray,
    pinned: int,
    lim: FloatArray,
    ratio: float,
    tol: FloatArray,
    inter: bool,
    bounds: FloatArray,
    infl: FloatArray,
    mid_max: float,
    gap: float,
    w: FloatArray,
    out: FloatArray,
) -> None:
    """Nearest feasible angles (weighted) to ``ang``; DOF ``pinned`` (or -1) is held fixed.

    With ``pinned = -1`` every finger exerts its influence on every other (the symmetric
    inter-finger rule, solved exactly over the 81 subrange cells). With a held DOF the
    interactive rule applies: the held DOF is clamped to the values its block can accommodate
    and kept; if it is an MCP flexion, each passive finger is moved into ``held +- factor``
    (paper section 3), otherwise the MCP flexions only keep their limits.
    """
    src = ang.copy()
    if pinned >= 0:
        plo, phi = pinned_range(pinned, lim, ratio, tol, mid_max, gap)
        src[pinned] = min(max(src[pinned], plo), phi)
    for j in range(24):
        out[j] = min(max(src[j], lim[j, 0]), lim[j, 1])
    if pinned >= 0:
        out[pinned] = src[pinned]
    # middle abduction: a box intersected with |x| <= mid_max
    mlo = max(lim[_MIDDLE_ABD, 0], -mid_max)
    mhi = min(lim[_MIDDLE_ABD, 1], mid_max)
    out[_MIDDLE_ABD] = min(max(src[_MIDDLE_ABD], mlo), mhi)
    pair = np.empty(2)
    A = np.zeros((6, 2))
    b = np.zeros(6)
    # PIP/DIP bands
    for k in range(4):
        t = tol[k]
        if t == np.inf:
            continue
        p, d = _PIP[k], _DIP[k]
        hold = 0 if pinned == p else (1 if pinned == d else -1)
        for attempt in range(2):
            A[:, :] = 0.0
            A[0, 0], b[0] = 1.0, lim[p, 1]
            A[1, 0], b[1] = -1.0, -lim[p, 0]
            A[2, 1], b[2] = 1.0, lim[d, 1]
            A[3, 1], b[3] = -1.0, -lim[d, 0]
            A[4, 0], A[4, 1], b[4] = -ratio, 1.0, t
            A[5, 0], A[5, 1], b[5] = ratio, -1.0, t
            h = hold if attempt == 0 else -1
            if _project_pair(src[p], src[d], w[p], w[d], A, b, 6, h, pair):
                # round-off may leave a hair outside the box; clipping keeps reruns exact
                out[p] = min(max(pair[0], lim[p, 0]), lim[p, 1])
                out[d] = min(max(pair[1], lim[d, 0]), lim[d, 1])
                break
    # ring follows pinky in abduction
    if gap != np.inf:
        hold = 0 if pinned == _RING_ABD else (1 if pinned == _PINKY_ABD else -1)
        for attempt in range(2):
            A[:, :] = 0.0
            A[0, 0], b[0] = 1.0, lim[_RING_ABD, 1]
            A[1, 0], b[1] = -1.0, -lim[_RING_ABD, 0]
            A[2, 1], b[2] = 1.0, lim[_PINKY_ABD, 1]
            A[3, 1], b[3] = -1.0, -lim[_PINKY_ABD, 0]
            A[4, 0], A[4, 1], b[4] = -1.0, 1.0, gap
            h = hold if attempt == 0 else -1
            if _project_pair(
                src[_RING_ABD], src[_PINKY_ABD], w[_RING_ABD], w[_PINKY_ABD], A, b, 5, h, pair
            ):
                out[_RING_ABD] = min(max(pair[0], lim[_RING_ABD, 0]), lim[_RING_ABD, 1])
                out[_PINKY_ABD] = min(max(pair[1], lim[_PINKY_ABD, 0]), lim[_PINKY_ABD, 1])
                break
    # inter-finger MCP flexion
    if inter:
        held = -1
        for k in range(4):
            if pinned == _MCP[k]:
                held = k
        if pinned < 0:
            x0 = np.empty(4)
            wm = np.empty(4)
            lo = np.empty(4)
            hi = np.empty(4)
            for k in range(4):
                j = _MCP[k]
                x0[k] = src[j]
                wm[k] = w[j]
                lo[k] = lim[j, 0]
                hi[k] = lim[j, 1]
            res = np.empty(4)
            _project_mcp(x0, wm, lo, hi, bounds, infl, res)
            for k in range(4):
                out[_MCP[k]] = res[k]
        elif held >= 0:
            # The paper's rule: each passive finger into active +- factor(active's subrange).
            a = _MCP[held]
            sa = _subrange(out[a], bounds)
            for k in range(4):
                if k == held:
                    continue
                j = _MCP[k]
                f = infl[held, k, sa]
                blo = max(lim[j, 0], out[a] - f)
                bhi = min(lim[j, 1], out[a] + f)
                if blo <= bhi:
                    out[j] = min(max(src[j], blo), bhi)


@numba.njit(cache=True)
def violation_one(
    ang: FloatArray,
    active: int,
    lim: FloatArray,
    ratio: float,
    tol: FloatArray,
    inter: bool,
    bounds: FloatArray,
    infl: FloatArray,
    mid_max: float,
    gap: float,
) -> float:
    """Largest violation (deg) of any enabled constraint; 0 for a feasible pose.

    ``active`` = -1 tests the symmetric inter-finger rule of :func:`project_one`; an MCP
    flexion column tests only that finger's influence (the interactive rule); any other
    column tests no inter-finger constraint (nothing flexes at an MCP actively).
    """
    worst = 0.0
    for j in range(24):
        worst = max(worst, lim[j, 0] - ang[j], ang[j] - lim[j, 1])
    worst = max(worst, abs(ang[_MIDDLE_ABD]) - mid_max)
    for k in range(4):
        if tol[k] != np.inf:
            worst = max(worst, abs(ang[_DIP[k]] - ratio * ang[_PIP[k]]) - tol[k])
    if gap != np.inf:
        worst = max(worst, ang[_PINKY_ABD] - ang[_RING_ABD] - gap)
    if inter:
        if active < 0:
            x = np.empty(4)
            for k in range(4):
                x[k] = ang[_MCP[k]]
            worst = max(worst, _mcp_violation(x, bounds, infl))
        else:
            for a in range(4):
                if _MCP[a] != active:
                    continue
                sa = _subrange(ang[active], bounds)
                for p in range(4):
                    if p != a:
                        worst = max(worst, abs(ang[_MCP[p]] - ang[active]) - infl[a, p, sa])
    return worst


@numba.njit(cache=True, parallel=True)
def _project_parallel(
    ang: FloatArray,
    pinned: int,
    lim: FloatArray,
    ratio: float,
    tol: FloatArray,
    inter: bool,
    bounds: FloatArray,
    infl: FloatArray,
    mid_max: float,
    gap: float,
    w: FloatArray,
    out: FloatArray,
) -> None:
    for i in numba.prange(ang.shape[0]):
        project_one(ang[i], pinned, lim, ratio, tol, inter, bounds, infl, mid_max, gap, w, out[i])


@numba.njit(cache=True)
def _project_serial(
    ang: FloatArray,
    pinned: int,
    lim: FloatArray,
    ratio: float,
    tol: FloatArray,
    inter: bool,
    bounds: FloatArray,
    infl: FloatArray,
    mid_max: float,
    gap: float,
    w: FloatArray,
    out: FloatArray,
) -> None:
    for i in range(ang.shape[0]):
        project_one(ang[i], pinned, lim, ratio, tol, inter, bounds, infl, mid_max, gap, w, out[i])


@numba.njit(cache=True)
def violation_batch(
    ang: FloatArray,
    active: int,
    lim: FloatArray,
    ratio: float,
    tol: FloatArray,
    inter: bool,
    bounds: FloatArray,
    infl: FloatArray,
    mid_max: float,
    gap: float,
) -> FloatArray:
    """(N,) largest violation per pose, degrees."""
    out = np.empty(ang.shape[0])
    for i in range(ang.shape[0]):
        out[i] = violation_one(ang[i], active, lim, ratio, tol, inter, bounds, infl, mid_max, gap)
    return out


# Below this batch size the thread pool's start-up costs more than it saves.
PARALLEL_MIN_BATCH = 256


def project_batch(
    ang: FloatArray,
    pinned: int,
    lim: FloatArray,
    ratio: float,
    tol: FloatArray,
    inter: bool,
    bounds: FloatArray,
    infl: FloatArray,
    mid_max: float,
    gap: float,
    w: FloatArray,
) -> FloatArray:
    """(N, 24) projection of (N, 24) angles; see :func:`project_one`."""
    out = np.empty_like(ang)
    kernel = _project_parallel if ang.shape[0] >= PARALLEL_MIN_BATCH else _project_serial
    kernel(ang, pinned, lim, ratio, tol, inter, bounds, infl, mid_max, gap, w, out)
    return out
