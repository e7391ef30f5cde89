"""Outcome-ranked labels: label a cell by the refinement that serves it best (paper section 2.2).

The paper proposes (section 2.2) to "pick a polygon and apply different
refinement strategies; rank the outcomes according to some criterion; assign
the label corresponding to the refinement strategy which attained the highest
score", and (section 4) to train on real mesh elements labelled that way.
This module does both: :func:`rank_cells` is the automatic labeler and
:func:`real_cells` builds the dataset of cells of the project's own meshes
and of their refinements.

Labeler (:func:`rank_cells`)
----------------------------
Every cell is refined with every candidate rule: each label ``L`` of the
label set with CNN-RP and with CNN-MP (the engine of
:mod:`polyrefine.refinement`, a classifier that answers ``L`` for every
cell). The cells of a batch are normalized (bounding box longest side 1) and
laid side by side, disjoint, in one mesh, so one call of the engine refines
all of them with one rule: ``2 * len(labels)`` calls per batch, no Python
loop per cell.

Score of one outcome (one cell, one rule), with ``k`` children, ``rho`` the
largest child diameter over the parent's diameter, the six metrics of
:mod:`polyrefine.quality` of each child (UF relative to the largest sibling)
and ``E`` the interpolation error of :func:`interpolation_error` (of the
children summed, of the parent)::

    Q     = mean over the six metrics of (worst + mean over the children) / 2
    cost  = log2(k * rho**2)                  # children per unit of size reduction
    eff   = log2(k * E_children / E_parent)   # error per degree of freedom, relative
    score = Q - beta * cost - gamma * eff     if rho <= rho_max (a real refinement)
          = -inf                              otherwise

``k * rho**2`` is 1 for the ideal isotropic halving (four children of half
the diameter) and grows with each child that does not buy a size reduction;
``beta`` (:data:`BETA`) converts one doubling of it into quality. ``E`` is
the squared VEM energy error of the interpolant of the quadratics (h^4
scaling), so ``k * E_children / E_parent`` is 1 when the children are similar
to the parent, whatever their number, and grows when a rule makes children
on which a first-order method approximates worse per unknown: sliver
triangles with an angle near 180 degrees (the maximum-angle condition), cells
of very unequal sizes. ``gamma`` (:data:`GAMMA`) weights it. The score of a
label is the mean of its CNN-RP and CNN-MP scores (one classifier serves
both strategies); a label none of whose rules is a real refinement of the
cell is never chosen (``-inf``). ``BETA``, ``GAMMA`` and ``RHO_MAX`` were
chosen by the study of ``benchmarks/labeling.py``
(docs/design.md#ranked-labels, docs/design.md#error-per-unknown).

Optional one-step look-ahead (``lookahead=True``): the score of a rule adds
the mean, over its children, of the best score of each child (the children
refined with every rule in turn), so that a rule whose children refine
badly is charged for it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import meshes, quality, raster
from .errors import InputError
from .mesh import PolyMesh
from .ragged import Ragged
from .ragged import polygons as _polygons
from .refinement import refine
from .shapes import Dataset

__all__ = [
    "BETA",
    "GAMMA",
    "RHO_MAX",
    "STRATEGIES",
    "Ranking",
    "ConstantLabel",
    "rank_cells",
    "interpolation_error",
    "RankedClassifier",
    "real_refinement",
    "guarded_choice",
    "real_cells",
    "dataset",
    "DATASET_DEFAULTS",
]

#: Weight of the cost term log2(k rho^2) against the children quality Q (study: docs/design.md#ranked-labels).
BETA = 0.15
#: Weight of the error-per-unknown term log2(k E_children / E_parent) (study: docs/design.md#error-per-unknown).
GAMMA = 0.3
#: A rule is a real refinement of a cell when its largest child has at most this fraction of the parent's diameter.
RHO_MAX = 0.75
#: The strategies whose rules are ranked for each label.
STRATEGIES = ("cnn-rp", "cnn-mp")


class ConstantLabel:
    """A classifier that answers the same label for every polygon (drives the engine with one rule)."""

    def __init__(self, label):
        self.label = int(label)

    def predict(self, polygons):
        xy, rag = _polygons(polygons)
        return np.full(rag.n, self.label, dtype=np.int64)


@dataclass
class Ranking:
    """What :func:`rank_cells` found.

    Attributes
    ----------
    labels : ndarray of shape (n,), int
        The best label of each cell (the first of the label set when no rule is a real refinement).
    label_set : tuple of int
    strategies : tuple of str
    score : ndarray of shape (n, n_labels)
        Score of each label (mean over the strategies; -inf: not a real refinement).
    rule_score : ndarray of shape (n, n_labels, n_strategies)
    quality : ndarray of shape (n, n_labels, n_strategies)
        Q of each rule.
    n_children : ndarray of shape (n, n_labels, n_strategies), int
    rho : ndarray of shape (n, n_labels, n_strategies)
        Largest child diameter over the parent's.
    efficiency : ndarray of shape (n, n_labels, n_strategies)
        ``log2(k E_children / E_parent)`` of each rule (:func:`interpolation_error`; 0: children similar
        to the parent).
    feasible : ndarray of shape (n,), bool
        Some label has a finite score.
    params : dict
    """

    labels: np.ndarray
    label_set: tuple
    strategies: tuple
    score: np.ndarray
    rule_score: np.ndarray
    quality: np.ndarray
    n_children: np.ndarray
    rho: np.ndarray
    efficiency: np.ndarray
    feasible: np.ndarray
    params: dict = field(default_factory=dict)

    @property
    def candidates(self):
        """:attr:`score` with each label that is the same rule as a smaller one (an equal score: labels >= n
        of an n-gon) set to ``-inf``: the distinct candidates, the smallest label standing for its rule (the
        image of a cell does not show its hanging nodes, so the smallest label is the one to learn)."""
        s = np.where(np.isfinite(self.score), self.score, -np.inf)
        out = s.copy()
        for j in range(1, s.shape[1]):
            same = np.any(s[:, :j] == s[:, j : j + 1], axis=1)
            out[same, j] = -np.inf
        return out

    @property
    def margin(self):
        """Score of the best label minus that of the best label of a different score (another rule; labels
        >= n are one rule and tie), per cell: inf when every label is the same rule, -inf when infeasible."""
        s = np.where(np.isfinite(self.score), self.score, -np.inf)
        best = s.max(axis=1)
        with np.errstate(invalid="ignore"):
            other = np.where(s < best[:, None] - 1e-12, s, -np.inf).max(axis=1)
            return np.where(np.isfinite(best), best - other, -np.inf)


#: Hessians of the quadratics of :func:`interpolation_error`: an orthogonal basis of the symmetric 2 x 2
#: matrices, all of Frobenius norm sqrt(2), so the summed error is invariant under rotations and mirrors.
_HESSIANS = (np.eye(2), np.diag([1.0, -1.0]), np.array([[0.0, 1.0], [1.0, 0.0]]))


def interpolation_error(polygons):
    """Squared VEM energy error of the interpolant of quadratics, per polygon (closed form, no quadrature).

    For a polygon ``E`` and ``q(x) = x^T H x / 2``: ``I q`` is the lowest-order virtual element
    interpolant (the vertex values, linear along the edges), ``g`` the gradient of its projection
    ``Pi^nabla I q`` (``|E|^-1 sum_e |e| (q(a) + q(b)) / 2 n_e``, what the VEM computes) and ``p``
    that projection (its vertex mean equal to the mean of ``q``). The error is the VEM energy of
    ``q - I q`` seen by the method::

        |grad q - g|^2_{L2(E)}  +  sum_i (q(v_i) - p(v_i))^2       (consistency + "dofi-dofi" stabilization)

    summed over ``H`` in ``I``, ``diag(1, -1)`` and ``[[0, 1], [1, 0]]`` (rotation invariant). The first
    term is exact from the polygon's area, first and second moments (shoelace sums); on a triangle it is
    the H1 error of linear interpolation, which grows without bound as an angle tends to 180 degrees (the
    maximum-angle condition) and the second term vanishes. It scales as the fourth power of the size.

    Parameters
    ----------
    polygons : PolyMesh, sequence of (k, 2) arrays or (xy, offsets)
        Simple polygons (either orientation).

    Returns
    -------
    ndarray of shape (n,)

    Raises
    ------
    InputError
        A polygon of zero area (or a NaN coordinate).
    """
    xy, rag = _polygons(polygons)
    if rag.n == 0:
        return np.zeros(0)
    # vertex-mean coordinates (round-off: cells far from the origin); q changes by an affine function,
    # which the interpolant and the projection reproduce exactly
    p = xy - (rag.sum(xy) / rag.sizes[:, None])[rag.owner]
    x, y = p[:, 0], p[:, 1]
    xn, yn = x[rag.next], y[rag.next]
    cross = x * yn - xn * y
    sign = np.sign(rag.sum(cross))
    area = 0.5 * np.abs(rag.sum(cross))
    if not np.all(area > 0):
        bad = int(np.flatnonzero(~(area > 0))[0])
        raise InputError(f"interpolation_error needs polygons of positive area; polygon {bad} has area {area[bad]:g}")
    w = cross * sign[rag.owner]  # counter-clockwise
    first = np.stack([rag.sum((x + xn) * w), rag.sum((y + yn) * w)], axis=1) / 6.0
    ixx = rag.sum((x * x + x * xn + xn * xn) * w) / 12.0
    iyy = rag.sum((y * y + y * yn + yn * yn) * w) / 12.0
    ixy = rag.sum((x * yn + 2.0 * x * y + 2.0 * xn * yn + xn * y) * w) / 24.0
    second = np.stack([np.stack([ixx, ixy], -1), np.stack([ixy, iyy], -1)], -2)
    normal = np.stack([yn - y, x - xn], axis=1) * sign[rag.owner, None]  # outward, times the edge length
    total = np.zeros(rag.n)
    for H in _HESSIANS:
        q = 0.5 * np.einsum("ni,ij,nj->n", p, H, p)
        g = rag.sum(normal * (0.5 * (q + q[rag.next]))[:, None]) / area[:, None]
        # int |H x - g|^2 = tr(H^2 M2) - 2 g . H M1 + |E| |g|^2
        consistency = (
            np.einsum("jk,njk->n", H @ H, second)
            - 2.0 * np.einsum("ni,ij,nj->n", g, H, first)
            + area * np.einsum("ni,ni->n", g, g)
        )
        r = q - np.einsum("ni,ni->n", g[rag.owner], p)
        r -= (rag.sum(r) / rag.sizes)[rag.owner]
        total += consistency + rag.sum(r * r)
    return total


def _normalized_layout(xy, rag):
    """Cells scaled to bounding-box longest side 1 and laid on a grid of spacing 2: one mesh of disjoint cells."""
    n = rag.n
    unit = raster.normalize(xy, rag.offsets)
    side = int(np.ceil(np.sqrt(max(n, 1))))
    i = np.arange(n)
    shift = 2.0 * np.stack([i % side, i // side], axis=1).astype(np.float64)
    return _cells_mesh(unit + shift[rag.owner], rag), unit


def _cells_mesh(pts, rag):
    """The cells ``pts`` (ragged ``rag``) as they are, each with its own points (they may overlap: no two
    share an edge, so the engine refines each alone), counter-clockwise."""
    n = rag.n
    area = (
        np.add.reduceat(pts[:, 0] * pts[rag.next, 1] - pts[rag.next, 0] * pts[:, 1], rag.starts) if n else np.zeros(0)
    )
    conn = np.arange(len(pts))
    if np.any(area < 0):
        cw = np.flatnonzero(area < 0)
        sub, rows = rag.take(cw)
        rev = sub.starts[sub.owner] + sub.ends[sub.owner] - 1 - np.arange(sub.n_idx)
        conn = conn.copy()
        conn[rows] = rows[rev]
    return PolyMesh(pts, (conn, rag.offsets.copy()))


def _children(mesh, label, strategy, marked=None):
    """(child mesh, k, rho, largest child diameter) of every cell of ``mesh`` refined with one rule (the
    cells ``marked``, default all): ``k`` children, ``rho`` the largest child's diameter over the cell's.
    The engine's guard is off: this measures the rule itself."""

    res = refine(
        mesh,
        strategy,
        marked=marked,
        classifier=ConstantLabel(label),
        order="simultaneous",
        validate=False,
        result=True,
        guard=False,
    )
    child = res.mesh
    n = mesh.n_cells
    k = np.bincount(child.parent, minlength=n)
    dmax = np.zeros(n)
    np.maximum.at(dmax, child.parent, child.diameters)
    return child, k, dmax / mesh.diameters, dmax


def _outcomes(mesh, label, strategy):
    """(Q, k, rho, summed interpolation error of the children, child mesh) of every cell of ``mesh`` refined
    with one rule."""
    child, k, rho, dmax = _children(mesh, label, strategy)
    parent = child.parent
    n = mesh.n_cells
    m = quality.metrics(child)
    m["UF"] = child.diameters / dmax[parent]
    q = np.zeros(n)
    for key in quality.METRICS:
        v = m[key]
        worst = np.full(n, np.inf)
        np.minimum.at(worst, parent, v)
        mean = np.bincount(parent, weights=v, minlength=n) / k
        q += 0.5 * (worst + mean)
    q /= len(quality.METRICS)
    err = np.bincount(parent, weights=interpolation_error(child), minlength=n)
    # a kept (unrefined) cell is its own only child: not a refinement
    return q, k, rho, err, child


def _score(q, k, rho, eff, beta, gamma, rho_max):
    with np.errstate(divide="ignore", invalid="ignore"):
        s = q - beta * np.log2(k * rho**2) - gamma * eff
    return np.where((rho <= rho_max) & (k > 1), s, -np.inf)


def rank_cells(
    polygons,
    labels=(3, 4, 5, 6),
    *,
    beta=BETA,
    gamma=GAMMA,
    rho_max=RHO_MAX,
    strategies=STRATEGIES,
    lookahead=False,
    batch=20000,
):
    """Label each cell by the rule whose refinement scores best (module docstring).

    Parameters
    ----------
    polygons : PolyMesh, sequence of (k, 2) arrays or (xy, offsets)
        Simple polygons (either orientation).
    labels : sequence of int, default (3, 4, 5, 6)
        The label set.
    beta : float, default :data:`BETA`
    gamma : float, default :data:`GAMMA`
        Weight of the error-per-unknown term (0: the session-2 criterion, quality and count only).
    rho_max : float, default :data:`RHO_MAX`
    strategies : sequence of str, default ("cnn-rp", "cnn-mp")
    lookahead : bool, default False
        Add the mean best score of the children refined once more.
    batch : int
        Cells per engine call (memory).

    Returns
    -------
    Ranking
    """
    label_set = tuple(sorted(int(L) for L in labels))
    if len(label_set) < 2 or min(label_set) < 3:
        raise InputError(f"labels must be at least two integers >= 3, got {labels!r}")
    if not 0 < rho_max <= 1:
        raise InputError(f"rho_max must lie in (0, 1], got {rho_max}")
    if beta < 0:
        raise InputError(f"beta must be >= 0, got {beta}")
    if gamma < 0:
        raise InputError(f"gamma must be >= 0, got {gamma}")
    strategies = tuple(strategies)
    xy, rag = _polygons(polygons)
    n = rag.n
    nl, ns = len(label_set), len(strategies)
    Q = np.zeros((n, nl, ns))
    K = np.zeros((n, nl, ns), dtype=np.int64)
    R = np.zeros((n, nl, ns))
    EFF = np.zeros((n, nl, ns))
    LA = np.zeros((n, nl, ns))
    for b0 in range(0, n, batch):
        idx = np.arange(b0, min(n, b0 + batch))
        sub, rows = rag.take(idx)
        mesh, _ = _normalized_layout(xy[rows], sub)
        e_parent = interpolation_error(mesh)
        for a, L in enumerate(label_set):
            for b, s in enumerate(strategies):
                q, k, rho, e_children, child = _outcomes(mesh, L, s)
                Q[idx, a, b], K[idx, a, b], R[idx, a, b] = q, k, rho
                EFF[idx, a, b] = np.log2(k * e_children / e_parent)
                if lookahead:
                    inner = rank_cells(
                        child,
                        label_set,
                        beta=beta,
                        gamma=gamma,
                        rho_max=rho_max,
                        strategies=strategies,
                        lookahead=False,
                        batch=batch,
                    )
                    best = inner.rule_score.max(axis=(1, 2))
                    best = np.where(np.isfinite(best), best, -1.0)  # a child that cannot be refined costs a point
                    LA[idx, a, b] = np.bincount(child.parent, weights=best, minlength=len(idx)) / k
    rule = _score(Q, K, R, EFF, beta, gamma, rho_max) + LA
    with np.errstate(invalid="ignore"):
        score = rule.mean(axis=2)  # -inf if one strategy's rule is not a real refinement
    feasible = np.isfinite(score).any(axis=1)
    best = np.where(feasible, np.argmax(np.where(np.isfinite(score), score, -np.inf), axis=1), 0)
    return Ranking(
        labels=np.asarray(label_set)[best],
        label_set=label_set,
        strategies=strategies,
        score=score,
        rule_score=rule,
        quality=Q,
        n_children=K,
        rho=R,
        efficiency=EFF,
        feasible=feasible,
        params={
            "beta": float(beta),
            "gamma": float(gamma),
            "rho_max": float(rho_max),
            "strategies": list(strategies),
            "lookahead": bool(lookahead),
            "criterion": "Q - beta log2(k rho^2) - gamma log2(k E_children / "
            "E_parent), rho <= rho_max; Q = mean over UF CR APR MA ER NPD of (worst + mean)/2 over the children; "
            "E = VEM interpolation error of quadratics; label score = mean over strategies",
        },
    )


def real_refinement(polygons, labels, *, rho_max=RHO_MAX, strategies=STRATEGIES, batch=20000):
    """Whether each cell's rule is a real refinement of it, as given, under every strategy (the labeler's bound).

    Parameters
    ----------
    polygons : PolyMesh, sequence of (k, 2) arrays or (xy, offsets)
        A mesh's cells are refined as they sit in it (its points, its tolerances); other polygons as they
        are, each alone (they may overlap), in their own coordinates: never a rescaled copy, because a
        rule's children depend on the cell as the engine sees it.
    labels : array_like of shape (n,), int
        The label of each cell (its rule: ``L' = min(L, n)``).
    rho_max : float, default :data:`RHO_MAX`
    strategies : sequence of str, default :data:`STRATEGIES`
    batch : int
        Cells per engine call (memory).

    Returns
    -------
    ndarray of shape (n,), bool
        True where, with every strategy, the cell refined by its rule (simultaneous order, the engine's
        guard off) has more than one child and the largest child's diameter is at most ``rho_max`` times
        the cell's: the test of the engine's guard (docs/design.md#rule-guard). One engine call per strategy
        and distinct label, on the cells of that label only.
    """
    if isinstance(polygons, PolyMesh):
        mesh = polygons
    else:
        xy, rag = _polygons(polygons)
        mesh = _cells_mesh(xy, rag)
    labels = np.asarray(labels, dtype=np.int64).reshape(-1)
    if labels.shape != (mesh.n_cells,):
        raise InputError(f"labels must have one entry per polygon ({mesh.n_cells}), got shape {labels.shape}")
    ok = np.ones(mesh.n_cells, dtype=bool)
    for L in np.unique(labels):
        for b0 in range(0, int((labels == L).sum()), batch):
            cells = np.flatnonzero(labels == L)[b0 : b0 + batch]
            for s in strategies:
                _, k, rho, _ = _children(mesh, int(L), s, marked=cells)
                ok[cells] &= (k[cells] > 1) & (rho[cells] <= rho_max)
    return ok


def guarded_choice(proba, labels, polygons, *, rho_max=RHO_MAX, strategies=STRATEGIES):
    """The most probable rule of each cell that is a real refinement (docs/design.md#rule-guard).

    Parameters
    ----------
    proba : ndarray of shape (n, len(labels))
        Probabilities of the distinct rules of each cell (:func:`polyrefine.classify.base.merge_equivalent`:
        a label that repeats a smaller label's rule has probability 0 and is never tried).
    labels : sequence of int
    polygons : PolyMesh, sequence of (k, 2) arrays or (xy, offsets)
        The cells, in the order of ``proba``'s rows.
    rho_max, strategies
        The bound of :func:`real_refinement` (the labeler's).

    Returns
    -------
    ndarray of shape (n,), int64
        Each cell's label: its rules tried from the most probable down (ties to the smaller label), the first
        that :func:`real_refinement` accepts; the most probable rule where none is.
    """
    p = np.asarray(proba, dtype=np.float64)
    L = np.asarray(labels, dtype=np.int64)
    xy, rag = _polygons(polygons)
    if p.shape != (rag.n, len(L)):
        raise InputError(f"proba must have shape ({rag.n}, {len(L)}), got {p.shape}")
    order = np.argsort(-p, axis=1, kind="stable")
    out = L[order[:, 0]]
    pending = np.arange(rag.n)
    for r in range(len(L)):
        cand = order[pending, r]
        live = p[pending, cand] > 0
        pending, cand = pending[live], cand[live]
        if not len(pending):
            break
        sub, rows = rag.take(pending)
        ok = real_refinement((xy[rows], sub.offsets), L[cand], rho_max=rho_max, strategies=strategies)
        out[pending[ok]] = L[cand[ok]]
        pending = pending[~ok]
    return out


class RankedClassifier:
    """The labeler itself as a classifier (``predict(polygons)``): the oracle that ``cnn4-ranked`` learns."""

    def __init__(self, labels=(3, 4, 5, 6), **kwargs):
        self.labels = tuple(sorted(int(L) for L in labels))
        self.kwargs = kwargs

    def __repr__(self):
        return f"RankedClassifier(labels={self.labels}, {self.kwargs})"

    def predict(self, polygons):
        return rank_cells(polygons, self.labels, **self.kwargs).labels


# ---------------------------------------------------------------------------------------------------------------
# dataset of real cells


#: Parameters of :func:`real_cells` (stored in the model metadata).
DATASET_DEFAULTS = dict(
    seeds=(101, 102, 103, 104, 105, 106),
    triangles=(3, 5, 8),
    voronoi=(12, 40, 120),
    smoothed_voronoi=(12, 40),
    nonconvex=(3, 5),
    quads=(4, 8),
    quad_noise=(0.15, 0.3),
    skew=(0.0, 0.4, 0.8, 1.5, 2.5),
    aspects=(1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0),
    # sheared and stretched grids: thin parallelograms with corners of 9.5-27 degrees and sides from 1:12 to
    # 1.8:1, which the network labelled 3 before they were in the data (docs/design.md#corners-first)
    sheared_aspects=(0.5, 1.0, 2.0, 4.0),
    sheared_skews=(2.0, 3.5, 6.0),
    # thin parallelograms as a source of their own (opt-in): corner angles (degrees) x ratios of the long side
    # to the short one, the long side slanted or not, e.g. (8, 10, 12.5, 15, 20) x (1, 2, 4, 6)
    thin_angles=(),
    thin_ratios=(1.0, 2.0, 4.0, 6.0),
    # sources whose grids also enter turned by a random angle (their own source, name + "_turned"): the grids'
    # sides are otherwise on the axes, and a 64-pixel image of a thin cell changes with its direction more
    # than the eight symmetries of the square cover (opt-in, e.g. ("quads", "skewed_quads", "sheared_quads",
    # "rectangles", "thin_parallelograms"))
    turned=(),
    distorted=(),  # opt-in, e.g. (4, 8, 16) with distortion (0.08, 0.12, 0.15): measured worse (docs/design.md#error-per-unknown)
    distortion=(0.08, 0.12, 0.15),
    large_voronoi=(2000, 2000, 2000),
    large_lloyd=(300,),
    levels=2,
    refiners=("mp", "cnn-mp", "cnn-rp"),
    refine_classifier="corner",
    max_per_source=2000,
    min_margin=0.0,
)


def _quad_grid(n, noise, skew, rng, aspect=1.0):
    """An n x n grid of quadrilaterals on [0, aspect] x [0, 1]: interior nodes moved by up to ``noise`` of
    the spacing, then sheared by x += skew * y (FVCA-like skewed quadrilaterals)."""
    t = np.linspace(0.0, 1.0, n + 1)
    X, Y = np.meshgrid(t, t, indexing="xy")
    inner = (X > 0) & (X < 1) & (Y > 0) & (Y < 1)
    h = 1.0 / n
    X = X + inner * rng.uniform(-noise, noise, X.shape) * h
    Y = Y + inner * rng.uniform(-noise, noise, Y.shape) * h
    X = X * aspect + skew * Y
    pts = np.stack([X.ravel(), Y.ravel()], axis=1)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="xy")
    a = (j * (n + 1) + i).ravel()
    cells = np.stack([a, a + 1, a + n + 2, a + n + 1], axis=1)
    return PolyMesh(pts, cells)


def _distorted_grid(n, amplitude, rng):
    """An n x n quadrilateral grid of the unit square under the smooth map x + a s, y + a s with
    s = sin(2 pi (x + p)) sin(2 pi (y + q)) (random phases p, q; the classic distorted-quadrilateral test
    mesh of the VEM and finite-volume literature): cells with one angle of 150-175 degrees, which a 64-pixel
    image hardly tells from a triangle. None if the map folds a cell."""
    t = np.linspace(0.0, 1.0, n + 1)
    X, Y = np.meshgrid(t, t, indexing="xy")
    ph = rng.uniform(0.0, 1.0, 2)
    s = np.sin(2 * np.pi * (X + ph[0])) * np.sin(2 * np.pi * (Y + ph[1]))
    pts = np.stack([(X + amplitude * s).ravel(), (Y + amplitude * s).ravel()], axis=1)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="xy")
    a = (j * (n + 1) + i).ravel()
    mesh = PolyMesh(pts, np.stack([a, a + 1, a + n + 2, a + n + 1], axis=1))
    return mesh if mesh.is_valid() else None


def _rectangles(aspect, nx=3, ny=3):
    """A grid of ``aspect : 1`` rectangles (both orientations come from the augmentation and the dedupe)."""
    x = np.linspace(0.0, nx * aspect, nx + 1)
    y = np.linspace(0.0, ny, ny + 1)
    X, Y = np.meshgrid(x, y, indexing="xy")
    pts = np.stack([X.ravel(), Y.ravel()], axis=1)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    a = (j * (nx + 1) + i).ravel()
    return PolyMesh(pts, np.stack([a, a + 1, a + nx + 2, a + nx + 1], axis=1))


def _base_meshes(p, rng):

    out = []
    for n in p["triangles"]:
        out.append(("triangles", meshes.triangles(n)))
    for n in p["nonconvex"]:
        out.append(("nonconvex", meshes.nonconvex(n)))
    for a in p["aspects"]:
        out.append(("rectangles", _rectangles(a)))
    for _s in p["seeds"]:
        for n in p["voronoi"]:
            out.append(("voronoi", meshes.voronoi(n, rng=int(rng.integers(2**31)))))
        for n in p["smoothed_voronoi"]:
            out.append(("smoothed_voronoi", meshes.smoothed_voronoi(n, rng=int(rng.integers(2**31)))))
    # large meshes, their own cells only (no refinement): most of the cells that labels 5 and 6 serve best
    for j, n in enumerate(p["large_voronoi"]):
        out.append((f"large_voronoi{j}", meshes.voronoi(n, rng=int(rng.integers(2**31)))))
    for j, n in enumerate(p["large_lloyd"]):
        out.append((f"large_lloyd{j}", meshes.smoothed_voronoi(n, rng=int(rng.integers(2**31)), iterations=30)))
    for _s in p["seeds"]:
        for n in p["quads"]:
            for noise in p["quad_noise"]:
                for sk in p["skew"]:
                    # strongly sheared grids (angles of 145-160 degrees, like FVCA5 mesh4) are a source of their own
                    out.append(("quads" if sk < 1.5 else "skewed_quads", _quad_grid(n, noise, sk, rng)))
                for a in p["sheared_aspects"]:
                    for sk in p["sheared_skews"]:
                        out.append(("sheared_quads", _quad_grid(n, noise, sk, rng, aspect=a)))
        for theta in p["thin_angles"]:
            t = np.radians(theta)
            for r in p["thin_ratios"]:
                # _quad_grid's cells: bottom side aspect / n, slanted side 1 / (n sin t), corner t
                for aspect in (1.0 / (r * np.sin(t)), r / np.sin(t)) if r != 1.0 else (1.0 / np.sin(t),):
                    out.append(("thin_parallelograms", _quad_grid(6, 0.1, 1.0 / np.tan(t), rng, aspect=aspect)))
        for n in p["distorted"]:
            for a in p["distortion"]:
                m = _distorted_grid(n, a, rng)
                if m is not None:
                    out.append(("distorted_quads", m))
    turned = set(p["turned"])
    for name, mesh in [o for o in out if o[0] in turned]:
        # the labeler is similarity-invariant (its labels of a turned cell are those of the cell)
        t = rng.uniform(0.0, 0.5 * np.pi)
        c, s = np.cos(t), np.sin(t)
        out.append(
            (name + "_turned", PolyMesh(mesh.points @ np.array([[c, s], [-s, c]]), (mesh.connectivity, mesh.offsets)))
        )
    return out


def real_cells(params=None, rng=0):
    """Cells of the project's meshes and of their refinements (with their hanging nodes).

    Parameters
    ----------
    params : dict, optional
        Overrides of :data:`DATASET_DEFAULTS`.
    rng : int or Generator

    Returns
    -------
    xy : ndarray (n_idx, 2)
    offsets : ndarray (n + 1,)
    source : ndarray (n,) of str
        Generator name of each cell, suffixed with the refinement (``voronoi/cnn-rp2``).
    """
    p = dict(DATASET_DEFAULTS)
    if params:
        unknown = set(params) - set(p)
        if unknown:
            raise InputError(f"unknown dataset parameters {sorted(unknown)}; valid: {sorted(p)}")
        p.update(params)
    rng = np.random.default_rng(rng)

    polys, source = [], []

    def add(mesh, name):
        xy, rag = _polygons(mesh)
        polys.append((xy, rag.sizes))
        source.extend([name] * rag.n)

    for name, mesh in _base_meshes(p, rng):
        add(mesh, name)
        if name.startswith("large_"):
            continue
        for strat in p["refiners"]:
            m = mesh
            for level in range(1, p["levels"] + 1):
                m = refine(m, strat, classifier=p["refine_classifier"] if strat != "mp" else None)
                add(m, f"{name}/{strat}{level}")
    xy = np.concatenate([a for a, _ in polys])
    sizes = np.concatenate([s for _, s in polys])
    return xy, Ragged.from_sizes(sizes).offsets, np.asarray(source)


def _canonical_keys(images):
    """A key per image that is the same for the eight images of its D4 orbit (rotations by 90 deg, mirrors)."""
    n = len(images)
    flat = []
    for t in range(8):
        im = images if t < 4 else images.transpose(0, 2, 1)
        im = np.rot90(im, t % 4, axes=(1, 2))
        flat.append(np.packbits(im.reshape(n, -1), axis=1))
    stack = np.stack(flat, axis=1)  # (n, 8, bytes)
    # lexicographically smallest of the eight packed images
    best = stack[:, 0]
    for t in range(1, 8):
        cand = stack[:, t]
        diff = cand != best
        first = np.argmax(diff, axis=1)
        smaller = diff.any(axis=1) & (cand[np.arange(n), first] < best[np.arange(n), first])
        best = np.where(smaller[:, None], cand, best)
    return best


def dataset(
    labels=(3, 4, 5, 6), per_class=3000, params=None, rng=0, size=64, rank_kwargs=None, balance="drop", symmetric=False
):
    """The outcome-ranked dataset: real cells, labelled by :func:`rank_cells`, deduplicated, balanced.

    Duplicates are cells with the same image up to the eight symmetries of the square (the images the
    classifier would see, :func:`polyrefine.raster.rasterize`); one cell of each is kept, then at most
    ``max_per_source`` cells of each source (mesh family, refinement, level). With ``balance="drop"``
    each label then keeps ``min(per_class, count of the rarest label)`` cells drawn at random (seeded);
    with ``balance="repeat"`` each label keeps at most ``per_class`` cells and the rarer labels are
    balanced later by repeating their training cells (:func:`polyrefine.train.train` does).
    ``symmetric``: the images of the dedupe are :func:`polyrefine.raster.rasterize`'s with ``symmetric=True``
    (those a model trained with them sees). A cell whose best label beats every other rule by less than ``params["min_margin"]`` (:attr:`Ranking.margin`,
    default 0: keep all) is left out: near-ties are labels the network cannot learn and that matter little.

    Returns
    -------
    data : polyrefine.shapes.Dataset
    info : dict
        Counts before and after each step, per source and per label, the parameters.
    """

    rng = np.random.default_rng(rng)
    xy, offsets, source = real_cells(params, rng)
    rag = Ragged(offsets, check=False)
    n_raw = rag.n
    p = dict(DATASET_DEFAULTS)
    p.update(params or {})
    # at most max_per_source unique cells of each source (mesh family + refinement + level), drawn at random:
    # the fine refinements of the quadrilateral grids would otherwise be most of the data. A first random
    # draw of 3 x max_per_source raw cells per source bounds the memory of the images.
    cap = int(p["max_per_source"])

    def per_source(cells, limit):
        src_u, src_inv = np.unique(source[cells], return_inverse=True)
        picked = []
        for g in range(len(src_u)):  # one draw per source (tens), not per cell
            members = cells[src_inv == g]
            picked.append(rng.choice(members, size=limit, replace=False) if len(members) > limit else members)
        return np.sort(np.concatenate(picked)) if picked else cells

    pre = per_source(np.arange(n_raw), 3 * cap)
    sub0, rows0 = rag.take(pre)
    images = raster.rasterize((xy[rows0], sub0.offsets), size=size, symmetric=symmetric)
    keys = _canonical_keys(images)
    del images
    _, first = np.unique(keys, axis=0, return_index=True)
    unique = pre[np.sort(first)]
    n_unique = len(unique)
    keep = per_source(unique, cap)
    sub, rows = rag.take(keep)
    xy, rag, source = xy[rows], sub, source[keep]
    ranking = rank_cells((xy, rag), labels, **(rank_kwargs or {}))
    margin = ranking.margin
    ok = ranking.feasible & (margin >= float(p["min_margin"]))
    lab = ranking.labels
    counts = {int(L): int(np.sum(ok & (lab == L))) for L in ranking.label_set}
    take = min(per_class, min(counts.values())) if balance == "drop" else int(per_class)
    chosen = []
    for L in ranking.label_set:
        idx = np.flatnonzero(ok & (lab == L))
        chosen.append(rng.choice(idx, size=take, replace=False) if len(idx) > take else idx)
    chosen = np.sort(np.concatenate(chosen))
    sub2, rows2 = rag.take(chosen)
    info = {
        "generator": "polyrefine.labeling.dataset",
        "params": {k: list(v) if isinstance(v, tuple) else v for k, v in p.items()},
        "labeler": ranking.params,
        "n_cells_raw": int(n_raw),
        "n_drawn": int(len(pre)),
        "n_unique": int(n_unique),
        "n_ranked": int(len(keep)),
        "n_infeasible": int(np.sum(~ranking.feasible)),
        "n_ambiguous": int(np.sum(ranking.feasible & ~ok)),
        "label_counts_unique": counts,
        "per_class": int(take),
        "balance": balance,
        "label_counts": {int(L): int(np.sum(lab[chosen] == L)) for L in ranking.label_set},
        "per_class_requested": int(per_class),
        "sources": {s: int(c) for s, c in zip(*np.unique(source[chosen], return_counts=True))},
    }
    return Dataset(xy[rows2], sub2.offsets.copy(), lab[chosen].astype(np.int64), ranking.candidates[chosen]), info
