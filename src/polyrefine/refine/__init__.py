"""Refinement of polygonal meshes: MP, CNN-MP and CNN-RP (paper sections 2-3, DESIGN 4.5-4.7).

The module itself is callable: ``polyrefine.refine(mesh, ...)`` is
:func:`refine`, and ``polyrefine.refine.STRATEGIES`` is the registry.

Strategies
----------
- ``"mp"``: mid-point refinement; ``n`` children ``[c, m_{j-1}, v_j, m_j]``.
- ``"cnn-mp"`` (Algorithm 1): the classifier's label ``L`` gives ``L' =
  min(L, n)`` refinement points (Algorithm 2, :mod:`.points`); ``L'``
  children ``[c, r_i, boundary chain, r_{i+1}]``.
- ``"cnn-rp"`` (Algorithm 3): rule chosen by ``L'``. ``L' = 3``: inner
  triangle ``[r_1, r_2, r_3]`` plus three corner pieces; ``L' = 4``: as
  CNN-MP; ``L' >= 5`` (also every label above the largest trained class): an
  inner regular ``L'``-gon ``W`` centred at ``c`` (circumradius
  :data:`~.core.INNER_FRACTION` of the distance from ``c`` to the
  boundary, rotated so that ``w_i`` points at ``r_i`` in the least-squares
  sense on angles), plus ``[r_i, chain, r_{i+1}, w_{i+1}, w_i]``: ``L' + 1``
  children.

The effective label ``L' = min(L, n)`` picks the rule, ``n`` being the number
of vertices the cell has when it is refined: an approximating polygon with
``L'`` vertices is an ``L'``-gon.

Centre ``c``: area centroid (``center="area"``, default) or the mean of the
vertices (``center="vertex-mean"``, the paper's literal definition; it counts
the aligned vertices the cell has when it is refined).

Order: ``"sequential"`` (default, the paper's behaviour) or
``"simultaneous"``; see :mod:`.core`. The refined mesh numbers its cells by
parent: the children of input cell 0 (or cell 0 itself if unmarked), then
those of cell 1, and so on; input points keep their indices.

Every refined mesh is valid and conforming; a cell whose children would be
invalid goes through the diagonal-split fallback (:mod:`.core`).

User strategies: any callable with the signature of :func:`mp`, registered
with :func:`register_strategy`; its result is checked with
``is_valid(raise_=True)``.
"""

from __future__ import annotations

import sys
import types


from . import core, points
from .core import RefineResult, best_diagonal, build_children, normalize_marked
from .points import approximating_polygon, refinement_points, subset_score

__all__ = [
    "refine",
    "run",
    "STRATEGIES",
    "register_strategy",
    "mp",
    "cnn_mp",
    "cnn_rp",
    "RefineResult",
    "approximating_polygon",
    "refinement_points",
    "subset_score",
    "build_children",
    "best_diagonal",
    "core",
    "points",
]

_ORDERS = ("sequential", "simultaneous")


_DEFAULT = {}


def _labeler(classifier):
    if classifier is None:
        if "cnn4" not in _DEFAULT:  # one ONNX session per process
            from .. import classify

            _DEFAULT["cnn4"] = classify.load("cnn4")
        classifier = _DEFAULT["cnn4"]
    if not hasattr(classifier, "predict"):
        raise ValueError(f"classifier must have a predict(polygons) method, got {type(classifier).__name__}")
    return classifier.predict


def run(mesh, strategy="cnn-rp", marked=None, classifier=None, order="sequential", center="area", validate=True):
    """Refine with a built-in strategy and return the mesh with statistics.

    Parameters
    ----------
    mesh : PolyMesh
    strategy : {"mp", "cnn-mp", "cnn-rp"}
    marked : None, ndarray of shape (n_cells,) bool, or ndarray of int
        Cells to refine (None: all).
    classifier : object with ``predict(polygons) -> labels``, optional
        Not used by "mp"; None loads ``polyrefine.classify.load("cnn4")``.
    order : {"sequential", "simultaneous"}
    center : {"area", "vertex-mean"}
    validate : bool
        Check the input mesh (raises ValueError naming the problem).

    Returns
    -------
    RefineResult
        ``.mesh`` (with ``.parent``), ``.labels``, ``.fallback``, ``.kept``, ``.timings``.
    """
    if strategy not in core.RULES:
        raise ValueError(f"run() takes a built-in strategy; valid: {', '.join(core.RULES)}; got {strategy!r}")
    if order not in _ORDERS:
        raise ValueError(f"order must be one of {_ORDERS}, got {order!r}")
    labeler = None if strategy == "mp" else _labeler(classifier)
    return core.refine_mesh(mesh, strategy, marked, labeler, order, center, validate=validate)


def mp(mesh, marked=None, classifier=None, order="sequential", center="area"):
    """Mid-point refinement (the classifier is ignored). Returns a PolyMesh with ``.parent``."""
    return run(mesh, "mp", marked, None, order, center).mesh


def cnn_mp(mesh, marked=None, classifier=None, order="sequential", center="area"):
    """CNN-enhanced mid-point refinement (paper Algorithm 1). Returns a PolyMesh with ``.parent``."""
    return run(mesh, "cnn-mp", marked, classifier, order, center).mesh


def cnn_rp(mesh, marked=None, classifier=None, order="sequential", center="area"):
    """CNN-enhanced reference-polygon refinement (paper Algorithm 3). Returns a PolyMesh with ``.parent``."""
    return run(mesh, "cnn-rp", marked, classifier, order, center).mesh


STRATEGIES = {"mp": mp, "cnn-mp": cnn_mp, "cnn-rp": cnn_rp}
"""Registry: name -> callable(mesh, marked=None, classifier=None, order=..., center=...) -> PolyMesh."""

_BUILTIN = dict(STRATEGIES)


def register_strategy(name, func):
    """Add a user strategy to :data:`STRATEGIES`.

    Parameters
    ----------
    name : str
    func : callable(mesh, marked=None, classifier=None, order="sequential", center="area") -> PolyMesh
        Its result must be a valid mesh with ``parent`` set.
    """
    if not isinstance(name, str) or not name:
        raise ValueError("strategy name must be a non-empty string")
    if not callable(func):
        raise ValueError(f"strategy {name!r} must be callable")
    if name in _BUILTIN:
        raise ValueError(f"cannot replace the built-in strategy {name!r}")
    STRATEGIES[name] = func


def refine(mesh, strategy="cnn-rp", marked=None, classifier=None, order="sequential", center="area"):
    """Refine the marked cells of a mesh.

    Parameters
    ----------
    mesh : PolyMesh
        A valid mesh (checked; a ValueError names the problem).
    strategy : str
        A key of :data:`STRATEGIES` ("mp", "cnn-mp", "cnn-rp" or a registered one).
    marked : None, ndarray of shape (n_cells,) bool, or ndarray of int
        Cells to refine (None: all).
    classifier : object with ``predict(polygons) -> labels``, optional
        None loads ``polyrefine.classify.load("cnn4")`` (not needed by "mp").
    order : {"sequential", "simultaneous"}
    center : {"area", "vertex-mean"}

    Returns
    -------
    PolyMesh
        Valid and conforming, with ``parent`` of shape (n_cells,): the input cell of each cell.

    Examples
    --------
    >>> import polyrefine as pr
    >>> m = pr.PolyMesh([[0, 0], [1, 0], [1, 1], [0, 1]], [[0, 1, 2, 3]])
    >>> r = pr.refine(m, "mp")
    >>> r.n_cells, r.parent.tolist()
    (4, [0, 0, 0, 0])
    """
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown strategy {strategy!r}; valid strategies: {', '.join(STRATEGIES)}")
    if order not in _ORDERS:
        raise ValueError(f"order must be one of {_ORDERS}, got {order!r}")
    if center not in ("area", "vertex-mean"):
        raise ValueError(f"center must be 'area' or 'vertex-mean', got {center!r}")
    func = STRATEGIES[strategy]
    if strategy in _BUILTIN and func is _BUILTIN[strategy]:
        return func(mesh, marked=marked, classifier=classifier, order=order, center=center)
    mesh.is_valid(raise_=True, allow_holes=True)
    normalize_marked(marked, mesh.n_cells)
    new = func(mesh, marked=marked, classifier=classifier, order=order, center=center)
    new.is_valid(raise_=True, allow_holes=True)
    if new.parent is None or len(new.parent) != new.n_cells:
        raise ValueError(f"strategy {strategy!r} returned a mesh without a parent for every cell")
    return new


class _CallableModule(types.ModuleType):
    """Lets ``polyrefine.refine(mesh, ...)`` call :func:`refine` while being a module."""

    def __call__(self, *args, **kwargs):
        return refine(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
