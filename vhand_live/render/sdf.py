"""Signed-distance primitives and a surface-nets mesher, vectorised with numpy.

The hand's skin is the zero level set of a blend of these primitives (negative inside). The
primitives follow the well-known closed forms for round cones, ellipsoids and rounded
extrusions (Quilez, "distance functions", iquilezles.org); the blend is the polynomial smooth
minimum. Surface nets (Gibson 1998) turns a sampled field into a closed quad mesh with one
vertex per sign-changing cell.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def smooth_min(a: FloatArray, b: FloatArray, k: float) -> FloatArray:
    """Polynomial smooth minimum of two fields; ``k`` (metres) is the blend radius."""
    if k <= 0:
        return np.minimum(a, b)
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    out: FloatArray = np.minimum(a, b) - h * h * k * 0.25
    return out


def round_cone(p: FloatArray, a: FloatArray, b: FloatArray, ra: float, rb: float) -> FloatArray:
    """Distance from ``p`` (N, 3) to the hull of spheres ``(a, ra)`` and ``(b, rb)``."""
    ba = b - a
    l2 = float(ba @ ba)
    rr = ra - rb
    a2 = l2 - rr * rr
    il2 = 1.0 / l2
    pa = p - a
    y = pa @ ba
    z = y - l2
    x2 = np.sum((pa * l2 - y[:, None] * ba) ** 2, axis=1)
    y2 = y * y * l2
    z2 = z * z * l2
    k = np.sign(rr) * rr * rr * x2
    side = np.sqrt(np.maximum(x2 * a2 * il2, 0.0))
    out = np.where(
        np.sign(z) * a2 * z2 > k,
        np.sqrt(x2 + z2) * il2 - rb,
        np.where(np.sign(y) * a2 * y2 < k, np.sqrt(x2 + y2) * il2 - ra, (side + y * rr) * il2 - ra),
    )
    return np.asarray(out, dtype=np.float64)


def ellipsoid(p: FloatArray, radii: FloatArray) -> FloatArray:
    """Approximate distance from ``p`` (N, 3), in the ellipsoid's frame, to its surface."""
    k0 = np.linalg.norm(p / radii, axis=1)
    k1 = np.linalg.norm(p / (radii * radii), axis=1)
    out: FloatArray = k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)
    return out


def convex_polygon(p2: FloatArray, vertices: FloatArray) -> FloatArray:
    """Signed distance from 2-D points ``p2`` (N, 2) to a convex polygon (M, 2), CCW order."""
    edges = np.roll(vertices, -1, axis=0) - vertices
    normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    rel = p2[:, None, :] - vertices[None]
    plane = np.einsum("nmk,mk->nm", rel, normals)
    inside = plane.max(axis=1)
    t = np.clip(np.einsum("nmk,mk->nm", rel, edges) / np.sum(edges * edges, axis=1), 0.0, 1.0)
    closest = rel - t[..., None] * edges[None]
    outside = np.sqrt(np.min(np.sum(closest * closest, axis=2), axis=1))
    return np.where(inside > 0, outside, inside)


def rounded_extrusion(
    d2: FloatArray, z: FloatArray, half_thickness: FloatArray, rounding: float
) -> FloatArray:
    """Extrude a 2-D field ``d2`` to ``|z| <= half_thickness + rounding`` with rounded edges."""
    wx = d2 + rounding
    wz = np.abs(z) - half_thickness
    out: FloatArray = (
        np.hypot(np.maximum(wx, 0.0), np.maximum(wz, 0.0))
        + np.minimum(np.maximum(wx, wz), 0.0)
        - rounding
    )
    return out


# Corner offsets of a cell and the 12 cell edges as corner pairs.
_CORNERS = np.array([(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)])
_EDGES = np.array(
    [
        (a, b)
        for a in range(8)
        for b in range(a + 1, 8)
        if np.sum(np.abs(_CORNERS[a] - _CORNERS[b])) == 1
    ]
)


def surface_nets(
    field: FloatArray, axes_m: tuple[FloatArray, FloatArray, FloatArray]
) -> tuple[FloatArray, IntArray]:
    """Mesh the zero level set of a sampled field (negative inside) with surface nets.

    Parameters
    ----------
    field : (nx, ny, nz) samples at ``(axes_m[0][i], axes_m[1][j], axes_m[2][k])``; must be
        positive on the grid's boundary so the surface is closed.
    axes_m : the three increasing sample coordinates of the rectilinear grid (spacing may vary).

    Returns
    -------
    vertices : (V, 3) one vertex per cell the surface crosses (mean of its edge crossings).
    faces : (F, 3) triangles, counter-clockwise seen from outside (outward normals).
    """
    nx, ny, nz = field.shape
    inside = field < 0
    corner_vals = np.stack(
        [field[i : nx - 1 + i, j : ny - 1 + j, k : nz - 1 + k] for i, j, k in _CORNERS], axis=-1
    )
    corner_in = corner_vals < 0
    n_in = corner_in.sum(axis=-1)
    active = (n_in > 0) & (n_in < 8)
    cells = np.argwhere(active)
    vals = corner_vals[active]  # (C, 8)
    a, b = vals[:, _EDGES[:, 0]], vals[:, _EDGES[:, 1]]
    crosses = (a < 0) != (b < 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crosses, a / (a - b), 0.0)
    pa, pb = _CORNERS[_EDGES[:, 0]], _CORNERS[_EDGES[:, 1]]
    points = pa[None] + t[..., None] * (pb - pa)[None]  # (C, 12, 3) in cell units
    count = crosses.sum(axis=1)
    local = (points * crosses[..., None]).sum(axis=1) / count[:, None]
    vertices = np.empty((len(cells), 3))
    for ax in range(3):
        coords = axes_m[ax]
        lo_c = coords[cells[:, ax]]
        vertices[:, ax] = lo_c + local[:, ax] * (coords[cells[:, ax] + 1] - lo_c)

    index = np.full((nx - 1, ny - 1, nz - 1), -1, dtype=np.int64)
    index[active] = np.arange(len(cells))
    quads = []
    for axis in range(3):
        b_ax, c_ax = (axis + 1) % 3, (axis + 2) % 3
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis] = slice(0, -1)
        hi[axis] = slice(1, None)
        change = inside[tuple(lo)] != inside[tuple(hi)]
        # edges on the outer layers of b/c have no four surrounding cells
        for ax in (b_ax, c_ax):
            np.moveaxis(change, ax, 0)[[0, -1]] = False
        edges = np.argwhere(change)
        outward_positive = inside[tuple(edges.T)]  # inside at the low end -> normal along +axis
        ring = []
        for db, dc in ((-1, -1), (0, -1), (0, 0), (-1, 0)):
            cell = edges.copy()
            cell[:, b_ax] += db
            cell[:, c_ax] += dc
            ring.append(index[tuple(cell.T)])
        quad = np.stack(ring, axis=1)
        quad[~outward_positive] = quad[~outward_positive][:, ::-1]
        quads.append(quad)
    q = np.concatenate(quads)
    # split each quad along its shorter diagonal
    d02 = np.sum((vertices[q[:, 0]] - vertices[q[:, 2]]) ** 2, axis=1)
    d13 = np.sum((vertices[q[:, 1]] - vertices[q[:, 3]]) ** 2, axis=1)
    short02 = d02 <= d13
    tri_a = np.where(short02[:, None], q[:, [0, 1, 2]], q[:, [0, 1, 3]])
    tri_b = np.where(short02[:, None], q[:, [0, 2, 3]], q[:, [1, 2, 3]])
    faces = np.concatenate([tri_a, tri_b])
    return vertices, faces


def is_two_manifold(faces: IntArray, num_vertices: int) -> bool:
    """True if every edge is shared by exactly two faces, once in each direction."""
    f = faces.astype(np.int64)
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = directed[:, 0] * num_vertices + directed[:, 1]
    rev = directed[:, 1] * num_vertices + directed[:, 0]
    unique = np.unique(key)
    return len(unique) == len(key) and bool(np.all(np.isin(rev, unique)))
