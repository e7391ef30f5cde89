"""The contract every discrete solution answers (VEM and PolyDG alike).

:class:`Solution` is a :class:`typing.Protocol` (runtime checkable): a
solution knows its ``mesh``, its number of degrees of freedom ``ndofs``, the
seconds its phases took (``timings``, at least ``"assemble"`` and
``"solve"``), and can

- ``evaluate(points, cells=None)``: the discrete solution at points of shape
  ``(m, 2)``, each in the given cell (located by point-in-polygon when
  ``cells`` is None); scalar solutions return shape ``(m,)``, Stokes returns
  ``(velocity (m, 2), pressure (m,))``;
- ``errors(problem) -> dict``: global errors against an exact solution;
- ``local_errors(problem) -> ndarray (n_cells,)``: one error per cell, the
  quantity adaptive marking uses with an exact solution;
- ``estimate(problem) -> ndarray (n_cells,)``: the residual a posteriori
  indicators ``eta_K`` (:mod:`polyrefine.estimators`), computed from the
  discrete solution and the data ``f``, ``g`` (``beta``, ``nu``) only, with
  ``sqrt(sum eta_K^2)`` the global estimate; Stokes solutions raise
  InputError (no estimator).

Error keys
----------
Scalar problems (Poisson, advection-diffusion), every method:

- ``"l2"``: ``||u - u_h||_0`` (VEM: of the projection ``Pi^nabla u_h``);
- ``"h1"``: the broken H1 seminorm ``|u - u_h|_{1,h}`` (VEM: of ``Pi^nabla u_h``);
- ``"energy"``: the method's own energy norm of the error: VEM
  ``sqrt(d^T K d)`` with ``d`` the vertex interpolant of u minus u_h, PolyDG
  the DG norm (equal to its ``"dg"`` key).

Method-specific keys are allowed (PolyDG: ``"dg"``). Stokes:
``"velocity_h1"``, ``"velocity_l2"``, ``"velocity_dg"``, ``"pressure_l2"``.

This module also holds the helpers the solvers share to check user data:
:func:`field_values` (a callable or constant evaluated at points, of the
points' shape or an InputError naming it) and :func:`locate`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from .errors import InputError
from .ragged import offsets_from_sizes

if TYPE_CHECKING:  # type names only: solution sits below mesh and problems in the layers
    from .mesh import PolyMesh

#: User data: a vectorized callable of ``(x, y)`` or a constant.
Field = Callable[..., Any] | float | ArrayLike

__all__ = [
    "Solution",
    "SolutionBase",
    "COMMON_KEYS",
    "STOKES_KEYS",
    "field_values",
    "pair_values",
    "locate",
    "check_cells",
]

#: error keys every scalar solution reports
COMMON_KEYS = ("l2", "h1", "energy")
#: error keys every Stokes solution reports
STOKES_KEYS = ("velocity_h1", "velocity_l2", "pressure_l2")


@runtime_checkable
class Solution(Protocol):
    """What adapt, the CLI and the reproduce study need from a discrete solution."""

    mesh: object
    timings: dict

    @property
    def ndofs(self) -> int: ...

    def evaluate(self, points: ArrayLike, cells: ArrayLike | None = None) -> Any: ...

    def errors(self, problem: Any) -> dict: ...

    def local_errors(self, problem: Any) -> np.ndarray: ...

    def estimate(self, problem: Any) -> np.ndarray: ...


class SolutionBase:
    """Shared code of the solution classes: points and cells of :meth:`evaluate`."""

    mesh: object

    def _points_cells(self, points, cells):
        points = np.asarray(points, dtype=np.float64)
        if points.ndim > 2 or points.shape[-1:] != (2,):
            raise InputError(f"points must have shape (m, 2), got {points.shape}")
        points = points.reshape(-1, 2)
        cells = locate(self.mesh, points) if cells is None else check_cells(cells, len(points), self.mesh.n_cells)
        return points, cells


def require_exact(problem: Any) -> None:
    """Raise InputError unless ``problem`` carries an exact solution (``u`` and ``grad``): errors need one."""
    if getattr(problem, "u", None) is None or getattr(problem, "grad", None) is None:
        name = getattr(problem, "name", "") or "given"
        raise InputError(f"problem {name!r} has no exact solution: errors are unavailable (use sol.estimate(problem))")


# ------------------------------------------------------------ user data
def field_values(fn: Field, x: np.ndarray, y: np.ndarray, name: str) -> np.ndarray:
    """A scalar data function at points: ``fn(x, y)`` (callable) or the constant ``fn``.

    The result has the shape of ``x`` (a callable returning a 0-d scalar is
    read as a constant); any other shape, or a non-numeric value, raises
    InputError naming ``name``.
    """
    shape = np.shape(x)
    if callable(fn):
        try:
            val = np.asarray(fn(x, y), dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InputError(f"{name} must return numbers: {exc}") from None
        if val.shape == shape:
            return val
        if val.ndim == 0:
            return np.broadcast_to(val, shape)
        raise InputError(f"{name}(x, y) must return an array of the shape of x {shape}, got shape {val.shape}")
    try:
        c = float(fn)
    except (TypeError, ValueError):
        raise InputError(
            f"{name} must be a vectorized callable of (x, y) or a number, got {type(fn).__name__}"
        ) from None
    return np.full(shape, c)


def pair_values(fn: Field, x: np.ndarray, y: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """A vector data function at points: two arrays of the shape of ``x``.

    ``fn`` is a callable returning a pair ``(first, second)`` or a constant
    pair; each component follows the rule of :func:`field_values`.
    """
    out = fn(x, y) if callable(fn) else fn
    try:
        a, b = out
    except (TypeError, ValueError):
        raise InputError(f"{name} must return a pair (first, second component)") from None
    return (field_values(lambda *_: a, x, y, f"{name}[0]"), field_values(lambda *_: b, x, y, f"{name}[1]"))


# ------------------------------------------------------------ points and cells
def locate(mesh: PolyMesh, points: ArrayLike) -> np.ndarray:
    """Cell containing each point (point-in-polygon with a shapely STRtree).

    Points on an edge or vertex get one of the touching cells.

    Parameters
    ----------
    mesh : PolyMesh
    points : array_like of shape (m, 2)

    Returns
    -------
    ndarray of shape (m,), int64

    Raises
    ------
    InputError
        If a point lies outside every cell.
    """
    import shapely  # lazy: shapely adds 20-27 ms to ``import polyrefine``; only point location needs it

    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    tree = shapely.STRtree(_shapely_cells(mesh))
    pidx, cidx = tree.query(shapely.points(points), predicate="intersects")
    cell = np.full(len(points), -1, dtype=np.int64)
    # the first hit wins; reversing makes the earliest assignment the last write
    cell[pidx[::-1]] = cidx[::-1]
    bad = np.flatnonzero(cell < 0)
    if len(bad):
        raise InputError(f"point {bad[0]} {points[bad[0]].tolist()} lies outside the mesh")
    return cell


def _shapely_cells(mesh):
    """The cells as an array of shapely polygons (vectorized, via closed ragged rings)."""
    import shapely  # lazy: shapely adds 20-27 ms to ``import polyrefine``; only point location needs it

    sizes = np.asarray(mesh.cell_sizes)
    ring = offsets_from_sizes(sizes + 1)
    # each ring: the cell's vertices followed by its first vertex
    pos = np.arange(ring[-1]) - np.repeat(ring[:-1], sizes + 1)
    cell = np.repeat(np.arange(mesh.n_cells), sizes + 1)
    src = mesh.offsets[cell] + np.where(pos < sizes[cell], pos, 0)
    return shapely.from_ragged_array(
        shapely.GeometryType.POLYGON, mesh.xy[src], (ring, np.arange(mesh.n_cells + 1, dtype=np.int64))
    )


def check_cells(cells: ArrayLike, m: int, n_cells: int) -> np.ndarray:
    """``cells`` as int64 of shape ``(m,)`` with values in ``[0, n_cells)``, or InputError."""
    cells = np.asarray(cells)
    if cells.shape != (m,) or not np.issubdtype(cells.dtype, np.integer):
        raise InputError(f"cells must be an integer array of shape ({m},), got {cells.dtype} {cells.shape}")
    if len(cells) and (cells.min() < 0 or cells.max() >= n_cells):
        raise InputError(f"cells must lie in [0, {n_cells}), got values in [{cells.min()}, {cells.max()}]")
    return cells.astype(np.int64)
