"""Total-degree Legendre basis on each cell's bounding box (docs/design.md#polydg).

On a cell with bounding box centre ``(cx, cy)`` and widths ``(wx, wy)`` the
local coordinates are ``s = 2 (x - cx) / wx`` and ``t = 2 (y - cy) / wy`` in
``[-1, 1]^2``. The basis functions are

    phi_(a, b)(x, y) = Lt_a(s) Lt_b(t) / sqrt(wx wy),   a + b <= p,

with ``Lt_n = sqrt(2 n + 1) L_n`` the Legendre polynomials normalized so that
the ``phi`` are orthonormal on the bounding box (not on the cell, which keeps
the basis cheap and local while the mass matrix stays well conditioned on
shape-regular cells). The functions are ordered by total degree, then by
decreasing ``a``: the first ``dim(P_q)`` functions span ``P_q`` for every
``q <= p``, which the Stokes pressure space (degree ``p - 1``) relies on.
"""

from __future__ import annotations

import numpy as np

from .. import geometry
from ..errors import InputError

__all__ = ["n_basis", "exponents", "legendre", "evaluate", "cell_boxes"]


def n_basis(degree: int) -> int:
    """Dimension of the total-degree space P_degree in 2D: (p + 1)(p + 2) / 2."""
    degree = check_degree(degree, allow_zero=True)
    return (degree + 1) * (degree + 2) // 2


def exponents(degree: int) -> np.ndarray:
    """Legendre degrees ``(a, b)`` of each basis function, shape (n_basis, 2), in basis order."""
    degree = check_degree(degree, allow_zero=True)
    return np.array([(d - b, b) for d in range(degree + 1) for b in range(d + 1)], dtype=np.int64)


def legendre(degree: int, t: np.ndarray):
    """Normalized Legendre polynomials ``sqrt(2n+1) L_n`` and derivatives at ``t``.

    Parameters
    ----------
    degree : int
    t : ndarray of any shape

    Returns
    -------
    values, derivatives : ndarray of shape (degree + 1,) + t.shape
    """
    # Hand-written Bonnet recurrence, kept over numpy.polynomial.legendre (legvander for the values,
    # legder's coefficient matrix for the derivatives): measured on 40000 x 12 points, the library is
    # 2.3-2.5x / 1.7-2.4x / 1.3-1.6x slower at p = 1 / 2 / 3, as fast at p = 4, and differs in the last
    # bits from p = 2 on (another order of the recurrence's products), which would change every
    # published DG number (python benchmarks/dg.py --compare-library).
    t = np.asarray(t, dtype=np.float64)
    val = np.empty((degree + 1,) + t.shape)
    der = np.empty_like(val)
    val[0] = 1.0
    der[0] = 0.0
    if degree >= 1:
        val[1] = t
        der[1] = 1.0
    for n in range(1, degree):
        # Bonnet: (n+1) L_{n+1} = (2n+1) t L_n - n L_{n-1}; derivative by differentiating it
        val[n + 1] = ((2 * n + 1) * t * val[n] - n * val[n - 1]) / (n + 1)
        der[n + 1] = ((2 * n + 1) * (val[n] + t * der[n]) - n * der[n - 1]) / (n + 1)
    scale = np.sqrt(2 * np.arange(degree + 1) + 1.0).reshape((-1,) + (1,) * t.ndim)
    return val * scale, der * scale


def cell_boxes(mesh) -> tuple[np.ndarray, np.ndarray]:
    """Bounding-box centres and widths of every cell.

    Returns
    -------
    centre : ndarray of shape (n_cells, 2)
    width : ndarray of shape (n_cells, 2)
    """
    box = geometry.bounding_boxes(mesh.xy, mesh.offsets)
    return 0.5 * (box[:, :2] + box[:, 2:]), box[:, 2:] - box[:, :2]


def evaluate(degree: int, points: np.ndarray, centre: np.ndarray, width: np.ndarray, gradient: bool = True):
    """Basis values (and gradients) at points, each point with its own cell box.

    Parameters
    ----------
    degree : int
        Polynomial degree p >= 0.
    points : ndarray of shape (..., 2)
        Physical points.
    centre, width : ndarray of shape (..., 2)
        Bounding-box centre and widths of the cell of each point (broadcast
        against ``points``).
    gradient : bool
        Also return the gradients.

    Returns
    -------
    values : ndarray of shape (..., n_basis)
    grads : ndarray of shape (..., n_basis, 2), only if ``gradient``

    Examples
    --------
    >>> v = evaluate(1, np.array([[0.5, 0.5]]), np.array([[0.5, 0.5]]), np.array([[1.0, 1.0]]), gradient=False)
    >>> v.round(12).tolist()
    [[1.0, 0.0, 0.0]]
    """
    degree = check_degree(degree, allow_zero=True)
    points = np.asarray(points, dtype=np.float64)
    centre = np.asarray(centre, dtype=np.float64)
    width = np.asarray(width, dtype=np.float64)
    if points.shape[-1] != 2:
        raise InputError(f"points must have a last axis of length 2, got shape {points.shape}")
    st = 2.0 * (points - centre) / width
    ls, ds = legendre(degree, st[..., 0])
    lt, dt = legendre(degree, st[..., 1])
    ab = exponents(degree)
    a, b = ab[:, 0], ab[:, 1]
    norm = 1.0 / np.sqrt(width[..., 0] * width[..., 1])
    # move the basis axis last: (nb, ...) -> (..., nb)
    values = np.moveaxis(ls[a] * lt[b], 0, -1) * norm[..., None]
    if not gradient:
        return values
    gx = np.moveaxis(ds[a] * lt[b], 0, -1) * (norm * 2.0 / width[..., 0])[..., None]
    gy = np.moveaxis(ls[a] * dt[b], 0, -1) * (norm * 2.0 / width[..., 1])[..., None]
    return values, np.stack([gx, gy], axis=-1)


def check_degree(degree, allow_zero=False) -> int:
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)):
        raise InputError(f"degree must be an integer, got {degree!r}")
    low = 0 if allow_zero else 1
    if degree < low:
        raise InputError(f"degree must be >= {low}, got {degree}")
    return int(degree)
