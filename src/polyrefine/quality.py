"""The paper's six per-cell quality metrics (section 3.3), vectorized over cells.

For a cell P of a mesh with size h = max diam(P):

==== ========================================================== =========
key  definition                                                  range
==== ========================================================== =========
UF   uniformity factor, diam(P) / h                              (0, 1]
CR   circle ratio, inscribed radius / (diam(P) / 2)              (0, 1]
APR  area-perimeter ratio, 4 pi area / perimeter^2               (0, 1]
MA   minimum angle, smallest interior angle / 180 degrees        (0, 1)
ER   edge ratio, shortest edge / longest edge                    (0, 1]
NPD  normalized point distance, smallest vertex distance / diam  (0, 1]
==== ========================================================== =========

``diam`` is the largest distance between two vertices. The radius of the
circumscribed circle in CR and NPD is approximated by diam / 2 as in the paper
(so a square has CR = NPD = 1 / sqrt(2)). An aligned (hanging) vertex counts
as a vertex everywhere: it has an interior angle of 180 degrees and splits an
edge in two, lowering ER and NPD but leaving CR and APR unchanged.

The largest inscribed circle (CR) is computed exactly for convex cells with
at most ``_EXACT_MAX_VERTICES`` vertices: it is the optimum of the linear
program max r subject to dist(x, line_i) >= r for every edge line, whose
optimal basis is three edge lines with non-negative KKT multipliers. By
duality the optimum is the smallest radius of the circles tangent to such a
triple; the centre of the minimizer is checked (its distance to every edge
line must be that radius), and cells that fail the check fall back to
evaluating every candidate centre. Other
cells (non-convex, or with many vertices) use
:func:`shapely.maximum_inscribed_circle` with a tolerance of ``rtol`` times
the cell's diameter; the distance to the boundary is 1-Lipschitz, so the
radius is then accurate to ``rtol * diam``.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from . import geometry, ragged
from .errors import InputError
from .ragged import Ragged

__all__ = ["METRICS", "NAMES", "metrics", "inscribed_radius", "summary"]

#: Metric keys in the paper's order.
METRICS = ("UF", "CR", "APR", "MA", "ER", "NPD")

#: Human-readable names of the metrics.
NAMES = {
    "UF": "Uniformity Factor",
    "CR": "Circle Ratio",
    "APR": "Area-Perimeter Ratio",
    "MA": "Minimum Angle",
    "ER": "Edge Ratio",
    "NPD": "Normalized Point Distance",
}

# Above this vertex count the C(k, 3) edge triples of the exact method cost about as much as shapely's search.
_EXACT_MAX_VERTICES = 24
# Bound on the number of float64 temporaries of one batch (memory, not speed).
_CHUNK_ELEMENTS = 2_000_000


def metrics(mesh, rtol: float = 1e-7) -> dict[str, np.ndarray]:
    """The six quality metrics of every cell.

    Parameters
    ----------
    mesh : PolyMesh, sequence of ndarray of shape (k, 2), or tuple (xy, offsets)
        Counter-clockwise simple polygons. For a list of polygons, UF is
        relative to the largest diameter among them.
    rtol : float
        Tolerance of the inscribed radius relative to each cell's diameter,
        used for cells where the exact method does not apply.

    Returns
    -------
    dict of str to ndarray of shape (n_cells,)
        Keys ``"UF", "CR", "APR", "MA", "ER", "NPD"`` (see the module
        docstring), values in [0, 1].

    Examples
    --------
    >>> m = metrics([[[0, 0], [1, 0], [1, 1], [0, 1]]])
    >>> {k: round(float(v[0]), 4) for k, v in m.items()}
    {'UF': 1.0, 'CR': 0.7071, 'APR': 0.7854, 'MA': 0.5, 'ER': 1.0, 'NPD': 0.7071}
    """
    xy, offsets = geometry.ragged(mesh)
    n = len(offsets) - 1
    sizes = np.diff(offsets)
    if n and sizes.min() < 3:
        bad = int(np.flatnonzero(sizes < 3)[0])
        raise InputError(f"cell {bad} has {sizes[bad]} vertices; quality metrics need at least 3")
    if n == 0:
        return {k: np.zeros(0) for k in METRICS}
    diam, min_dist = vertex_distances(xy, offsets)
    h = diam.max()
    area = geometry.area(xy, offsets)
    angles = geometry.interior_angles(xy, offsets)
    lengths = geometry.edge_lengths(xy, offsets)
    starts = offsets[:-1]
    perim = np.add.reduceat(lengths, starts)
    radius = inscribed_radius(xy, offsets, rtol=rtol)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = {
            "UF": diam / h,
            "CR": radius / (0.5 * diam),
            "APR": 4.0 * np.pi * area / perim**2,
            "MA": np.minimum.reduceat(angles, starts) / np.pi,
            "ER": np.minimum.reduceat(lengths, starts) / np.maximum.reduceat(lengths, starts),
            "NPD": min_dist / diam,
        }
    # round-off can push a value a few ulps above 1 (a regular polygon's APR, a square's CR)
    return {k: np.clip(v, 0.0, 1.0) for k, v in out.items()}


def summary(metrics: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Minimum, mean, median and maximum of each metric.

    Parameters
    ----------
    metrics : dict of str to ndarray of shape (n_cells,)
        As returned by :func:`metrics`.

    Returns
    -------
    dict of str to dict
        ``summary(m)["CR"] == {"min": ..., "mean": ..., "median": ..., "max": ...}``,
        NaN for an empty array.
    """
    out = {}
    for key, values in metrics.items():
        v = np.asarray(values, dtype=np.float64).ravel()
        if v.size == 0:
            out[key] = {s: float("nan") for s in ("min", "mean", "median", "max")}
            continue
        out[key] = {
            "min": float(v.min()),
            "mean": float(v.mean()),
            "median": float(np.median(v)),
            "max": float(v.max()),
        }
    return out


def inscribed_radius(xy, offsets=None, rtol: float = 1e-7) -> np.ndarray:
    """Radius of the largest circle inside each polygon.

    Exact (to round-off) for convex polygons with at most 24 vertices, else
    :func:`shapely.maximum_inscribed_circle` to ``rtol * diam`` (see the
    module docstring).

    Parameters
    ----------
    xy : ndarray of shape (n_idx, 2), or anything :func:`polyrefine.ragged.polygons` accepts
    offsets : ndarray of shape (n_polygons + 1,), optional
    rtol : float
        Tolerance relative to each polygon's diameter for the shapely path.

    Returns
    -------
    ndarray of shape (n_polygons,)
    """
    xy, rag = ragged.polygons(xy, offsets)
    offsets = rag.offsets
    n = len(offsets) - 1
    out = np.full(n, np.nan)
    sizes = np.diff(offsets)
    convex = geometry.is_convex(xy, offsets)
    exact = convex & (sizes >= 3) & (sizes <= _EXACT_MAX_VERTICES)
    for k in np.unique(sizes[exact]):
        ids = np.flatnonzero(exact & (sizes == k))
        out[ids] = _inradius_convex(xy, offsets, ids, int(k))
    rest = np.flatnonzero(~exact & (sizes >= 3))
    if len(rest):
        out[rest] = _inradius_shapely(xy, offsets, rest, rtol)
    return out


def _edge_lines(xy, offsets, sel, k):
    """Inward unit normals and offsets of the edge lines of the k-gons ``sel``: n_i . x = c_i.

    Coordinates are taken relative to each polygon's vertex mean (small
    numbers, little cancellation). Returns ``nx, ny, c`` of shape (m, k); a
    zero-length edge gets a line that constrains nothing.
    """
    p = xy[offsets[sel][:, None] + np.arange(k)]  # (m, k, 2)
    p = p - p.mean(axis=1, keepdims=True)
    e = np.roll(p, -1, axis=1) - p
    length = np.hypot(e[..., 0], e[..., 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        nx, ny = -e[..., 1] / length, e[..., 0] / length  # inward for a CCW polygon
    c = nx * p[..., 0] + ny * p[..., 1]
    dead = ~(length > 0)
    nx[dead], ny[dead], c[dead] = 0.0, 0.0, -np.inf
    return nx, ny, c


def _triple_solve(nx, ny, c, i1, i2, i3, per_row=False):
    """Circle tangent to three edge lines: rows (nx_i, ny_i, -1) . (x, y, r) = c_i.

    ``i1, i2, i3`` index the last axis of ``nx, ny, c`` (m, k): the same
    triples for every row, shape (T,), or with ``per_row`` one triple per
    row, shape (m,). Returns ``x, y, r, lam`` where ``lam`` (3, ...) are the
    barycentric coordinates of the origin in the triangle of the three
    normals: the KKT multipliers of the LP, all >= 0 exactly when the triple
    can be an optimal basis. Singular triples give NaN.
    """
    if per_row:
        rows = np.arange(len(nx))

        def take(a, i):
            return a[rows, i]

    else:

        def take(a, i):
            return a[:, i]

    nx1, nx2, nx3 = take(nx, i1), take(nx, i2), take(nx, i3)
    ny1, ny2, ny3 = take(ny, i1), take(ny, i2), take(ny, i3)
    c1, c2, c3 = take(c, i1), take(c, i2), take(c, i3)
    z12 = nx1 * ny2 - ny1 * nx2
    z23 = nx2 * ny3 - ny2 * nx3
    z31 = nx3 * ny1 - ny3 * nx1
    d = z12 + z23 + z31  # minus the determinant of the system
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.where(np.abs(d) > 1e-12, d, np.nan)
        x = (c1 * (ny2 - ny3) + c2 * (ny3 - ny1) + c3 * (ny1 - ny2)) / d
        y = -(c1 * (nx2 - nx3) + c2 * (nx3 - nx1) + c3 * (nx1 - nx2)) / d
        r = -(c1 * z23 + c2 * z31 + c3 * z12) / d
        lam = np.stack([z23 / d, z31 / d, z12 / d])
    return x, y, r, lam


def _inradius_convex(xy, offsets, ids, k):
    """Exact inscribed radius of the convex k-gons ``ids``: LP duality with a certificate.

    The LP ``max r  s.t.  n_i . x - c_i >= r`` (n_i inward unit normals) has
    an optimal basis of three edges whose KKT multipliers are >= 0 (the
    origin lies in the triangle of their normals). For every such triple the
    circle tangent to its three lines has radius ``r_t >= r*`` (weak
    duality), so ``r* = min_t r_t``. The minimizing triple's centre x is then
    checked: its true inscribed radius ``min_i (n_i . x - c_i)`` must equal
    ``r_t`` (then it is optimal). Cells that fail the check (round-off in
    degenerate configurations) go to :func:`_inradius_convex_full`.
    """
    tri = np.array(list(combinations(range(k), 3)), dtype=np.int64)
    i1, i2, i3 = tri.T
    iu, ju = np.triu_indices(k, 1)
    pair = np.full((k, k), -1, dtype=np.int64)
    pair[iu, ju] = np.arange(len(iu))
    p12, p23, p13 = pair[i1, i2], pair[i2, i3], pair[i1, i3]
    out = np.empty(len(ids))
    chunk = max(1, _CHUNK_ELEMENTS // (len(tri) * 4))
    retry = []
    for s in range(0, len(ids), chunk):
        sel = ids[s : s + chunk]
        nx, ny, c = _edge_lines(xy, offsets, sel, k)
        # cross products of all pairs of normals once, then per triple only gathers
        zp = nx[:, iu] * ny[:, ju] - ny[:, iu] * nx[:, ju]  # (m, P)
        z12, z23, z31 = zp[:, p12], zp[:, p23], -zp[:, p13]  # (m, T)
        d = z12 + z23
        d += z31
        num = c[:, i1] * z23
        num += c[:, i2] * z31
        num += c[:, i3] * z12
        # KKT multipliers z / d >= 0 (up to round-off: z d >= -eps d^2) and a regular system
        tol = -1e-12 * d * d
        ok = (z12 * d >= tol) & (z23 * d >= tol) & (z31 * d >= tol) & (np.abs(d) > 1e-12)
        with np.errstate(invalid="ignore", divide="ignore"):
            r = -num / d
        r[~(ok & np.isfinite(r))] = np.inf
        best = np.argmin(r, axis=1)
        rows = np.arange(len(sel))
        x, y, rb, _ = _triple_solve(nx, ny, c, i1[best], i2[best], i3[best], per_row=True)
        with np.errstate(invalid="ignore"):
            value = (nx * x[:, None] + ny * y[:, None] - c).min(axis=1)
            scale = np.where(np.isfinite(c), np.abs(c), 0.0).max(axis=1)  # polygon size
            ok = np.isfinite(r[rows, best]) & (np.abs(value - rb) <= 1e-12 * scale)
        out[s : s + len(sel)] = np.where(ok, value, np.nan)
        retry.append(s + np.flatnonzero(~ok))
    retry = np.concatenate(retry) if retry else np.zeros(0, dtype=np.int64)
    if len(retry):
        out[retry] = _inradius_convex_full(xy, offsets, ids[retry], k)
    return np.maximum(out, 0.0)


def _inradius_convex_full(xy, offsets, ids, k):
    """Exact inscribed radius of convex k-gons by evaluating every candidate centre.

    Every triple whose KKT multipliers are >= -1e-9 gives a centre x whose
    true inscribed radius ``min_i (n_i . x - c_i)`` is a lower bound of the
    optimum; an optimal basis is among them, so the largest is the answer.
    Slower than :func:`_inradius_convex` (k evaluations per triple) but
    needs no certificate.
    """
    tri = np.array(list(combinations(range(k), 3)), dtype=np.int64)
    i1, i2, i3 = tri.T
    out = np.full(len(ids), -np.inf)
    chunk = max(1, _CHUNK_ELEMENTS // (len(tri) * 8))
    for s in range(0, len(ids), chunk):
        sel = ids[s : s + chunk]
        nx, ny, c = _edge_lines(xy, offsets, sel, k)
        x, y, r, lam = _triple_solve(nx, ny, c, i1, i2, i3)
        cell, t = np.nonzero((lam >= -1e-9).all(axis=0) & np.isfinite(r))
        value = (nx[cell] * x[cell, t][:, None] + ny[cell] * y[cell, t][:, None] - c[cell]).min(axis=1)
        best = np.full(len(sel), -np.inf)
        if len(cell):
            starts = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]])
            best[cell[starts]] = np.maximum.reduceat(value, starts)
        out[s : s + len(sel)] = best
    return np.maximum(out, 0.0)


def _inradius_shapely(xy, offsets, ids, rtol):
    """Inscribed radius of polygons ``ids`` by shapely's maximum_inscribed_circle, to ``rtol * diam``."""
    import shapely  # lazy: shapely adds 20-27 ms to ``import polyrefine``; only non-convex cells need it

    sub, idx = Ragged(offsets, check=False).take(ids)
    rings = shapely.linearrings(xy[idx], indices=sub.owner)
    polys = shapely.polygons(rings)
    diam = geometry.diameter(xy[idx], sub)
    circles = shapely.maximum_inscribed_circle(polys, tolerance=rtol * diam)
    return shapely.length(circles)


def vertex_distances(xy, offsets):
    """Largest and smallest distance between two vertices of each polygon, batched by vertex count."""
    n = len(offsets) - 1
    dmax = np.zeros(n)
    dmin = np.zeros(n)
    for k, ids, _ in Ragged(offsets, check=False).by_size():
        if k < 2:
            continue
        iu, ju = np.triu_indices(k, 1)
        chunk = max(1, _CHUNK_ELEMENTS // len(iu))
        for s in range(0, len(ids), chunk):
            sel = ids[s : s + chunk]
            idx = offsets[sel][:, None] + np.arange(k)
            x, y = xy[idx, 0], xy[idx, 1]  # (m, k)
            dx = x[:, iu] - x[:, ju]
            dy = y[:, iu] - y[:, ju]
            d2 = dx * dx
            d2 += dy * dy  # (m, k (k - 1) / 2) squared distances; one sqrt per cell below
            dmax[sel] = d2.max(axis=1)
            dmin[sel] = d2.min(axis=1)
    return np.sqrt(dmax), np.sqrt(dmin)
