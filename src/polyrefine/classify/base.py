"""The classifier protocol shared by the CNN and the classical classifiers."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import InputError
from ..ragged import polygons as _coerce

__all__ = [
    "Classifier",
    "check_labels",
    "check_cell_labels",
    "MAX_LABEL",
    "ragged_input",
    "d4_transforms",
    "orientation_invariant",
    "merge_equivalent",
    "rank_rules",
    "decide",
    "DECISIONS",
]

#: How a CNN turns its label probabilities into a label (:func:`decide`; docs/design.md#corners-first, docs/design.md#rule-guard).
#: ``"guarded"`` is ``"rule"`` here: the refinement engine guards every cell (it rejects a rule that is not a
#: real refinement of the cell in the mesh and takes the cell's next rule from :func:`rank_rules`); the name
#: stays accepted because shipped model metadata (cnn4-ranked) records it.
DECISIONS = ("label", "rule", "guarded")

#: The largest label :func:`check_cell_labels` accepts (labels are numbers of sides).
MAX_LABEL = 2**31 - 1


@runtime_checkable
class Classifier(Protocol):
    """What refinement needs from a shape classifier (docs/design.md#classifiers).

    Attributes
    ----------
    labels : tuple of int
        The classes, as numbers of sides, increasing (e.g. ``(3, 4, 5, 6)``).
    """

    labels: tuple

    def predict(self, polygons) -> np.ndarray:
        """Labels, ndarray of shape (n,) int: one of ``labels`` per polygon."""

    def predict_proba(self, polygons) -> np.ndarray:
        """Class scores, ndarray of shape (n, len(labels)), rows summing to 1."""

    # Optional: ``predict_ranked(polygons) -> (labels (n,), ranking (n, r))``, the labels of ``predict`` and
    # each polygon's rules from the most probable down (:func:`rank_rules`). The refinement engine tries a
    # cell's next rule when its first is not a real refinement; without the method it goes on with MP.


def check_labels(labels):
    """A classifier's label set: a tuple of at least two strictly increasing int labels >= 3.

    Never re-sorted: the order is the order of the classifier's scores (``predict_proba`` columns).
    """
    try:
        out = tuple(int(L) for L in labels)
        if any(isinstance(L, (bool, np.bool_)) or int(L) != L for L in labels):
            raise TypeError
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"labels must be integers >= 3, got {labels!r}") from None
    if len(out) < 2 or out[0] < 3 or any(b <= a for a, b in zip(out, out[1:])):
        raise InputError(f"labels must be at least two strictly increasing integers >= 3, got {labels!r}")
    return out


def check_cell_labels(labels, n):
    """One label per polygon, as a classifier's ``predict`` returned them, checked: int64 array of shape (n,).

    Refinement calls this on every classifier output before using it (a label
    is a number of sides: an integer in ``[3, MAX_LABEL]``; a float label
    holding such an integer, e.g. ``4.0``, is accepted).

    Parameters
    ----------
    labels : array_like
        What ``predict`` returned for ``n`` polygons.
    n : int
        Number of polygons classified.

    Returns
    -------
    ndarray of shape (n,), int64

    Raises
    ------
    InputError
        Wrong shape, or a label that is not such an integer (a string,
        NaN, 3.5, 1e20, 2, a bool, ...); the message names the first bad
        label and its polygon.
    """
    a = np.asarray(labels)
    if a.shape != (n,):
        raise InputError(f"the classifier returned labels of shape {a.shape} for {n} polygons, expected ({n},)")
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    if a.dtype == bool or not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        i = 0
        if a.dtype == object:  # the first element that is not a real number
            bad = [
                j for j, v in enumerate(a.tolist()) if isinstance(v, bool) or not isinstance(v, (int, float, np.number))
            ]
            i = bad[0] if bad else 0
            if not bad:
                return check_cell_labels(np.asarray(a.tolist(), dtype=float), n)
        raise InputError(
            f"the classifier returned a label that is not a number of sides: {_py(a[i])!r} for polygon {i} "
            f"(labels of dtype {a.dtype}; labels must be integers >= 3)"
        )
    with np.errstate(invalid="ignore"):
        ok = (a >= 3) & (a <= MAX_LABEL)
        if np.issubdtype(a.dtype, np.floating):
            ok &= np.isfinite(a) & (a == np.round(a))
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        raise InputError(
            f"the classifier returned label {_py(a[i])!r} for polygon {i}: labels must be integers in "
            f"[3, {MAX_LABEL}] (numbers of sides)"
        )
    return a.astype(np.int64)


def ragged_input(polygons):
    """``(xy, offsets)`` of any accepted polygon input (see :func:`polyrefine.ragged.polygons`)."""
    xy, rag = _coerce(polygons, check=True)
    return xy, rag.offsets


def merge_equivalent(proba, labels, n_vertices):
    """Probabilities of the distinct refinement rules of each polygon (docs/design.md#corners-first).

    Refinement uses ``L' = min(L, n)`` for an ``n``-gon (docs/design.md#refinement-points): every label ``L >= n`` is one rule, the
    one of the smallest such label. This sums their probabilities onto that label and sets the others to 0,
    so that ``argmax`` picks the most probable *rule*, not the most probable label: a quadrilateral with
    ``p = (0.39, 0.37, 0.24, 0)`` over labels 3-6 has rule "3" at 0.39 and rule "4" at 0.61.

    Parameters
    ----------
    proba : ndarray of shape (n, len(labels))
    labels : sequence of int, increasing
    n_vertices : ndarray of shape (n,), int
        Vertex count of each polygon (its hanging nodes included, as refinement counts them).

    Returns
    -------
    ndarray of the shape of ``proba``; rows still sum to what they summed to.
    """
    p = np.asarray(proba)
    L = np.asarray(labels)
    n = np.asarray(n_vertices).reshape(-1, 1)
    if p.ndim != 2 or p.shape != (len(n), len(L)):
        raise InputError(f"proba of shape {p.shape} does not match {len(n)} polygons and {len(L)} labels")
    tail = np.cumsum(p[:, ::-1], axis=1)[:, ::-1]  # sum of p over the labels >= each label
    ge = L[None, :] >= n
    first = ge & ~np.concatenate([np.zeros((len(n), 1), dtype=bool), ge[:, :-1]], axis=1)
    return np.where(~ge, p, np.where(first, tail, 0.0)).astype(p.dtype, copy=False)


def rank_rules(proba, labels, n_vertices) -> np.ndarray:
    """Each polygon's distinct refinement rules, from the most probable down (docs/design.md#corners-first).

    The probabilities of the labels that are one rule for an ``n``-gon are summed
    (:func:`merge_equivalent`); a label repeating a smaller label's rule, and a rule of probability 0,
    is left out. Ties go to the smaller label.

    Parameters
    ----------
    proba : ndarray of shape (n, len(labels))
    labels : sequence of int, increasing
    n_vertices : ndarray of shape (n,), int

    Returns
    -------
    ndarray of shape (n, len(labels)), int64
        Labels, row by row in decreasing probability of their rule; -1 after the last rule of a row.
    """
    p = merge_equivalent(np.asarray(proba, dtype=np.float64), labels, n_vertices)
    L = np.asarray(labels, dtype=np.int64)
    order = np.argsort(-p, axis=1, kind="stable")
    ranked = L[order]
    ranked[np.take_along_axis(p, order, axis=1) <= 0] = -1
    return ranked


def _py(x):
    """A NumPy scalar as the Python value it holds (for messages)."""
    return x.item() if isinstance(x, np.generic) else x


def d4_transforms(xy):
    """The eight symmetries of the square applied to coordinates: ``[((k, mirror), xy'), ...]`` with ``k``
    quarter turns counter-clockwise, then the mirror x -> -x when ``mirror`` (the identity first)."""
    xy = np.asarray(xy, dtype=np.float64)
    out = []
    for k in range(4):
        for mirror in (False, True):
            p = xy.copy()
            for _ in range(k):
                p = np.stack([-p[:, 1], p[:, 0]], axis=1)
            if mirror:
                p[:, 0] = -p[:, 0]
            out.append(((k, mirror), p))
    return out


def orientation_invariant(classifier, polygons):
    """Per polygon, whether ``classifier`` gives it one label under all eight symmetries of the square
    (rotations by multiples of 90 degrees and mirrors: the orientation measure of the report). A mirrored polygon
    is clockwise; it is passed as it is (classifiers accept either orientation).

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    xy, offsets = ragged_input(polygons)
    labels = np.stack([np.asarray(classifier.predict((p, offsets))) for _, p in d4_transforms(xy)])
    return (labels == labels[0]).all(axis=0)


def decide(proba, labels, polygons, decision):
    """Each polygon's label from the classifier's probabilities, by ``decision`` (:data:`DECISIONS`).

    ``"label"``: the most probable label (the paper's argmax). ``"rule"``: the most probable refinement rule
    (:func:`merge_equivalent`). ``"guarded"``: as ``"rule"``; the guard itself, the most probable rule that
    is a real refinement of the cell in the mesh (docs/design.md#rule-guard), is the refinement engine's: it
    takes the cell's next rule from :func:`rank_rules` for the cells whose rule fails.

    Parameters
    ----------
    proba : ndarray of shape (n, len(labels))
    labels : sequence of int, increasing
    polygons : (xy, offsets)
        The polygons, in the order of ``proba``'s rows.
    decision : str

    Returns
    -------
    ndarray of shape (n,), int64
    """
    _, offsets = polygons
    L = np.asarray(labels, dtype=np.int64)
    if decision == "label":
        return L[np.asarray(proba).argmax(axis=1)]
    if decision not in DECISIONS:
        raise ValueError(f"decision must be one of {', '.join(DECISIONS)}, got {decision!r}")
    return L[merge_equivalent(proba, labels, np.diff(offsets)).argmax(axis=1)]
