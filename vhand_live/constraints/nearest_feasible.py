"""Numba kernels of the constraint engine: an exact weighted projection, batched.

The constraint set splits into independent blocks of joint-space variables:

- the four finger MCP flexions (inter-finger bounds, subrange dependent),
- each finger's (PIP, DIP) pair (the DIP ~ ratio * PIP band),
- (ring, pinky) MCP abduction (the pinky may not spread more than a gap from the ring),
- every other DOF on its own (a box, plus the middle finger's abduction bound).

The weighted nearest point of a product of sets is the product of the blocks' nearest points,
so each block is solved on its own. A two-variable block (a box and a band) has a closed-form
nearest point (:func:`_band_pair`). The MCP cells are tiny strictly convex QPs (diagonal
Hessian), solved exactly by the Goldfarb-Idnani dual active-set method (finite, no
tolerance-driven iteration: the result satisfies the active constraints to round-off).

The MCP block (symmetric rule, used when no joint is active: every finger acts on every
other, ``|mcp_p - mcp_a| <= factor[a, p, subrange(mcp_a)]`` for all ordered pairs) is not
convex: each finger's influence factor depends on which subrange its own flexion is in.
The feasible set is the union of 81 closed convex cells (one subrange per finger, boundaries
closed on both sides, a boundary value taking the looser lower subrange when the pose is
tested). The exact nearest point is the best of the cells' nearest points: every cell gets a
lower bound, and the cells are solved best first while their bound is below the best cost found
(see :func:`_project_mcp`). A cell's nearest point is first taken from the two finger pairs that
gave its bound (:func:`_cell_by_split`, exact when it satisfies the cell), then guessed in closed
form (which pair constraints are active; a guess counts only once its KKT conditions prove it,
see :func:`_cell_by_active_set`); the QP solves the rest.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from vhand_live.kernel_cache import guard_kernel_cache
from vhand_live.model.dofs import DIP_FLEX, MCP_ABD, MCP_FLEX, NUM_DOFS, PIP_FLEX

guard_kernel_cache()  # before any kernel of this module loads from numba's cache

FloatArray = NDArray[np.float64]

# A constraint counts as violated above this many degrees; the QP makes the active ones hold
# to round-off (~1e-13 deg), so results are feasible to far better than the tests' 1e-9.
VIOLATION_TOL = 1e-10
# DOF columns from model.dofs (numba freezes module-level arrays and ints as constants).
# Fingers in model.dofs.FINGERS order: index, middle, ring, pinky.
_MCP = np.array(MCP_FLEX, dtype=np.int64)
_PIP = np.array(PIP_FLEX, dtype=np.int64)
_DIP = np.array(DIP_FLEX, dtype=np.int64)
_MIDDLE_ABD: int = MCP_ABD[1]
_RING_ABD: int = MCP_ABD[2]
_PINKY_ABD: int = MCP_ABD[3]


_QP_MAX_N = 4
_QP_MAX_M = 20
# Per-pose scratch (see the carving in _project_mcp and project_one_ws).
_WS_FLOATS = 446
_WS_INTS = 128


@numba.njit(cache=True)
def _solve_small(
    M: FloatArray, rhs: FloatArray, n: int, scratch: FloatArray, out: FloatArray
) -> bool:
    """Solve ``M out = rhs`` for the leading ``n x n`` of a flat row-major ``M`` (stride 4),
    Gaussian elimination with partial pivoting in ``scratch`` (>= 20 floats)."""
    a = scratch[:16]
    v = scratch[16:20]
    for i in range(n):
        v[i] = rhs[i]
        for k in range(n):
            a[4 * i + k] = M[4 * i + k]
    for c in range(n):
        piv = c
        for r in range(c + 1, n):
            if abs(a[4 * r + c]) > abs(a[4 * piv + c]):
                piv = r
        if abs(a[4 * piv + c]) < 1e-300:
            return False
        if piv != c:
            for k in range(n):
                a[4 * c + k], a[4 * piv + k] = a[4 * piv + k], a[4 * c + k]
            v[c], v[piv] = v[piv], v[c]
        for r in range(c + 1, n):
            f = a[4 * r + c] / a[4 * c + c]
            for k in range(c, n):
                a[4 * r + k] -= f * a[4 * c + k]
            v[r] -= f * v[c]
    for c in range(n - 1, -1, -1):
        acc = v[c]
        for k in range(c + 1, n):
            acc -= a[4 * c + k] * out[k]
        out[c] = acc / a[4 * c + c]
    return True


@numba.njit(cache=True)
def qp_workspace() -> tuple[FloatArray, NDArray[np.int64]]:
    """Scratch arrays for :func:`qp_diag_ws` (allocate once, reuse for many solves)."""
    return np.empty(_QP_MAX_M + 64), np.empty(_QP_MAX_M + _QP_MAX_N + 1, dtype=np.int64)


@numba.njit(cache=True)
def qp_diag(
    x0: FloatArray, w: FloatArray, A: FloatArray, b: FloatArray, m: int, x: FloatArray
) -> bool:
    """Minimise ``sum_j w_j (x_j - x0_j)^2`` subject to ``A[:m] x <= b[:m]``.

    Goldfarb-Idnani dual active-set method for a diagonal Hessian (``n = len(x0) <= 4``,
    ``m <= 20``). Returns False when the constraints are infeasible (``x`` is then
    meaningless).
    """
    fws, iws = qp_workspace()
    return qp_diag_ws(x0, w, A, b, m, x, fws, iws)


@numba.njit(cache=True)
def qp_diag_ws(
    x0: FloatArray,
    w: FloatArray,
    A: FloatArray,
    b: FloatArray,
    m: int,
    x: FloatArray,
    fws: FloatArray,
    iws: NDArray[np.int64],
) -> bool:
    """:func:`qp_diag` with caller-provided scratch from :func:`qp_workspace`."""
    n = x0.shape[0]
    u = fws[:m]
    M = fws[_QP_MAX_M : _QP_MAX_M + 16]
    rhs = fws[_QP_MAX_M + 16 : _QP_MAX_M + 20]
    r = fws[_QP_MAX_M + 20 : _QP_MAX_M + 24]
    z = fws[_QP_MAX_M + 24 : _QP_MAX_M + 28]
    winv = fws[_QP_MAX_M + 28 : _QP_MAX_M + 32]
    scratch = fws[_QP_MAX_M + 32 : _QP_MAX_M + 52]
    act = iws[: _QP_MAX_N + 1]
    is_act = iws[_QP_MAX_N + 1 : _QP_MAX_N + 1 + m]
    for j in range(n):
        x[j] = x0[j]
        winv[j] = 1.0 / w[j]
    for i in range(m):
        u[i] = 0.0
        is_act[i] = 0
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
            # r = (N W^-1 N^T)^-1 N W^-1 a_p and z = W^-1 (a_p - N^T r) for the active rows N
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
                    M[4 * k + ll] = acc
            if na > 0 and not _solve_small(M, rhs, na, scratch, r):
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
            t2 = np.inf  # full step: row p becomes active
            if az > 1e-12 * norm_p:
                t2 = max(s, 0.0) / az
            t1 = np.inf  # partial step: an active row's multiplier reaches zero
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
                is_act[p] = 1
                u[p] = up
                added = True
                break
            dropped = act[kdrop]
            is_act[dropped] = 0
            u[dropped] = 0.0
            for k in range(kdrop, na - 1):
                act[k] = act[k + 1]
            na -= 1
        if not added:
            return False
    return False


@numba.njit(cache=True, inline="always")
def _subrange(theta: float, bounds: FloatArray) -> int:
    # 0 up to bounds[0], 1 up to bounds[1], else 2, without branches: on scattered input a
    # mispredicted branch costs more than the whole sum
    return 2 - int(theta <= bounds[0]) - int(theta <= bounds[1])


@numba.njit(cache=True, inline="always")
def _pair_violation(
    xi: float, xj: float, i: int, j: int, si: int, sj: int, infl: FloatArray
) -> float:
    # the larger of the two ordered rules' violations, |xi - xj| - infl[i, j, si] and
    # |xi - xj| - infl[j, i, sj]: the same number (subtraction rounds monotonically)
    return abs(xj - xi) - min(infl[i, j, si], infl[j, i, sj])


@numba.njit(cache=True)
def _mcp_violation(x: FloatArray, bounds: FloatArray, infl: FloatArray) -> float:
    """Largest inter-finger violation (deg) of four MCP flexions (0 when none)."""
    x0, x1, x2, x3 = x[0], x[1], x[2], x[3]
    s0, s1 = _subrange(x0, bounds), _subrange(x1, bounds)
    s2, s3 = _subrange(x2, bounds), _subrange(x3, bounds)
    return max(
        0.0,
        _pair_violation(x0, x1, 0, 1, s0, s1, infl),
        _pair_violation(x0, x2, 0, 2, s0, s2, infl),
        _pair_violation(x0, x3, 0, 3, s0, s3, infl),
        _pair_violation(x1, x2, 1, 2, s1, s2, infl),
        _pair_violation(x1, x3, 1, 3, s1, s3, infl),
        _pair_violation(x2, x3, 2, 3, s2, s3, infl),
    )


@numba.njit(cache=True)
def _cell_interval(lo: float, hi: float, s: int, bounds: FloatArray) -> tuple[float, float]:
    if s == 0:
        return lo, min(hi, bounds[0])
    if s == 1:
        return max(lo, bounds[0]), min(hi, bounds[1])
    return max(lo, bounds[1]), hi


@numba.njit(cache=True)
def _band_pair(
    x0a: float,
    x0b: float,
    wa: float,
    wb: float,
    alo: float,
    ahi: float,
    blo: float,
    bhi: float,
    slope: float,
    clo: float,
    chi: float,
    hold: int,
    out: FloatArray,
) -> bool:
    """Exact weighted nearest point of ``{a in [alo, ahi], b in [blo, bhi],
    clo <= b - slope * a <= chi}`` (``slope > 0``) to ``(x0a, x0b)``, closed form.

    ``hold`` = 0 or 1 keeps that coordinate (False if no point of the set has it).
    Why it is exact: if the box's nearest point (the clipped input) violates one side of the
    band, the optimum lies on that side's line (else a point between them would be closer), and
    on a line the problem is a one-dimensional convex quadratic on an interval.
    """
    if hold == 0:
        lo = max(blo, slope * x0a + clo)
        hi = min(bhi, slope * x0a + chi)
        if lo > hi:
            return False
        out[0] = x0a
        out[1] = min(max(x0b, lo), hi)
        return True
    if hold == 1:
        lo = max(alo, (x0b - chi) / slope)
        hi = min(ahi, (x0b - clo) / slope)
        if lo > hi:
            return False
        out[0] = min(max(x0a, lo), hi)
        out[1] = x0b
        return True
    a = min(max(x0a, alo), ahi)
    b = min(max(x0b, blo), bhi)
    gap = b - slope * a
    inside = clo - VIOLATION_TOL <= gap <= chi + VIOLATION_TOL
    # Both answers are computed and one is selected (no branch on the data, as in
    # :func:`_subrange`); the line's is unused, and may be inf, when the clipped point is in.
    c = chi if gap > chi else clo
    # on the line b = slope * a + c, with both coordinates in their boxes
    lo = max(alo, (blo - c) / slope)
    hi = min(ahi, (bhi - c) / slope)
    t = (wa * x0a + wb * slope * (x0b - c)) / (wa + wb * slope * slope)
    t = min(max(t, lo), hi)
    out[0] = a if inside else t
    out[1] = b if inside else min(max(slope * t + c, blo), bhi)
    return inside or lo <= hi


# Finger pairs (i < j) and the three ways to split four fingers into two disjoint pairs.
_PAIRS = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]], dtype=np.int64)
_SPLITS = np.array([[0, 5], [1, 4], [2, 3]], dtype=np.int64)  # rows index _PAIRS


# Most multiplier or violation round-off the active-set guess accepts (deg, times a weight).
_KKT_TOL = 1e-9
_KKT_MAX_STEPS = 10


@numba.njit(cache=True)
def _cell_by_active_set(
    x0: FloatArray,
    w: FloatArray,
    cell_min: FloatArray,
    cell_max: FloatArray,
    pair_max: FloatArray,
    x: FloatArray,
    fs: FloatArray,
    js: NDArray[np.int64],
    n_start: int = 0,
) -> bool:
    """Nearest point ``x`` of ``{cell_min <= x <= cell_max, |x_i - x_j| <= pair_max[4i + j]}``
    by guessing the active pair constraints, each guess solved in closed form and the answer
    proven optimal by its KKT conditions; False when no guess is proven (the caller then runs
    the QP), never a wrong point.

    A guess is a forest of pair constraints held as equalities (``x_i - x_j = sign * bound``):
    in each tree every finger is the tree's one free value plus a fixed offset, so the tree's
    boxes make an interval for that value and its weighted nearest point is a clip (exact for
    the equalities and all boxes). The multiplier of a tree edge is then the summed gradient
    ``w_k (x_k - x0_k)`` of the side cut off from the tree's root (the finger whose box
    clipped the tree's value, which takes up the rest). If every multiplier has the right sign
    and ``x`` satisfies every pair constraint, ``x`` satisfies the KKT conditions of this
    convex QP, so it is its minimum. Guesses grow from none (the clipped input) by the most
    violated pair and shrink by a multiplier of the wrong sign, at most ``_KKT_MAX_STEPS``.
    ``fs``: >= 15 floats, ``js``: >= 18 ints of scratch. The first guess may be given:
    ``n_start`` (<= 3) pair constraints forming a forest, ``x_i - x_j = sign * bound`` with
    ``i, j, sign`` at ``js[8 + e]``, ``js[11 + e]``, ``fs[4 + e]`` (any guess is only a
    starting point: the answer is still proven by its KKT conditions).
    """
    off, sign, grad = fs[0:4], fs[4:7], fs[7:11]
    tree, root, edge_i, edge_j, side = js[0:4], js[4:8], js[8:11], js[11:14], js[14:18]
    ne = n_start
    for _step in range(_KKT_MAX_STEPS):
        for k in range(4):
            tree[k] = k
            off[k] = 0.0
        for e in range(ne):
            i, j = edge_i[e], edge_j[e]
            # x_j = x_i - sign * bound: move j's tree onto i's
            ti, tj = tree[i], tree[j]
            shift = off[i] - sign[e] * pair_max[4 * i + j] - off[j]
            for k in range(4):
                if tree[k] == tj:
                    tree[k] = ti
                    off[k] += shift
        for r in range(4):
            if tree[r] != r:
                continue
            t_lo, t_hi = -np.inf, np.inf
            k_lo = k_hi = r
            num = den = 0.0
            for k in range(4):
                if tree[k] == r:
                    if cell_min[k] - off[k] > t_lo:
                        t_lo, k_lo = cell_min[k] - off[k], k
                    if cell_max[k] - off[k] < t_hi:
                        t_hi, k_hi = cell_max[k] - off[k], k
                    num += w[k] * (x0[k] - off[k])
                    den += w[k]
            if t_lo > t_hi:
                return False
            t = num / den
            root[r] = r
            if t < t_lo:
                t, root[r] = t_lo, k_lo
            elif t > t_hi:
                t, root[r] = t_hi, k_hi
            for k in range(4):
                if tree[k] == r:
                    x[k] = t + off[k]
                    grad[k] = w[k] * (x[k] - x0[k])
        # multipliers: cut edge e, sum the gradient on the side away from the root
        worst, drop = -_KKT_TOL, -1
        for e in range(ne):
            i = edge_i[e]
            for k in range(4):
                side[k] = 0
            side[i] = 1
            for _ in range(3):
                for f in range(ne):
                    if f == e:
                        continue
                    a, b = edge_i[f], edge_j[f]
                    if side[a] != side[b]:
                        side[a] = side[b] = 1
            cut_off_i = side[root[tree[i]]] == 0  # the root is on j's side
            total = 0.0
            for k in range(4):
                if tree[k] == tree[i] and (side[k] == 1) == cut_off_i:
                    total += grad[k]
            mult = -total * sign[e] if cut_off_i else total * sign[e]
            if mult < worst:
                worst, drop = mult, e
        if drop >= 0:
            for e in range(drop, ne - 1):
                edge_i[e], edge_j[e], sign[e] = edge_i[e + 1], edge_j[e + 1], sign[e + 1]
            ne -= 1
            continue
        worst, add_i, add_j = VIOLATION_TOL, -1, -1
        for i in range(4):
            for j in range(i + 1, 4):
                v = abs(x[i] - x[j]) - pair_max[4 * i + j]
                if v > worst:
                    worst, add_i, add_j = v, i, j
        if add_i < 0:
            return True
        if tree[add_i] == tree[add_j]:
            return False  # a cycle: this method does not handle it
        edge_i[ne], edge_j[ne] = add_i, add_j
        sign[ne] = 1.0 if x[add_i] > x[add_j] else -1.0
        ne += 1
    return False


@numba.njit(cache=True)
def _solve_cell(
    x0: FloatArray,
    w: FloatArray,
    sub: NDArray[np.int64],
    cell_lo: FloatArray,
    cell_hi: FloatArray,
    infl: FloatArray,
    A_rows: FloatArray,
    b: FloatArray,
    fws: FloatArray,
    iws: NDArray[np.int64],
    x: FloatArray,
    fs: FloatArray,
    js: NDArray[np.int64],
    n_start: int = 0,
) -> float:
    """Nearest point ``x`` of one subrange cell; returns its cost (``inf`` if empty).

    ``cell_lo[3 * k + s]``, ``cell_hi[3 * k + s]``: finger k's interval in subrange s;
    ``A_rows``: 80 floats for the QP's constraint rows.

    The closed-form active-set guess first (:func:`_cell_by_active_set`, from the first
    guess ``n_start`` there describes, in ``fs[24:]`` and ``js``), the QP when it proves
    nothing. ``fs``: >= 39 floats, ``js``: >= 18 ints of scratch.
    """
    cell_min, cell_max, pair_max = fs[0:4], fs[4:8], fs[8:24]
    for k in range(4):
        cell_min[k] = cell_lo[3 * k + sub[k]]
        cell_max[k] = cell_hi[3 * k + sub[k]]
        if cell_min[k] > cell_max[k]:
            return np.inf
    for i in range(4):
        for j in range(i + 1, 4):
            pair_max[4 * i + j] = min(infl[i, j, sub[i]], infl[j, i, sub[j]])
    if _cell_by_active_set(x0, w, cell_min, cell_max, pair_max, x, fs[24:39], js, n_start):
        cost = 0.0
        for k in range(4):
            x[k] = min(max(x[k], cell_min[k]), cell_max[k])
            cost += w[k] * (x[k] - x0[k]) ** 2
        return cost
    A = A_rows.reshape((_QP_MAX_M, 4))
    A[:, :] = 0.0
    m = 0
    for k in range(4):
        A[m, k] = 1.0
        b[m] = cell_hi[3 * k + sub[k]]
        A[m + 1, k] = -1.0
        b[m + 1] = -cell_lo[3 * k + sub[k]]
        m += 2
    for i in range(4):
        for j in range(i + 1, 4):
            bound = min(infl[i, j, sub[i]], infl[j, i, sub[j]])
            if bound == np.inf:
                continue
            A[m, j], A[m, i], b[m] = 1.0, -1.0, bound
            A[m + 1, j], A[m + 1, i], b[m + 1] = -1.0, 1.0, bound
            m += 2
    if not qp_diag_ws(x0, w, A, b, m, x, fws, iws):
        return np.inf
    cost = 0.0
    for k in range(4):
        # Round-off may leave x a hair outside its cell, where the pose test would use
        # another subrange: clip it in.
        x[k] = min(max(x[k], cell_lo[3 * k + sub[k]]), cell_hi[3 * k + sub[k]])
        cost += w[k] * (x[k] - x0[k]) ** 2
    return cost


@numba.njit(cache=True, inline="always")
def _pair_nearest(
    x0i: float,
    x0j: float,
    wi: float,
    wj: float,
    li: float,
    hi: float,
    lj: float,
    hj: float,
    bound: float,
) -> tuple[float, float, float]:
    """Nearest point ``(x_i, x_j)`` of ``{x_i in [li, hi], x_j in [lj, hj], |x_j - x_i| <=
    bound}`` and its cost (``inf`` when the set is empty).

    Closed form as in :func:`_band_pair` (slope 1): the clipped point when it satisfies the
    bound, else the nearest point on the violated side's line ``x_j = x_i + c``, a clip of
    the line's one-dimensional minimum. Written with selects rather than branches, for the
    same reason as :func:`_subrange`.
    """
    a = min(max(x0i, li), hi)
    b = min(max(x0j, lj), hj)
    box_cost = wi * (a - x0i) ** 2 + wj * (b - x0j) ** 2
    c = bound if b > a else -bound
    t_lo = max(li, lj - c)
    t_hi = min(hi, hj - c)
    # times the reciprocal: in :func:`_project_mcp`'s loop over the subranges it is hoisted
    inv = 1.0 / (wi + wj)
    t = min(max((wi * x0i + wj * (x0j - c)) * inv, t_lo), t_hi)
    line_cost = wi * (t - x0i) ** 2 + wj * (t + c - x0j) ** 2
    inside = abs(b - a) <= bound
    cost = box_cost if inside else (line_cost if t_lo <= t_hi else np.inf)
    if not (li <= hi and lj <= hj):
        cost = np.inf
    return (a, b, cost) if inside else (t, t + c, cost)


@numba.njit(cache=True)
def _cell_by_split(
    x0: FloatArray,
    w: FloatArray,
    sub: NDArray[np.int64],
    cell_lo: FloatArray,
    cell_hi: FloatArray,
    infl: FloatArray,
    split: int,
    x: FloatArray,
    start_sign: FloatArray,
    start_i: NDArray[np.int64],
    start_j: NDArray[np.int64],
) -> int:
    """The cell's nearest point when the two pairs of split ``split`` (a row of _SPLITS) have
    nearest points that together satisfy the cell's other pair bounds.

    Their costs sum to a lower bound on the cell's cost (each pair's share is at least its
    own minimum), so a point of the cell that reaches it is the cell's minimum: the unique
    one, the problem being strictly convex: returns -1. Otherwise (``x`` then meaningless)
    the number of the split's pair bounds its point holds as equalities, written as a first
    guess for :func:`_cell_by_active_set` (``start_i``, ``start_j``, ``start_sign``).
    """
    n_active = 0
    for h in range(2):
        p = _SPLITS[split, h]
        i, j = _PAIRS[p, 0], _PAIRS[p, 1]
        ci, cj = 3 * i + sub[i], 3 * j + sub[j]
        bound = min(infl[i, j, sub[i]], infl[j, i, sub[j]])
        x[i], x[j], cost = _pair_nearest(
            x0[i], x0[j], w[i], w[j], cell_lo[ci], cell_hi[ci], cell_lo[cj], cell_hi[cj], bound
        )
        if cost == np.inf:
            return 0  # an empty cell
        if abs(x[j] - x[i]) >= bound:
            start_i[n_active], start_j[n_active] = i, j
            start_sign[n_active] = 1.0 if x[i] > x[j] else -1.0
            n_active += 1
    worst, most = VIOLATION_TOL, -1
    for p in range(6):
        i, j = _PAIRS[p, 0], _PAIRS[p, 1]
        v = _pair_violation(x[i], x[j], i, j, sub[i], sub[j], infl)
        if v > worst:
            worst, most = v, p
    if most < 0:
        return -1
    if most != _SPLITS[split, 0] and most != _SPLITS[split, 1]:
        # the guess's first step would add the most violated pair: add it now (it joins
        # the split's two pairs, so the guess stays a forest)
        i, j = _PAIRS[most, 0], _PAIRS[most, 1]
        start_i[n_active], start_j[n_active] = i, j
        start_sign[n_active] = 1.0 if x[i] > x[j] else -1.0
        n_active += 1
    return n_active


@numba.njit(cache=True)
def _project_mcp(
    x0: FloatArray,
    w: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    bounds: FloatArray,
    infl: FloatArray,
    out: FloatArray,
    ws: FloatArray,
    iw: NDArray[np.int64],
) -> bool:
    """Exact weighted nearest point of the four MCP flexions under the symmetric rule.

    Branch and bound over the 81 subrange cells, best first: every cell gets a lower bound on
    its cost, the larger of its box distance (a sum over the fingers) and, over the three
    splits of the fingers into two pairs, the sum of the two pairs' own nearest-point costs
    (:func:`_pair_nearest`, 54 of them: 6 pairs times 3 x 3 subranges, shared by the
    cells). The cells are then solved in order of their bound while it is below the best cost
    found: on uniform input over the limits widened by 20 deg (the interactive preset), 1.5
    cells per pose, where the old search with an incumbent solved 2 plus a bisection. A cell
    is solved by its bounding split's pairs when their point satisfies it
    (:func:`_cell_by_split`, a quarter of the solves), else by the closed-form active-set
    guess of :func:`_cell_by_active_set` (proven by KKT, ~1.3 guesses per solve from the
    split's start), and where no guess is proven, the QP. Every step up to the solves is
    straight-line arithmetic over fixed-size tables (no data-dependent branches to
    mispredict).
    """
    # The box holds every cell, so its nearest point (the clipped input), when feasible, is
    # the answer: the common case for streams, and for every input inside the limits.
    for k in range(4):
        out[k] = min(max(x0[k], lo[k]), hi[k])
    if _mcp_violation(out, bounds, infl) <= VIOLATION_TOL:
        return True
    # scratch carved from the caller's workspace (no allocation per pose)
    # per finger k and subrange s, at 3 * k + s: the cell's interval and its box distance
    cell_lo, cell_hi, box_lb = ws[0:12], ws[12:24], ws[24:36]
    for k in range(4):
        for s in range(3):
            clo, chi = _cell_interval(lo[k], hi[k], s, bounds)
            d = max(clo - x0[k], x0[k] - chi, 0.0)
            cell_lo[3 * k + s] = clo
            cell_hi[3 * k + s] = chi
            box_lb[3 * k + s] = w[k] * d * d if clo <= chi else np.inf
    # pair p's bound at 9 * p + 3 * si + sj (finger i of the pair in subrange si, j in sj):
    # the cost of _pair_nearest, 54 of them per pose (inlined: the compiler hoists what does
    # not depend on sj out of the inner loop)
    pair_lb = ws[307:361]
    for p in range(6):
        i, j = _PAIRS[p, 0], _PAIRS[p, 1]
        for si in range(3):
            ci = 3 * i + si
            for sj in range(3):
                cj = 3 * j + sj
                bound = min(infl[i, j, si], infl[j, i, sj])
                pair_lb[9 * p + 3 * si + sj] = _pair_nearest(
                    x0[i], x0[j], w[i], w[j], cell_lo[ci], cell_hi[ci], cell_lo[cj], cell_hi[cj],
                    bound,
                )[2]  # fmt: skip
    # cell s0 + 3 s1 + 9 s2 + 27 s3; the splits {01, 23}, {02, 13}, {03, 12} are pairs
    # (0, 5), (1, 4), (2, 3) of _PAIRS
    cell_lb = ws[226:307]
    for s3 in range(3):
        for s2 in range(3):
            for s1 in range(3):
                for s0 in range(3):
                    box = box_lb[s0] + box_lb[3 + s1] + box_lb[6 + s2] + box_lb[9 + s3]
                    m01 = pair_lb[3 * s0 + s1] + pair_lb[45 + 3 * s2 + s3]
                    m02 = pair_lb[9 + 3 * s0 + s2] + pair_lb[36 + 3 * s1 + s3]
                    m03 = pair_lb[18 + 3 * s0 + s3] + pair_lb[27 + 3 * s1 + s2]
                    cell_lb[s0 + 3 * s1 + 9 * s2 + 27 * s3] = max(box, m01, m02, m03)
    sub = iw[0:4]
    A = ws[36:116]  # the QP's (20, 4) rows, shaped only when it runs
    b = ws[116:136]
    x = ws[136:140]
    fws = ws[142:226]
    iws = iw[4:29]
    fs, js = ws[407:446], iw[29:47]
    best = np.inf
    while True:
        pick = -1
        least = best
        for c in range(81):
            if cell_lb[c] < least:
                least = cell_lb[c]
                pick = c
        if pick < 0:
            break
        cell_lb[pick] = np.inf
        code = pick
        for k in range(4):
            sub[k] = code % 3
            code //= 3
        s0, s1, s2, s3 = sub[0], sub[1], sub[2], sub[3]
        m01 = pair_lb[3 * s0 + s1] + pair_lb[45 + 3 * s2 + s3]
        m02 = pair_lb[9 + 3 * s0 + s2] + pair_lb[36 + 3 * s1 + s3]
        m03 = pair_lb[18 + 3 * s0 + s3] + pair_lb[27 + 3 * s1 + s2]
        split = 0 if m01 >= max(m02, m03) else (1 if m02 >= m03 else 2)
        n_start = _cell_by_split(
            x0, w, sub, cell_lo, cell_hi, infl, split, x, fs[28:31], js[8:11], js[11:14]
        )
        if n_start < 0:
            cost = 0.0
            for k in range(4):
                cost += w[k] * (x[k] - x0[k]) ** 2
        else:
            cost = _solve_cell(
                x0, w, sub, cell_lo, cell_hi, infl, A, b, fws, iws, x, fs, js, n_start
            )
        if cost < best:
            best = cost
            for k in range(4):
                out[k] = x[k]
    if best == np.inf or _mcp_violation(out, bounds, infl) > VIOLATION_TOL:
        # Every cost overflowed (an input beyond ~1e154 deg), no cell was solved, or the
        # round-off of an input far outside (~1e12 deg: the sums the closed forms take lose
        # 1e-4 deg) left the cell's point a hair outside: still return a feasible pose,
        # shrunk toward the fingers' common value.
        return _shrink_to_feasible(x0, w, lo, hi, bounds, infl, out, x)
    return True


@numba.njit(cache=True)
def _shrink_to_feasible(
    x0: FloatArray,
    w: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    bounds: FloatArray,
    infl: FloatArray,
    out: FloatArray,
    x: FloatArray,
) -> bool:
    """Move ``out`` (the clipped input) toward the fingers' common value (all fingers at one
    value is always feasible) until it is feasible (bisection); False when the fingers' limits
    share no value."""
    common_lo, common_hi = lo[0], hi[0]
    num = 0.0
    den = 0.0
    for k in range(4):
        common_lo = max(common_lo, lo[k])
        common_hi = min(common_hi, hi[k])
        num += w[k] * min(max(x0[k], lo[k]), hi[k])
        den += w[k]
    if not common_lo <= common_hi:
        return False
    centre = min(max(num / den, common_lo), common_hi)
    feasible_t, infeasible_t = 0.0, 1.0
    for _ in range(40):
        t = 0.5 * (feasible_t + infeasible_t)
        for k in range(4):
            x[k] = centre + t * (out[k] - centre)
        if _mcp_violation(x, bounds, infl) <= VIOLATION_TOL:
            feasible_t = t
        else:
            infeasible_t = t
    for k in range(4):
        out[k] = centre + feasible_t * (out[k] - centre)
    return True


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
    """:func:`project_one_ws` with its own workspace."""
    ws, iw = workspace()
    project_one_ws(ang, pinned, lim, ratio, tol, inter, bounds, infl, mid_max, gap, w, out, ws, iw)


@numba.njit(cache=True)
def workspace() -> tuple[FloatArray, NDArray[np.int64]]:
    """Scratch for :func:`project_one_ws`: allocate once, reuse for many poses."""
    return np.empty(_WS_FLOATS), np.empty(_WS_INTS, dtype=np.int64)


@numba.njit(cache=True)
def project_one_ws(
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
    ws: FloatArray,
    iw: NDArray[np.int64],
) -> None:
    """Nearest feasible angles (weighted) to ``ang``; DOF ``pinned`` (or -1) is held fixed.

    With ``pinned = -1`` every finger exerts its influence on every other (the symmetric
    inter-finger rule, solved exactly over the 81 subrange cells). With a held DOF the
    interactive rule applies: the held DOF is clamped to the values its block can accommodate
    and kept; if it is an MCP flexion, each passive finger is moved into ``held +- factor``
    (paper section 3), otherwise the MCP flexions only keep their limits.
    """
    src = ws[361:385]
    for j in range(NUM_DOFS):
        src[j] = ang[j]
    if pinned >= 0:
        plo, phi = pinned_range(pinned, lim, ratio, tol, mid_max, gap)
        src[pinned] = min(max(src[pinned], plo), phi)
    for j in range(NUM_DOFS):
        out[j] = min(max(src[j], lim[j, 0]), lim[j, 1])
    if pinned >= 0:
        out[pinned] = src[pinned]
    # middle abduction: a box intersected with |x| <= mid_max
    mlo = max(lim[_MIDDLE_ABD, 0], -mid_max)
    mhi = min(lim[_MIDDLE_ABD, 1], mid_max)
    out[_MIDDLE_ABD] = min(max(src[_MIDDLE_ABD], mlo), mhi)
    pair = ws[385:387]
    # PIP/DIP bands: |dip - ratio * pip| <= t
    for k in range(4):
        t = tol[k]
        if t == np.inf:
            continue
        p, d = _PIP[k], _DIP[k]
        hold = 0 if pinned == p else (1 if pinned == d else -1)
        ok = _band_pair(
            src[p], src[d], w[p], w[d], lim[p, 0], lim[p, 1], lim[d, 0], lim[d, 1],
            ratio, -t, t, hold, pair,
        )  # fmt: skip
        if not ok:
            _band_pair(
                src[p], src[d], w[p], w[d], lim[p, 0], lim[p, 1], lim[d, 0], lim[d, 1],
                ratio, -t, t, -1, pair,
            )  # fmt: skip
        out[p], out[d] = pair[0], pair[1]
    # ring follows pinky in abduction: pinky - ring <= gap
    if gap != np.inf:
        r, q = _RING_ABD, _PINKY_ABD
        hold = 0 if pinned == r else (1 if pinned == q else -1)
        ok = _band_pair(
            src[r], src[q], w[r], w[q], lim[r, 0], lim[r, 1], lim[q, 0], lim[q, 1],
            1.0, -np.inf, gap, hold, pair,
        )  # fmt: skip
        if not ok:
            _band_pair(
                src[r], src[q], w[r], w[q], lim[r, 0], lim[r, 1], lim[q, 0], lim[q, 1],
                1.0, -np.inf, gap, -1, pair,
            )  # fmt: skip
        out[r], out[q] = pair[0], pair[1]
    # inter-finger MCP flexion
    if inter:
        held = -1
        for k in range(4):
            if pinned == _MCP[k]:
                held = k
        if pinned < 0:
            x0, wm = ws[387:391], ws[391:395]
            lo, hi = ws[395:399], ws[399:403]
            for k in range(4):
                j = _MCP[k]
                x0[k] = src[j]
                wm[k] = w[j]
                lo[k] = lim[j, 0]
                hi[k] = lim[j, 1]
            res = ws[403:407]
            _project_mcp(x0, wm, lo, hi, bounds, infl, res, ws, iw)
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
    for j in range(NUM_DOFS):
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


# Poses per workspace in the parallel kernel: enough to amortise the allocation.
_CHUNK = 512


# The batch loop, twice, as in :mod:`vhand_live.model.kinematics`: numba's on-disk cache keys a
# compiled function by its source, not its ``parallel`` flag, so the threaded and the serial
# loop must be two functions. Their bodies are the same (``prange`` is ``range`` when not
# parallel; a serial batch is below ``PARALLEL_MIN_BATCH``, one chunk); keep them so.
@numba.njit(cache=True, parallel=True)
def _project_parallel(
    ang: FloatArray, pinned: int, lim: FloatArray, ratio: float, tol: FloatArray, inter: bool,
    bounds: FloatArray, infl: FloatArray, mid_max: float, gap: float, w: FloatArray,
    out: FloatArray,
) -> None:  # fmt: skip
    n = ang.shape[0]
    for c in numba.prange((n + _CHUNK - 1) // _CHUNK):
        ws, iw = workspace()
        for i in range(c * _CHUNK, min(n, (c + 1) * _CHUNK)):
            project_one_ws(ang[i], pinned, lim, ratio, tol, inter, bounds, infl, mid_max, gap, w,
                           out[i], ws, iw)  # fmt: skip


@numba.njit(cache=True)
def _project_serial(
    ang: FloatArray, pinned: int, lim: FloatArray, ratio: float, tol: FloatArray, inter: bool,
    bounds: FloatArray, infl: FloatArray, mid_max: float, gap: float, w: FloatArray,
    out: FloatArray,
) -> None:  # fmt: skip
    n = ang.shape[0]
    for c in numba.prange((n + _CHUNK - 1) // _CHUNK):
        ws, iw = workspace()
        for i in range(c * _CHUNK, min(n, (c + 1) * _CHUNK)):
            project_one_ws(ang[i], pinned, lim, ratio, tol, inter, bounds, infl, mid_max, gap, w,
                           out[i], ws, iw)  # fmt: skip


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
