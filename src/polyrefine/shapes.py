"""Synthetic dataset of perturbed regular polygons (paper section 4, docs/design.md#dataset).

A sample of class ``L`` starts from the regular ``L``-gon and goes through,
in this order:

1. a random rotation (uniform angle), and each corner slid along the
   circumcircle by up to ``angle_jitter`` of the angular spacing;
2. Gaussian noise on each of its ``L`` corners, standard deviation
   ``noise`` times the side length;
3. a mild anisotropic stretch: factor drawn log-uniformly in
   ``[1, max_aspect]`` along a uniformly random direction;
4. a random isotropic scale (log-uniform in ``scale_range``) and translation
   (uniform in ``[-translate, translate]^2``);
5. rejection (and redraw) of every sample that is self-intersecting,
   clockwise, has a corner flatter than ``min_turn`` degrees of turning, or
   an edge shorter than ``min_edge`` times its longest;
6. ``0..max_extra`` extra vertices, each inserted at a uniform position
   (``margin`` away from the ends) of a uniformly chosen edge, exactly on
   that edge: these are the "hanging nodes" of a mesh;
7. a random cyclic shift of the vertex list (the first vertex need not be a
   corner).

Why these defaults. Real mesh cells are what the classifier meets: triangles
and quadrilaterals carrying hanging nodes left by refined neighbours,
Voronoi and Lloyd cells, and children of earlier refinements (kites, trapezoids,
long quadrilaterals). Aligned vertices are exact in step 6 because that is
what a conforming mesh produces; the rasterizer then sees the same picture
with or without them, so hanging-node invariance is learnt from the image,
not from the vertex count. Corner noise alone (``noise``) only makes
near-regular shapes; the children of mid-point refinement of a Voronoi cell
are kites with angles near 60, 90, 120, 90 degrees, which are cyclic
quadrilaterals with arcs 120, 60, 60, 120 degrees, i.e. a square whose
corners slid by a third of their spacing. ``angle_jitter = 0.35`` covers
them (a first model trained with noise only called triangles 34% of the
mid-point children of Voronoi cells whose four corners all turn by 60 degrees
or more; with the jitter 24%). ``min_edge = 0.2`` and ``min_turn = 15`` keep
every corner of a sample visible as a corner, so the label stays the number
of corners one sees; ``noise = 0.08`` adds irregularity that is not cyclic.
``max_aspect = 1.8`` covers the stretch between an equilateral and a right
isosceles triangle (sqrt(3) = 1.73), i.e. the cells of a structured triangle
mesh, and the rectangles and rhombi of anisotropic quadrilateral meshes.
Rotation and scale are drawn over the full range because the rasterizer
normalizes scale but not rotation.

All randomness comes from one ``numpy.random.Generator`` (``rng``), so a
seed reproduces the dataset exactly.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from . import geometry
from .errors import InputError
from .ragged import Ragged, offsets_from_sizes

__all__ = ["ShapeParams", "Dataset", "generate", "perturbed_polygons", "regular_polygon", "split_indices"]


@dataclass(frozen=True)
class ShapeParams:
    """Parameters of the perturbations (see the module docstring for the order).

    Attributes
    ----------
    noise : float
        Standard deviation of the Gaussian corner noise, relative to the side
        length of the regular polygon (the paper's "noise to the vertices").
    angle_jitter : float
        Each corner slides along the circumcircle by ``u * 2 pi / L`` with
        ``u`` uniform in ``[-angle_jitter, angle_jitter]``: cyclic polygons
        with uneven sides, such as the kites and trapezoids of refined
        meshes. 0 disables it.
    min_edge : float
        Samples whose shortest corner-to-corner edge is below ``min_edge``
        times the longest are redrawn (two corners that close look like one).
    max_aspect : float
        Largest anisotropic stretch factor (>= 1); 1 disables anisotropy.
    max_extra : int
        Largest number of aligned vertices inserted (uniform in 0..max_extra).
    margin : float
        Inserted vertices lie at edge parameter ``t`` in ``[margin, 1 - margin]``.
    scale_range : tuple of float
        Range of the log-uniform isotropic scale factor.
    translate : float
        Half-width of the uniform translation.
    min_turn : float
        Smallest turning angle (degrees) allowed at a corner after the
        perturbation; samples with a flatter corner are redrawn, since they
        no longer look like their class (e.g. a pentagon with a 179 degree
        corner is a square).
    """

    noise: float = 0.08
    angle_jitter: float = 0.35
    min_edge: float = 0.2
    max_aspect: float = 1.8
    max_extra: int = 4
    margin: float = 0.1
    scale_range: tuple = (1e-2, 1e2)
    translate: float = 10.0
    min_turn: float = 15.0

    def __post_init__(self):
        if not (self.noise >= 0):
            raise InputError(f"noise must be >= 0, got {self.noise}")
        if not (0 <= self.angle_jitter < 0.5):
            raise InputError(f"angle_jitter must lie in [0, 0.5), got {self.angle_jitter}")
        if not (0 <= self.min_edge < 1):
            raise InputError(f"min_edge must lie in [0, 1), got {self.min_edge}")
        if not (self.max_aspect >= 1):
            raise InputError(f"max_aspect must be >= 1, got {self.max_aspect}")
        if int(self.max_extra) != self.max_extra or self.max_extra < 0:
            raise InputError(f"max_extra must be a non-negative integer, got {self.max_extra}")
        if not (0 <= self.margin < 0.5):
            raise InputError(f"margin must lie in [0, 0.5), got {self.margin}")
        lo, hi = self.scale_range
        if not (0 < lo <= hi):
            raise InputError(f"scale_range must satisfy 0 < low <= high, got {self.scale_range}")
        if not (self.translate >= 0):
            raise InputError(f"translate must be >= 0, got {self.translate}")
        if not (0 <= self.min_turn < 60):
            raise InputError(f"min_turn must lie in [0, 60) degrees, got {self.min_turn}")

    def to_dict(self):
        """JSON-friendly dict of the parameters."""
        d = dataclasses.asdict(self)
        d["scale_range"] = list(d["scale_range"])
        return d


@dataclass
class Dataset:
    """Polygons in ragged form with their labels.

    Attributes
    ----------
    xy : ndarray of shape (n_idx, 2)
        All vertices, polygon after polygon (counter-clockwise).
    offsets : ndarray of shape (n + 1,)
        Polygon ``i`` owns ``xy[offsets[i]:offsets[i + 1]]``.
    labels : ndarray of shape (n,), int64
        The class of each polygon: the number of sides of its regular polygon.
    scores : ndarray of shape (n, n_labels), optional
        Score of every label of the label set per polygon (outcome-ranked data,
        :func:`polyrefine.labeling.dataset`; ``-inf``: not a candidate); None for
        the synthetic data.
    """

    xy: np.ndarray
    offsets: np.ndarray
    labels: np.ndarray
    scores: np.ndarray | None = None

    def __len__(self):
        return len(self.labels)

    def polygons(self):
        """List of ``(k_i, 2)`` arrays."""
        return np.split(self.xy, self.offsets[1:-1])

    def ragged(self):
        """The tuple ``(xy, offsets)`` accepted by :func:`polyrefine.raster.rasterize`."""
        return self.xy, self.offsets

    def subset(self, index):
        """The samples ``index`` (an integer array), in that order."""
        index = np.asarray(index, dtype=np.int64)
        sub, rows = Ragged(self.offsets, check=False).take(index)
        return Dataset(
            self.xy[rows],
            sub.offsets.copy(),
            self.labels[index].copy(),
            None if self.scores is None else self.scores[index].copy(),
        )


def regular_polygon(n, angle=0.0):
    """Regular ``n``-gon of circumradius 1 centred at 0, counter-clockwise, shape (n, 2)."""
    t = angle + 2 * np.pi * np.arange(n) / n
    return np.c_[np.cos(t), np.sin(t)]


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _is_simple(polys):
    """:func:`polyrefine.geometry.is_simple` of a same-size batch ``(m, k, 2)``."""
    m, k = polys.shape[:2]
    return geometry.is_simple(polys.reshape(-1, 2), np.arange(m + 1, dtype=np.int64) * k)


def _turning(polys):
    """Turning angle (radians, signed, > 0 for a left turn) at each vertex, shape (m, k)."""
    e_in = polys - np.roll(polys, 1, axis=1)
    e_out = np.roll(polys, -1, axis=1) - polys
    return np.arctan2(_cross(e_in, e_out), np.sum(e_in * e_out, axis=-1))


def _corners(L, m, params, rng):
    """m perturbed, stretched, scaled and moved L-gons that pass the checks, shape (m, L, 2)."""
    out = np.empty((m, L, 2))
    todo = np.arange(m)
    side = 2 * np.sin(np.pi / L)
    min_turn = np.deg2rad(params.min_turn)
    for _ in range(1000):
        n = len(todo)
        phi = rng.uniform(0, 2 * np.pi, n)
        u = rng.uniform(-params.angle_jitter, params.angle_jitter, (n, L)) if params.angle_jitter else 0.0
        t = phi[:, None] + 2 * np.pi * (np.arange(L) + u) / L
        p = np.stack([np.cos(t), np.sin(t)], axis=-1)
        p += rng.normal(0.0, params.noise * side, p.shape)
        alpha = rng.uniform(0, np.pi, n)
        stretch = np.exp(rng.uniform(0, np.log(params.max_aspect), n))
        u = np.stack([np.cos(alpha), np.sin(alpha)], axis=-1)[:, None, :]
        along = np.sum(p * u, axis=-1, keepdims=True)
        p += (stretch[:, None, None] - 1) * along * u
        lo, hi = np.log(params.scale_range)
        p *= np.exp(rng.uniform(lo, hi, n))[:, None, None]
        p += rng.uniform(-params.translate, params.translate, (n, 1, 2))
        turn = _turning(p)
        edges = np.linalg.norm(np.roll(p, -1, axis=1) - p, axis=-1)
        good = _is_simple(p) & np.all(turn > min_turn, axis=1) & (np.abs(turn.sum(axis=1) - 2 * np.pi) < 1e-6)
        good &= edges.min(axis=1) >= params.min_edge * edges.max(axis=1)
        out[todo[good]] = p[good]
        todo = todo[~good]
        if len(todo) == 0:
            return out
    raise InputError(f"could not draw valid {L}-gons with {params}: the perturbations are too strong")


def _insert_aligned(p, e, params, rng):
    """Insert e aligned vertices into each polygon of p (m, L, 2) -> (m, L + e, 2)."""
    m, L = p.shape[:2]
    if e == 0:
        return p
    edge = rng.integers(0, L, (m, e))
    t = rng.uniform(params.margin, 1 - params.margin, (m, e))
    s = np.concatenate([np.broadcast_to(np.arange(L, dtype=np.float64), (m, L)), edge + t], axis=1)
    s.sort(axis=1)
    i = np.floor(s).astype(np.int64)
    f = (s - i)[..., None]
    rows = np.arange(m)[:, None]
    a = p[rows, i]
    b = p[rows, (i + 1) % L]
    return a + f * (b - a)


def perturbed_polygons(L, n, params=None, rng=None):
    """``n`` perturbed samples of the class ``L`` (see the module docstring).

    Parameters
    ----------
    L : int
        Number of sides of the regular polygon, >= 3.
    n : int
        Number of samples.
    params : ShapeParams, optional
        Perturbation parameters (defaults: ``ShapeParams()``).
    rng : None, int or numpy.random.Generator

    Returns
    -------
    xy : ndarray of shape (n_idx, 2)
    offsets : ndarray of shape (n + 1,)
    """
    params = ShapeParams() if params is None else params
    rng = np.random.default_rng(rng)
    L, n = int(L), int(n)
    if L < 3:
        raise InputError(f"class label must be >= 3 (number of sides), got {L}")
    if n < 0:
        raise InputError(f"number of samples must be >= 0, got {n}")
    p = _corners(L, n, params, rng)
    extra = rng.integers(0, params.max_extra + 1, n)
    offsets = offsets_from_sizes(L + extra)
    xy = np.empty((offsets[-1], 2))
    for e in range(params.max_extra + 1):  # loop over the few distinct vertex counts only
        idx = np.flatnonzero(extra == e)
        if len(idx) == 0:
            continue
        q = _insert_aligned(p[idx], e, params, rng)
        k = L + e
        shift = rng.integers(0, k, len(idx))
        q = q[np.arange(len(idx))[:, None], (np.arange(k) + shift[:, None]) % k]
        rows = offsets[idx][:, None] + np.arange(k)
        xy[rows.ravel()] = q.reshape(-1, 2)
    return xy, offsets


def generate(labels=(3, 4, 5, 6), per_class=20000, params=None, rng=None):
    """The labelled dataset: ``per_class`` samples of each class, class after class.

    Parameters
    ----------
    labels : sequence of int, default (3, 4, 5, 6)
        The classes (numbers of sides). The paper uses 3..6 and 3..8.
    per_class : int, default 20000
        Samples per class (the paper's size).
    params : ShapeParams, optional
    rng : None, int or numpy.random.Generator

    Returns
    -------
    Dataset

    Examples
    --------
    >>> from polyrefine import shapes
    >>> ds = shapes.generate(labels=(3, 4), per_class=5, rng=0)
    >>> len(ds), sorted(set(ds.labels.tolist()))
    (10, [3, 4])
    """
    labels = [int(L) for L in labels]
    if len(labels) == 0 or len(set(labels)) != len(labels):
        raise InputError(f"labels must be distinct and non-empty, got {labels}")
    rng = np.random.default_rng(rng)
    parts = [perturbed_polygons(L, per_class, params, rng) for L in labels]
    xy = np.concatenate([p[0] for p in parts]) if parts else np.zeros((0, 2))
    offsets = offsets_from_sizes(np.concatenate([np.diff(p[1]) for p in parts]))
    y = np.repeat(np.array(labels, dtype=np.int64), per_class)
    return Dataset(xy, offsets, y)


def split_indices(labels, fractions=(0.6, 0.2, 0.2), rng=None):
    """Stratified random split of sample indices.

    Parameters
    ----------
    labels : ndarray of shape (n,)
    fractions : tuple of 3 floats summing to 1
    rng : None, int or numpy.random.Generator

    Returns
    -------
    tuple of 3 ndarray of int64
        Training, validation and test indices (each class split in the given
        fractions, then shuffled).
    """
    fractions = np.asarray(fractions, dtype=np.float64)
    if fractions.shape != (3,) or np.any(fractions < 0) or abs(fractions.sum() - 1) > 1e-9:
        raise InputError(f"fractions must be three non-negative numbers summing to 1, got {fractions.tolist()}")
    rng = np.random.default_rng(rng)
    labels = np.asarray(labels)
    parts = [[], [], []]
    for L in np.unique(labels):
        idx = rng.permutation(np.flatnonzero(labels == L))
        n1 = int(round(fractions[0] * len(idx)))
        n2 = n1 + int(round(fractions[1] * len(idx)))
        for part, chunk in zip(parts, (idx[:n1], idx[n1:n2], idx[n2:]), strict=True):
            part.append(chunk)
    return tuple(rng.permutation(np.concatenate(p)).astype(np.int64) for p in parts)
