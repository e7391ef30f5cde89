"""Small meshes of (0,1)^2 for the PolyDG tests (independent of polyrefine.meshes).

Triangles, bounded (Lloyd-smoothed) Voronoi, two kinds of non-convex cells
(chevrons whose centroid fan is valid, U-shapes that need ear clipping) and
rectangles with many aligned ("hanging") vertices.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Voronoi

from polyrefine import PolyMesh


def triangles(n):
    """n x n squares, each split into two triangles."""
    x = np.linspace(0, 1, n + 1)
    X, Y = np.meshgrid(x, x, indexing="ij")
    pts = np.c_[X.ravel(), Y.ravel()]
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).ravel()
    b, c, d = a + n + 1, a + n + 2, a + 1
    cells = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return PolyMesh(pts, cells)


def _voronoi_cells(seeds):
    """Voronoi cells of seeds clipped to the unit square by mirroring (exact for a box)."""
    n = len(seeds)
    mirrored = [seeds]
    for axis in (0, 1):
        for wall in (0.0, 1.0):
            m = seeds.copy()
            m[:, axis] = 2 * wall - m[:, axis]
            mirrored.append(m)
    vor = Voronoi(np.concatenate(mirrored))
    verts = vor.vertices.copy()
    # snap the round-off of vertices on the walls
    for wall in (0.0, 1.0):
        verts[np.abs(verts - wall) < 1e-12] = wall
    polys = []
    for k in range(n):
        reg = vor.regions[vor.point_region[k]]
        p = verts[reg]
        c = p.mean(0)
        order = np.argsort(np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0]))
        polys.append(p[order])
    return polys


def voronoi(n_cells, rng=0, lloyd=0):
    """Bounded Voronoi mesh of random seeds, optionally smoothed by Lloyd iterations."""
    seeds = np.random.default_rng(rng).random((n_cells, 2))
    for _ in range(lloyd):
        polys = _voronoi_cells(seeds)
        m = PolyMesh.from_polygons(polys)
        seeds = m.centroids
    return PolyMesh.from_polygons(_voronoi_cells(seeds), tol=1e-10)


def chevrons(n, depth=0.35):
    """Columns of chevron-shaped (non-convex, star-shaped) cells; rows n, columns n."""
    hx = hy = 1.0 / n
    d = depth * hy
    polys = []
    for i in range(n):
        x0, x1 = i * hx, (i + 1) * hx
        xm = 0.5 * (x0 + x1)
        for j in range(n):
            y0, y1 = j * hy, (j + 1) * hy
            bottom = [(x0, y0), (x1, y0)] if j == 0 else [(x0, y0), (xm, y0 + d), (x1, y0)]
            top = [(x1, y1), (x0, y1)] if j == n - 1 else [(x1, y1), (xm, y1 + d), (x0, y1)]
            polys.append(np.array(bottom + top, float))
    return PolyMesh.from_polygons(polys)


def _boundary_ordered(rect, pts):
    """Points of ``pts`` on the boundary of rect (x0, y0, x1, y1), counter-clockwise from (x0, y0)."""
    x0, y0, x1, y1 = rect
    tol = 1e-12
    on = (
        ((np.abs(pts[:, 1] - y0) < tol) | (np.abs(pts[:, 1] - y1) < tol))
        & (pts[:, 0] > x0 - tol)
        & (pts[:, 0] < x1 + tol)
    ) | (
        ((np.abs(pts[:, 0] - x0) < tol) | (np.abs(pts[:, 0] - x1) < tol))
        & (pts[:, 1] > y0 - tol)
        & (pts[:, 1] < y1 + tol)
    )
    q = pts[on]
    w, h = x1 - x0, y1 - y0
    # perimeter parameter: bottom, right, top, left
    s = np.where(
        np.abs(q[:, 1] - y0) < tol,
        q[:, 0] - x0,
        np.where(
            np.abs(q[:, 0] - x1) < tol,
            w + q[:, 1] - y0,
            np.where(np.abs(q[:, 1] - y1) < tol, w + h + x1 - q[:, 0], 2 * w + h + y1 - q[:, 1]),
        ),
    )
    return q[np.argsort(s)]


def rectangles(rects, extra=()):
    """Mesh of axis-aligned rectangles; every corner or extra point on a rectangle's boundary becomes its vertex."""
    rects = np.asarray(rects, float)
    corners = np.concatenate([rects[:, [0, 1]], rects[:, [2, 1]], rects[:, [2, 3]], rects[:, [0, 3]]])
    pts = np.unique(np.round(np.concatenate([corners, np.reshape(extra, (-1, 2))]), 14), axis=0)
    return PolyMesh.from_polygons([_boundary_ordered(r, pts) for r in rects])


def hanging(n):
    """Columns of squares, every other column split twice as finely: many aligned vertices."""
    rects = []
    for i in range(n):
        m = n if i % 2 == 0 else 2 * n
        for j in range(m):
            rects.append((i / n, j / m, (i + 1) / n, (j + 1) / m))
    # extra aligned vertices on every vertical grid line at the quarter points
    t = (np.arange(4 * n) + 0.5) / (4 * n)
    extra = [(x, y) for x in np.linspace(0, 1, n + 1) for y in t]
    return rectangles(rects, extra)


def u_shapes(n):
    """n x n blocks, each a U-shaped cell (its centroid lies outside it) plus the notch rectangle."""
    polys = []
    h = 1.0 / n
    for i in range(n):
        for j in range(n):
            x0, y0 = i * h, j * h
            a, b = x0 + h / 3, x0 + 2 * h / 3
            c, top = y0 + h / 3, y0 + h
            polys.append(
                np.array(
                    [
                        (x0, y0),
                        (a, y0),
                        (b, y0),
                        (x0 + h, y0),
                        (x0 + h, top),
                        (b, top),
                        (b, c),
                        (a, c),
                        (a, top),
                        (x0, top),
                    ]
                )
            )
            polys.append(np.array([(a, c), (b, c), (b, top), (a, top)]))
    return PolyMesh.from_polygons(polys)


#: the small meshes of every kind the DG patch tests run on
MESHES = {
    "triangles": lambda: triangles(3),
    "voronoi": lambda: voronoi(12, rng=3),
    "chevrons": lambda: chevrons(3),
    "u_shapes": lambda: u_shapes(2),
    "hanging": lambda: hanging(2),
}


def test_helper_meshes_are_valid():
    meshes = [triangles(3), voronoi(20, rng=1, lloyd=3), chevrons(3), hanging(2), u_shapes(2)]
    for m in meshes:
        assert m.is_valid(raise_=True)
        assert abs(m.areas.sum() - 1.0) < 1e-12
    # the U-shape's centroid lies outside it, so its centroid fan is invalid
    from polyrefine import geometry

    u = u_shapes(1)
    assert not geometry.point_in_polygon(u.centroids[:1], u.points[u.cell(0)])[0]
    assert not geometry.is_convex(chevrons(3).xy, chevrons(3).offsets).all()
