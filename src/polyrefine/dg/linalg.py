"""Sparse direct solves of the PolyDG systems with a geometric nested-dissection ordering.

SuperLU's default column ordering (COLAMD) does not see the block structure
of DG matrices and fills in badly on large meshes. The systems here couple
only neighbouring cells, so a *geometric nested dissection* of the cell
graph is cheap and effective: split the cells at the median centroid
coordinate of the longer side, move the cells of the first half that touch
the second half to a separator, order both halves recursively and the
separator last. All dofs of a cell stay together. SuperLU then factors the
symmetrically permuted matrix in that order (``permc_spec="NATURAL"``).

For the symmetric positive definite SIPG matrices no pivoting is needed
(``diag_pivot_thresh=0``); the Stokes saddle point is factored the same way
with all unknowns of a cell together, velocity before pressure, so that
every pressure pivot is a (non-zero) Schur complement; a residual check
falls back to COLAMD with partial pivoting should a pivot break down. One
step of iterative refinement follows the solve.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse.linalg as spla

log = logging.getLogger(__name__)

__all__ = ["nested_dissection", "direct_solve"]


def nested_dissection(mesh, leaf: int = 8) -> np.ndarray:
    """Geometric nested-dissection order of the cells.

    Parameters
    ----------
    mesh : PolyMesh
    leaf : int
        Sets of at most this many cells are not split further.

    Returns
    -------
    ndarray of shape (n_cells,)
        A permutation of ``arange(n_cells)``: the elimination order.
    """
    n = mesh.n_cells
    c = mesh.centroids
    nbr = mesh.cell_neighbors
    offs = mesh.offsets
    side = np.zeros(n, dtype=np.int8)
    out = []
    # explicit stack of (cells, separator-or-not): separators are emitted after both halves
    stack = [(np.arange(n), False)]
    while stack:
        S, done = stack.pop()
        if done or len(S) <= leaf:
            out.append(S)
            continue
        cs = c[S]
        ax = int(np.argmax(cs.max(0) - cs.min(0)))
        left = cs[:, ax] < np.median(cs[:, ax])
        if left.all() or not left.any():
            out.append(S)
            continue
        L, R = S[left], S[~left]
        side[R] = 1
        sizes = offs[L + 1] - offs[L]
        start = np.cumsum(sizes) - sizes
        ent = np.repeat(offs[L], sizes) + np.arange(sizes.sum()) - np.repeat(start, sizes)
        nb = nbr[ent]
        hit = (nb >= 0) & (side[np.maximum(nb, 0)] == 1)
        sep = np.add.reduceat(hit.astype(np.int64), start) > 0 if len(L) else np.zeros(0, bool)
        side[R] = 0
        # popped last-in first-out: push the separator first so it comes out last
        stack.append((L[sep], True))
        stack.append((R, False))
        stack.append((L[~sep], False))
    order = np.concatenate(out)
    return order


def direct_solve(A, b, perm=None, static_pivoting=False):
    """Solve ``A x = b`` with SuperLU in the order ``perm`` (COLAMD when None).

    Parameters
    ----------
    A : sparse matrix of shape (n, n)
    b : ndarray of shape (n,)
    perm : ndarray of shape (n,), optional
        Elimination order of the unknowns (e.g. from :func:`nested_dissection`).
    static_pivoting : bool
        Factor in exactly the order ``perm`` (diagonal pivots, no row
        exchanges): right for SPD matrices, and for the DG Stokes system in a
        cell-by-cell order (velocity before pressure, multiplier last) whose
        pivots are Schur complements. If a pivot vanishes or the refined
        residual stays large, the solve falls back to COLAMD with partial
        pivoting.

    Returns
    -------
    ndarray of shape (n,)
    """
    A = A.tocsc()
    if perm is not None:
        Ap = A[perm][:, perm].tocsc()
        bp = b[perm]
        try:
            lu = spla.splu(
                Ap, permc_spec="NATURAL", diag_pivot_thresh=0.0 if static_pivoting else 0.1,
                options=dict(SymmetricMode=True),
            )
            y = lu.solve(bp)
            y = y + lu.solve(bp - Ap @ y)
            res = np.abs(bp - Ap @ y).max()
        except RuntimeError:  # exactly singular pivot
            res = np.inf
        scale = np.abs(Ap).max() * np.abs(y).max() if np.isfinite(res) else 0.0
        if np.isfinite(res) and res <= 1e-10 * max(scale, np.abs(bp).max(), 1e-300):
            x = np.empty_like(y)
            x[perm] = y
            return x
        log.info("static-pivot LU broke down (residual %.3g); falling back to COLAMD with pivoting", res)
    lu = spla.splu(A, permc_spec="COLAMD")
    x = lu.solve(b)
    return x + lu.solve(b - A @ x)
