"""Quadrature on polygonal cells and on edges for PolyDG.

Volume integrals use the sub-triangulation of :func:`polyrefine.quadrature.triangulate`
(fan from the centroid where valid, ear clipping for the other non-convex
cells) with one triangle rule of :func:`polyrefine.quadrature.triangle_rule`
on every sub-triangle. Every sub-triangle carries the same number of points,
so integrals over all cells are batched as arrays of shape
``(n_triangles, n_points)``. Edges use Gauss-Legendre rules.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .. import quadrature as _quad

__all__ = ["line_rule", "triangulate", "VolumeQuadrature", "volume_quadrature", "edge_quadrature"]


@lru_cache(maxsize=None)
def line_rule(order: int):
    """Gauss-Legendre rule on [0, 1] exact for polynomials of degree <= order.

    Returns
    -------
    t : ndarray of shape (n,)
    weights : ndarray of shape (n,), summing to 1
    """
    if order < 0:
        raise ValueError(f"quadrature order must be >= 0, got {order}")
    n = max(1, (order + 2) // 2)
    t, w = np.polynomial.legendre.leggauss(n)
    t = 0.5 * (t + 1.0)
    w = 0.5 * w
    t.setflags(write=False)
    w.setflags(write=False)
    return t, w


@dataclass(frozen=True)
class VolumeQuadrature:
    """Quadrature points of all cells, one fixed-size block per sub-triangle.

    Attributes
    ----------
    points : ndarray of shape (n_triangles, n_q, 2)
    weights : ndarray of shape (n_triangles, n_q)
        Physical weights (they sum to each cell's area).
    cell : ndarray of shape (n_triangles,)
        Cell of each sub-triangle, non-decreasing.
    """

    points: np.ndarray
    weights: np.ndarray
    cell: np.ndarray

    def integrate(self, values: np.ndarray, n_cells: int) -> np.ndarray:
        """Per-cell integrals of ``values`` of shape (n_triangles, n_q, ...); returns (n_cells, ...)."""
        per_tri = np.einsum("tq,tq...->t...", self.weights, values)
        out = np.zeros((n_cells,) + per_tri.shape[1:])
        np.add.at(out, self.cell, per_tri)
        return out


def triangulate(mesh):
    """Sub-triangles of every cell, valid for non-convex cells.

    Returns
    -------
    triangles : ndarray of shape (n_triangles, 3, 2)
        Counter-clockwise vertices, grouped by cell in cell order.
    cell : ndarray of shape (n_triangles,), int64
        Cell of each triangle (non-decreasing).
    """
    tri = _quad.triangulate(mesh.xy, mesh.offsets)
    return tri.vertices, tri.cell


def volume_quadrature(mesh, order: int, triangulation=None) -> VolumeQuadrature:
    """Quadrature points and weights on all cells, exact for degree ``order``.

    Parameters
    ----------
    mesh : PolyMesh
    order : int
    triangulation : tuple (triangles, cell), optional
        Output of :func:`triangulate`, to reuse it across orders.
    """
    tri, cell = triangulation if triangulation is not None else triangulate(mesh)
    bary, w = _quad.triangle_rule(order)
    pts = np.einsum("qk,tkd->tqd", bary, tri)
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    return VolumeQuadrature(pts, area[:, None] * w[None, :], cell)


def edge_quadrature(mesh, order: int):
    """Gauss points on every edge of the mesh.

    Returns
    -------
    points : ndarray of shape (n_edges, n_q, 2)
    weights : ndarray of shape (n_edges, n_q)
        Physical weights (they sum to each edge's length).
    """
    t, w = line_rule(order)
    p0 = mesh.points[mesh.edges[:, 0]]
    p1 = mesh.points[mesh.edges[:, 1]]
    pts = p0[:, None, :] + t[None, :, None] * (p1 - p0)[:, None, :]
    return pts, mesh.edge_lengths[:, None] * w[None, :]
