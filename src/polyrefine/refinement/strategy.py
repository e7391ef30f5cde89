"""Refinement strategies as objects, and their one registry (docs/design.md#refinement-rules).

A :class:`Strategy` says how a batch of cells is cut into children; the
engine (:mod:`.engine`) does everything else for every strategy alike: the
sequential waves, the points earlier cells inserted on the edges (P\\*),
conformity, the validity check, the convex-decomposition fallback and the
:class:`~.engine.RefineResult`. The built-in builders are in :mod:`.builders`.

The plug-in point is the *children builder*, called once per batch of ``m``
cells that have the same number ``n`` of vertices (of P\\*) and the same
effective label ``L' = min(L, n)``::

    children(xy, label, centres, areas) -> Children

``xy`` of shape ``(m, n, 2)`` (counter-clockwise), ``label`` the int ``L'``
(``n`` for a strategy that needs no classifier), ``centres`` of shape
``(m, 2)`` (the area centroid or the vertex mean, by the ``center`` argument
of :func:`~polyrefine.refinement.refine`), ``areas`` of shape ``(m,)`` (their
signed areas). The children are written in
*extended-boundary tokens*: ``2 k`` is vertex ``k``, ``2 k + 1`` the midpoint
of edge ``k``, ``-1 - s`` the strategy's own point ``special_xy[parent, s]``
(an interior point, e.g. the centre). See :class:`~.children.Children`.

Examples
--------
Cut every cell into triangles from its centre through vertices and midpoints:

>>> import numpy as np
>>> from polyrefine.refinement import Children, Strategy, register_strategy
>>> def fan(xy, label, centres, areas):
...     m, n, _ = xy.shape
...     j = np.arange(2 * n)
...     one = np.stack([np.full(2 * n, -1), j, (j + 1) % (2 * n)], axis=1).ravel()
...     return Children(tokens=np.tile(one, m), child_sizes=np.full(2 * n * m, 3),
...                     child_parent=np.repeat(np.arange(m), 2 * n), special_xy=centres[:, None, :])
>>> FAN = register_strategy(Strategy("fan", fan, needs_classifier=False))
>>> import polyrefine as pr
>>> square = pr.PolyMesh([[0, 0], [1, 0], [1, 1], [0, 1]], [[0, 1, 2, 3]])
>>> pr.refine(square, "fan").n_cells
8
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import geometry
from ..errors import InputError
from .builders import cnn_mp_children, cnn_rp_children, mp_children
from .children import Children, _centres, _checked

__all__ = ["Strategy", "STRATEGIES", "register_strategy", "get_strategy", "build_children", "MP", "CNN_MP", "CNN_RP"]


@dataclass(frozen=True)
class Strategy:
    """A refinement strategy.

    Attributes
    ----------
    name : str
        Its key in :data:`STRATEGIES`.
    children : callable(xy, label, centres, areas) -> Children
        The children builder for a batch of same-size cells (module docstring).
    needs_classifier : bool
        Whether the labels come from a shape classifier. If False the label
        of a cell is its vertex count (of P\\*) and no classifier is loaded.
    description : str
        One line for listings.
    """

    name: str
    children: Callable[[np.ndarray, int, np.ndarray, np.ndarray], Children]
    needs_classifier: bool = True
    description: str = ""

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise InputError("strategy name must be a non-empty string")
        if not callable(self.children):
            raise InputError(
                f"strategy {self.name!r}: children must be callable(xy, label, centres, areas) -> Children"
            )


MP = Strategy(
    "mp", mp_children, needs_classifier=False, description="mid-point refinement: n children [c, m_{j-1}, v_j, m_j]"
)
CNN_MP = Strategy(
    "cnn-mp", cnn_mp_children, description="CNN-enhanced mid-point refinement (paper Algorithm 1): L' children"
)
CNN_RP = Strategy(
    "cnn-rp", cnn_rp_children, description="CNN-enhanced reference-polygon refinement (paper Algorithm 3)"
)

STRATEGIES: dict[str, Strategy] = {s.name: s for s in (MP, CNN_MP, CNN_RP)}
"""The registry: name -> :class:`Strategy`."""

_BUILTIN = frozenset(STRATEGIES)


def register_strategy(strategy: Strategy) -> Strategy:
    """Add a user strategy to :data:`STRATEGIES` (replacing a user strategy of the same name).

    Parameters
    ----------
    strategy : Strategy

    Returns
    -------
    Strategy
        The argument, so that the call can be used as an expression.

    Raises
    ------
    InputError
        Not a :class:`Strategy`, or the name of a built-in strategy.
    """
    if not isinstance(strategy, Strategy):
        raise InputError(
            f"register_strategy takes a Strategy (name, children builder, needs_classifier), got {type(strategy).__name__}"
        )
    if strategy.name in _BUILTIN:
        raise InputError(f"cannot replace the built-in strategy {strategy.name!r}")
    STRATEGIES[strategy.name] = strategy
    return strategy


def get_strategy(strategy: Strategy | str) -> Strategy:
    """The :class:`Strategy` of a registered name, or the object itself.

    Raises
    ------
    InputError
        An unknown name (the message lists the valid ones) or another type.
    """
    if isinstance(strategy, Strategy):
        return strategy
    if isinstance(strategy, str) and strategy in STRATEGIES:
        return STRATEGIES[strategy]
    raise InputError(f"unknown strategy {strategy!r}; valid strategies: {', '.join(STRATEGIES)}")


def build_children(
    xy: np.ndarray,
    lp: int,
    strategy: Strategy | str,
    center: str = "area",
    c: np.ndarray | None = None,
    parea: np.ndarray | None = None,
) -> Children:
    """Children of ``m`` polygons with ``n`` vertices and effective label ``lp``, every field set.

    Parameters
    ----------
    xy : ndarray of shape (m, n, 2)
        Counter-clockwise polygons.
    lp : int
        Effective label ``min(L, n)`` (ignored by "mp", which uses ``n``).
    strategy : Strategy or str
        A :class:`Strategy` or the name of a registered one.
    center : {"area", "vertex-mean"}
    c, parea : ndarray of shape (m, 2) and (m,), optional
        The centres and signed areas of the polygons, if already known
        (they must equal what :func:`_centres` and ``geometry.signed_area`` give).

    Returns
    -------
    Children
    """
    strategy = get_strategy(strategy)
    m, n, _ = xy.shape
    if c is None:
        c = _centres(xy, center)
    if parea is None:
        parea = geometry.signed_area(xy.reshape(-1, 2), np.arange(0, m * n + 1, n))
    return _checked(strategy.children(xy, lp, c, parea), strategy, xy, parea)
