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
program max r subject to dist(x, line_i) >= r for every edge line, attained
where three edge lines are active, so every triple of edges gives a candidate
centre and the answer is the largest true inscribed radius among them. Other
cells (non-convex, or with many vertices) use
:func:`shapely.maximum_inscribed_circle` with a tolerance of ``rtol`` times
the cell's diameter; the distance to the boundary is 1-Lipschitz, so the
radius is then accurate to ``rtol * diam``.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from . import geometry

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

# Above this vertex count the C(k, 3) * k cost of the exact method exceeds shapely's.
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
        raise ValueError(f"cell {bad} has {sizes[bad]} vertices; quality metrics need at least 3")
    if n == 0:
        return {k: np.zeros(0) for k in METRICS}
    diam, min_dist = _vertex_distances(xy, offsets)
    h = diam.max()
    area = geometry.area(xy, offsets)
    perim = geometry.perimeter(xy, offsets)
    angles = geometry.interior_angles(xy, offsets)
    lengths = geometry.edge_lengths(xy, offsets)
    starts = offsets[:-1]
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
    xy : ndarray of shape (n_idx, 2), or anything :func:`polyrefine.geometry.ragged` accepts
    offsets : ndarray of shape (n_polygons + 1,), optional
    rtol : float
        Tolerance relative to each polygon's diameter for the shapely path.

    Returns
    -------
    ndarray of shape (n_polygons,)
    """
    xy, offsets = geometry._args(xy, offsets)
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


def _inradius_convex(xy, offsets, ids, k):
    """Exact inscribed radius of the convex k-gons ``ids`` by enumerating triples of edges.

    The LP ``max r  s.t.  n_i . x - c_i >= r`` (n_i inward unit normals) has an
    optimal basis of three edges whose normals have the origin in their convex
    hull (the KKT condition). Only such triples, admitted with a loose
    tolerance, are solved; each gives a centre x whose true inscribed radius
    ``min_i (n_i . x - c_i)`` is a lower bound, and the optimal basis attains
    the optimum, so the largest of them is the answer.
    """
    tri = np.array(list(combinations(range(k), 3)), dtype=np.int64)  # (T, 3)
    i1, i2, i3 = tri.T
    out = np.full(len(ids), -np.inf)
    chunk = max(1, _CHUNK_ELEMENTS // (len(tri) * 4))
    for s in range(0, len(ids), chunk):
        sel = ids[s : s + chunk]
        m = len(sel)
        p = xy[offsets[sel][:, None] + np.arange(k)]  # (m, k, 2)
        # local coordinates around the vertex mean: small numbers, little cancellation
        p = p - p.mean(axis=1, keepdims=True)
        e = np.roll(p, -1, axis=1) - p
        length = np.hypot(e[..., 0], e[..., 1])
        with np.errstate(invalid="ignore", divide="ignore"):
            nx, ny = -e[..., 1] / length, e[..., 0] / length  # inward unit normals of a CCW polygon
        c = nx * p[..., 0] + ny * p[..., 1]  # edge line i: nx_i x + ny_i y = c_i
        dead = ~(length > 0)  # a zero-length edge constrains nothing
        nx[dead], ny[dead], c[dead] = 0.0, 0.0, -np.inf
        nx1, nx2, nx3 = nx[:, i1], nx[:, i2], nx[:, i3]  # (m, T)
        ny1, ny2, ny3 = ny[:, i1], ny[:, i2], ny[:, i3]
        z12 = nx1 * ny2 - ny1 * nx2
        z23 = nx2 * ny3 - ny2 * nx3
        z31 = nx3 * ny1 - ny3 * nx1
        tol = 1e-9
        spans = ((z12 >= -tol) & (z23 >= -tol) & (z31 >= -tol)) | ((z12 <= tol) & (z23 <= tol) & (z31 <= tol))
        # Cramer's rule for rows (nx_i, ny_i, -1) . (x, y, r) = c_i; the determinant is -det
        det = z12 + z23 + z31
        spans &= np.abs(det) > 1e-12
        cell, t = np.nonzero(spans)
        c1, c2, c3 = c[cell, i1[t]], c[cell, i2[t]], c[cell, i3[t]]
        a1, a2, a3 = (nx1[cell, t], ny1[cell, t]), (nx2[cell, t], ny2[cell, t]), (nx3[cell, t], ny3[cell, t])
        d = det[cell, t]
        x = (c1 * (a2[1] - a3[1]) + c2 * (a3[1] - a1[1]) + c3 * (a1[1] - a2[1])) / d
        y = -(c1 * (a2[0] - a3[0]) + c2 * (a3[0] - a1[0]) + c3 * (a1[0] - a2[0])) / d
        value = (nx[cell] * x[:, None] + ny[cell] * y[:, None] - c[cell]).min(axis=1)
        best = np.full(m, -np.inf)
        if len(cell):
            starts = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]])
            best[cell[starts]] = np.maximum.reduceat(value, starts)
        out[s : s + m] = best
    return np.maximum(out, 0.0)


def _inradius_shapely(xy, offsets, ids, rtol):
    import shapely

    sizes = np.diff(offsets)[ids]
    idx = np.repeat(offsets[ids], sizes) + (np.arange(sizes.sum()) - np.repeat(np.cumsum(sizes) - sizes, sizes))
    rings = shapely.linearrings(xy[idx], indices=np.repeat(np.arange(len(ids)), sizes))
    polys = shapely.polygons(rings)
    diam = geometry.diameter(xy[idx], np.r_[0, np.cumsum(sizes)])
    circles = shapely.maximum_inscribed_circle(polys, tolerance=rtol * diam)
    return shapely.length(circles)


def _vertex_distances(xy, offsets):
    """Largest and smallest distance between two vertices of each polygon, batched by vertex count."""
    n = len(offsets) - 1
    dmax = np.zeros(n)
    dmin = np.zeros(n)
    sizes = np.diff(offsets)
    for k in np.unique(sizes):
        k = int(k)
        if k < 2:
            continue
        ids = np.flatnonzero(sizes == k)
        iu, ju = np.triu_indices(k, 1)
        chunk = max(1, _CHUNK_ELEMENTS // len(iu))
        for s in range(0, len(ids), chunk):
            sel = ids[s : s + chunk]
            p = xy[offsets[sel][:, None] + np.arange(k)]  # (m, k, 2)
            d = p[:, iu] - p[:, ju]
            dist = np.hypot(d[..., 0], d[..., 1])  # (m, k (k - 1) / 2)
            dmax[sel] = dist.max(axis=1)
            dmin[sel] = dist.min(axis=1)
    return dmax, dmin
