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
(``diag_pivot_thresh=0``); indefinite systems (Stokes) keep threshold
partial pivoting. One step of iterative refinement follows the solve.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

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


def direct_solve(A, b, perm=None, symmetric_positive=False):
    """Solve ``A x = b`` with SuperLU in the order ``perm`` (COLAMD when None).

    Parameters
    ----------
    A : sparse matrix of shape (n, n)
    b : ndarray of shape (n,)
    perm : ndarray of shape (n,), optional
        Elimination order of the unknowns (e.g. from :func:`nested_dissection`).
    symmetric_positive : bool
        ``A`` is SPD: factor without pivoting.

    Returns
    -------
    ndarray of shape (n,)
    """
    A = A.tocsc()
    if perm is None:
        lu = spla.splu(A, permc_spec="COLAMD")
        x = lu.solve(b)
        return x + lu.solve(b - A @ x)
    Ap = A[perm][:, perm].tocsc()
    opts = dict(SymmetricMode=True)
    lu = spla.splu(Ap, permc_spec="NATURAL", diag_pivot_thresh=0.0 if symmetric_positive else 0.1, options=opts)
    bp = b[perm]
    y = lu.solve(bp)
    y = y + lu.solve(bp - Ap @ y)
    x = np.empty_like(y)
    x[perm] = y
    return x
