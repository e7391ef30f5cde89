"""Refinement of polygonal meshes: MP, CNN-MP and CNN-RP (paper sections 2-3, docs/design.md#refinement-rules).

``polyrefine.refine(mesh, ...)`` is :func:`refine`; the strategies are
:class:`Strategy` objects in the registry :data:`STRATEGIES` (also reachable
as ``polyrefine.refine.STRATEGIES``).

Strategies
----------
- ``"mp"`` (:data:`MP`): mid-point refinement; ``n`` children ``[c, m_{j-1}, v_j, m_j]``.
- ``"cnn-mp"`` (:data:`CNN_MP`, Algorithm 1): the classifier's label ``L`` gives ``L' =
  min(L, n)`` refinement points (Algorithm 2, :mod:`.points`); ``L'``
  children ``[c, r_i, boundary chain, r_{i+1}]``.
- ``"cnn-rp"`` (:data:`CNN_RP`, Algorithm 3): rule chosen by ``L'``. ``L' = 3``: inner
  triangle ``[r_1, r_2, r_3]`` plus three corner pieces; ``L' = 4``: as
  CNN-MP; ``L' >= 5`` (also every label above the largest trained class): an
  inner regular ``L'``-gon ``W`` centred at ``c`` (circumradius
  :data:`~.builders.INNER_FRACTION` of the distance from ``c`` to the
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
``"simultaneous"``; see :mod:`.engine`. The refined mesh numbers its cells by
parent: the children of input cell 0 (or cell 0 itself if unmarked), then
those of cell 1, and so on; input points keep their indices.

Guard: a cell whose rule is not a real refinement of it as it sits in the mesh
(fewer than two children, or a child of more than :data:`SHRINK` (0.75) of its
diameter) takes its next most probable rule (a classifier with
``predict_ranked``), then MP, then the convex-decomposition fallback below;
only the failing cells are rebuilt, under every classifier.

Every refined mesh is valid and conforming; a cell whose children would be
invalid, or a non-convex cell whose children would not shrink to sqrt(0.75)
of its diameter, goes through the convex-decomposition fallback
(:mod:`.engine`, :mod:`.validity`, :mod:`.decompose`): after two uniform steps every descendant
has at most 0.75 of its ancestor's diameter.

User strategies: a :class:`Strategy` with its own children builder (see
:mod:`.strategy`), registered with :func:`register_strategy`; it gets the
waves, conformity, the validity check, the fallback and the
:class:`RefineResult` exactly as the built-in ones.

Cell data: every child carries its parent's row of every ``cell_data``
field; point data is dropped (``RefineResult.dropped_point_data``).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from .. import classify as _classify
from ..errors import InputError
from ..mesh import PolyMesh
from . import points
from .builders import INNER_FRACTION
from .children import Children
from .decompose import convex_pieces
from .engine import (
    CENTRES,
    BlockResult,
    RefineResult,
    merge_blocks,
    normalize_marked,
    refine_mesh,
)
from .points import approximating_polygon, refinement_points, subset_score
from .strategy import (
    CNN_MP,
    CNN_RP,
    MP,
    STRATEGIES,
    Strategy,
    build_children,
    get_strategy,
    register_strategy,
)
from .validity import AREA_RTOL, MIN_CHILD_AREA, SHRINK, SHRINK_DIRECT, area_tolerance

__all__ = [
    "refine",
    "Strategy",
    "STRATEGIES",
    "register_strategy",
    "get_strategy",
    "MP",
    "CNN_MP",
    "CNN_RP",
    "ORDERS",
    "CENTRES",
    "Children",
    "RefineResult",
    "BlockResult",
    "merge_blocks",
    "approximating_polygon",
    "refinement_points",
    "subset_score",
    "build_children",
    "convex_pieces",
    "SHRINK",
    "SHRINK_DIRECT",
    "AREA_RTOL",
    "MIN_CHILD_AREA",
    "INNER_FRACTION",
    "area_tolerance",
    "normalize_marked",
    "points",
]

ORDERS = ("sequential", "simultaneous")
"""Accepted values of ``order``."""


def refine(
    mesh: PolyMesh,
    strategy: str | Strategy = "cnn-rp",
    marked: np.ndarray | None = None,
    classifier: str | os.PathLike | Any | None = None,
    order: str = "sequential",
    center: str = "area",
    *,
    validate: bool = True,
    result: bool = False,
    guard: bool = True,
) -> PolyMesh | RefineResult:
    """Refine the marked cells of a mesh.

    Parameters
    ----------
    mesh : PolyMesh
        A valid mesh (checked unless ``validate=False``; a MeshError names the problem).
    strategy : str or Strategy
        A key of :data:`STRATEGIES` ("mp", "cnn-mp", "cnn-rp" or a registered one), or a Strategy.
    marked : None, ndarray of shape (n_cells,) bool, or ndarray of int
        Cells to refine (None: all).
    classifier : None, str, path or object with ``predict(polygons) -> labels``
        Resolved by :func:`polyrefine.classify.resolve` (None: the shipped
        default, ``classify.DEFAULT`` = "cnn4-ranked"); not used, and not loaded, when the strategy needs no classifier ("mp").
        A classifier with ``predict_ranked`` (the CNN models) also gives each cell's next rules, which
        the guard tries.
    order : {"sequential", "simultaneous"}
    center : {"area", "vertex-mean"}
    validate : bool
        Check the input mesh (``is_valid(raise_=True, allow_holes=True)``); the refined mesh declares the
        input's holes (``n_holes``).
    result : bool
        Return the :class:`RefineResult` instead of the mesh.
    guard : bool
        The engine's guard (docs/design.md#rule-guard): a cell whose rule is not a real refinement of it as it
        sits in the mesh (fewer than two children, or a child of more than :data:`SHRINK` of its
        diameter) takes its next most probable rule, then MP, then the convex-decomposition fallback;
        only those cells are rebuilt. False takes every cell's first rule whatever it gives (how
        :mod:`polyrefine.labeling` measures rules).

    Returns
    -------
    PolyMesh or RefineResult
        The refined mesh, valid and conforming, with ``parent`` of shape
        (n_cells,): the input cell of each cell, and every cell-data field of
        the input carried from the parent. With ``result=True`` the
        :class:`RefineResult` (``.mesh``, ``.labels``, ``.fallback``,
        ``.kept``, ``.timings``, ``.n_classified``, ``.dropped_point_data``).

    Raises
    ------
    InputError
        Unknown strategy / order / center (the message lists the valid ones),
        bad ``marked``, an invalid mesh, a bad classifier or labels.

    Examples
    --------
    >>> import polyrefine as pr
    >>> m = pr.PolyMesh([[0, 0], [1, 0], [1, 1], [0, 1]], [[0, 1, 2, 3]])
    >>> r = pr.refine(m, "mp")
    >>> r.n_cells, r.parent.tolist()
    (4, [0, 0, 0, 0])
    >>> pr.refine(m, "mp", result=True).labels.tolist()
    [4]
    """
    strategy = get_strategy(strategy)
    if order not in ORDERS:
        raise InputError(f"order must be one of {', '.join(ORDERS)}, got {order!r}")
    if center not in CENTRES:
        raise InputError(f"center must be one of {', '.join(CENTRES)}, got {center!r}")
    clf = _classify.resolve(classifier) if strategy.needs_classifier else None
    res = refine_mesh(
        mesh, strategy, marked, clf, order, center, validate=validate, fallback_strategy=STRATEGIES["mp"], guard=guard
    )
    return res if result else res.mesh


# ``polyrefine.refine`` is this function; these keep ``pr.refine.STRATEGIES`` & co. working
refine.STRATEGIES = STRATEGIES
refine.Strategy = Strategy
refine.register_strategy = register_strategy
refine.get_strategy = get_strategy
refine.RefineResult = RefineResult
