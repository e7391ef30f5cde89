"""The ragged-array vocabulary shared by the whole library (docs/design.md#ragged).

Polygons, cells, refinement chains and batches of children are all *ragged*:
the entries of every segment concatenated into one flat array, and
``offsets`` of shape ``(n + 1,)`` such that segment ``i`` owns the entries
``offsets[i]:offsets[i + 1]`` (the layout of VTK, shapely's
``from_ragged_array`` and ``scipy.sparse`` CSR). :class:`Ragged` is that
``offsets`` array with the derived index arrays every module needs (sizes,
owner of each entry, cyclic next / previous entry, batches by size), computed
once and cached; :func:`polygons` is the one coercer that turns user polygons
into ``(xy, Ragged)``.

Examples
--------
>>> r = Ragged.from_sizes([3, 4])
>>> r.offsets.tolist(), r.owner.tolist()
([0, 3, 7], [0, 0, 0, 1, 1, 1, 1])
>>> r.next.tolist()
[1, 2, 0, 4, 5, 6, 3]
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike

from .errors import InputError

__all__ = ["Ragged", "polygons", "offsets_from_sizes", "readonly"]


def readonly(a: np.ndarray) -> np.ndarray:
    """Mark an ndarray read-only in place and return it."""
    a.flags.writeable = False
    return a


def offsets_from_sizes(sizes: ArrayLike) -> np.ndarray:
    """``offsets`` of shape ``(n + 1,)`` int64 from segment sizes ``(n,)``."""
    sizes = np.asarray(sizes, dtype=np.int64).reshape(-1)
    offsets = np.zeros(len(sizes) + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    return offsets


class Ragged:
    """Segment boundaries of a ragged array and the index arrays derived from them.

    Parameters
    ----------
    offsets : array_like of int, shape (n + 1,)
        Non-decreasing, starting at 0. Copied and marked read-only.

    Attributes
    ----------
    offsets : ndarray (n + 1,) int64, read-only
    n : int, number of segments
    n_idx : int, number of entries (``offsets[-1]``)
    """

    __slots__ = ("offsets", "__dict__")

    def __init__(self, offsets: ArrayLike, *, check: bool = True) -> None:
        off = np.array(offsets, dtype=np.int64).reshape(-1)
        if check:
            if len(off) == 0 or off[0] != 0:
                raise InputError("offsets must start at 0")
            if np.any(np.diff(off) < 0):
                raise InputError("offsets must be non-decreasing")
        self.offsets = readonly(off)

    @classmethod
    def from_sizes(cls, sizes: ArrayLike) -> Ragged:
        """Segments of the given sizes, in order."""
        sizes = np.asarray(sizes, dtype=np.int64)
        if np.any(sizes < 0):
            raise InputError("segment sizes must be non-negative")
        return cls(offsets_from_sizes(sizes), check=False)

    @classmethod
    def from_owner(cls, owner: ArrayLike, n: int | None = None) -> Ragged:
        """Segments from the (sorted, non-decreasing) segment index of each entry."""
        owner = np.asarray(owner, dtype=np.int64)
        n = (int(owner[-1]) + 1 if len(owner) else 0) if n is None else int(n)
        return cls.from_sizes(np.bincount(owner, minlength=n))

    def __len__(self) -> int:
        return self.n

    def __repr__(self) -> str:
        return f"Ragged(n={self.n}, n_idx={self.n_idx})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Ragged) and np.array_equal(self.offsets, other.offsets)

    __hash__ = None

    @property
    def n(self) -> int:
        return len(self.offsets) - 1

    @property
    def n_idx(self) -> int:
        return int(self.offsets[-1])

    @property
    def starts(self) -> np.ndarray:
        """First entry of each segment, ``(n,)``."""
        return self.offsets[:-1]

    @property
    def ends(self) -> np.ndarray:
        """One past the last entry of each segment, ``(n,)``."""
        return self.offsets[1:]

    @cached_property
    def sizes(self) -> np.ndarray:
        """Number of entries of each segment, ``(n,)`` int64."""
        return readonly(np.diff(self.offsets))

    @cached_property
    def owner(self) -> np.ndarray:
        """Segment owning each entry, ``(n_idx,)`` int64."""
        return readonly(np.repeat(np.arange(self.n, dtype=np.int64), self.sizes))

    @cached_property
    def local(self) -> np.ndarray:
        """Position of each entry inside its segment, ``(n_idx,)`` int64."""
        return readonly(np.arange(self.n_idx, dtype=np.int64) - self.offsets[self.owner])

    @cached_property
    def next(self) -> np.ndarray:
        """Cyclic successor of each entry inside its segment, ``(n_idx,)`` int64."""
        nxt = np.arange(1, self.n_idx + 1, dtype=np.int64)
        ne = self.sizes > 0
        nxt[self.ends[ne] - 1] = self.starts[ne]
        return readonly(nxt)

    @cached_property
    def prev(self) -> np.ndarray:
        """Cyclic predecessor of each entry inside its segment, ``(n_idx,)`` int64."""
        prv = np.arange(-1, self.n_idx - 1, dtype=np.int64)
        ne = self.sizes > 0
        prv[self.starts[ne]] = self.ends[ne] - 1
        return readonly(prv)

    def sum(self, values: ArrayLike) -> np.ndarray:
        """Sum of ``values`` (ragged along the first axis) per segment; empty segments give 0."""
        values = np.asarray(values)
        out = np.zeros((self.n,) + values.shape[1:], dtype=np.result_type(values.dtype, np.float64))
        ne = self.sizes > 0
        if values.shape[0]:
            out[ne] = np.add.reduceat(values, self.starts[ne], axis=0)
        return out

    def reduce(self, ufunc: np.ufunc, values: ArrayLike, empty: float) -> np.ndarray:
        """``ufunc.reduceat`` per segment (e.g. ``np.maximum``); empty segments get ``empty``."""
        values = np.asarray(values)
        out = np.full((self.n,) + values.shape[1:], empty, dtype=np.result_type(values.dtype, np.asarray(empty).dtype))
        ne = self.sizes > 0
        if values.shape[0]:
            out[ne] = ufunc.reduceat(values, self.starts[ne], axis=0)
        return out

    def take(self, segments: ArrayLike) -> tuple[Ragged, np.ndarray]:
        """Select segments (in the given order).

        Returns
        -------
        Ragged
            The selected segments' layout.
        index : ndarray (new n_idx,) int64
            Position in the flat array of each entry of the selection, so that
            ``values[index]`` is the selection's flat array.
        """
        segments = np.asarray(segments, dtype=np.int64).reshape(-1)
        sizes = self.sizes[segments]
        sub = Ragged.from_sizes(sizes)
        index = np.repeat(self.starts[segments] - sub.starts, sizes) + np.arange(sub.n_idx, dtype=np.int64)
        return sub, index

    def by_size(self) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """Yield ``(k, segments, index)`` per distinct size ``k``, in increasing ``k``.

        ``index`` is the ``(m, k)`` matrix of flat positions of the ``m``
        segments of size ``k``: the batching that lets a per-polygon
        computation run as one dense NumPy operation per size.
        """
        # np.bincount, not np.unique: np.unique is hash-based and measured slower in NumPy 2.4
        sizes = self.sizes
        if not len(sizes):
            return
        for k in np.flatnonzero(np.bincount(sizes)):
            ids = np.flatnonzero(sizes == k)
            yield int(k), ids, self.starts[ids][:, None] + np.arange(k, dtype=np.int64)


def polygons(
    polys: object, offsets: ArrayLike | Ragged | None = None, *, check: bool = False
) -> tuple[np.ndarray, Ragged]:
    """The one coercer of polygon input: ``(xy, Ragged)`` from any accepted form.

    Parameters
    ----------
    polys : PolyMesh, sequence of array_like of shape (k, 2), ndarray of shape (n, k, 2), \
object with a ``polygons()`` method, tuple (xy, offsets), or ndarray of shape (n_idx, 2) with ``offsets``
        The polygons; vertex order is kept as given. ``(xy, offsets)`` may give
        ``offsets`` as an array or a :class:`Ragged`.
    offsets : array_like of int of shape (n + 1,) or Ragged, optional
        With it, ``polys`` is the ``xy`` of ``(xy, offsets)`` (the argument pair the
        functions of :mod:`polyrefine.geometry` take).
    check : bool
        Also require at least 3 vertices per polygon and finite coordinates (what
        rasterization and classification need).

    Returns
    -------
    xy : ndarray of shape (n_idx, 2), float64
    ragged : Ragged

    Raises
    ------
    InputError
        Complex or non-numeric coordinates, a polygon that is not ``(k, 2)``,
        offsets that do not match the coordinates; with ``check``, a polygon of
        fewer than 3 vertices or a non-finite coordinate.

    Examples
    --------
    >>> xy, rag = polygons([[(0, 0), (1, 0), (0, 1)], [(0, 0), (1, 0), (1, 1), (0, 1)]])
    >>> xy.shape, rag.offsets.tolist()
    ((7, 2), [0, 3, 7])
    """
    if offsets is not None:
        polys = (polys, offsets)
    if isinstance(polys, np.ndarray) and polys.ndim == 3:
        # a same-size batch: its offsets are a multiple of k, no per-polygon work
        if polys.shape[2] != 2 or (check and polys.shape[1] < 3):
            raise InputError(f"polygon array must have shape (n, k{' >= 3' if check else ''}, 2), got {polys.shape}")
        n, k = polys.shape[:2]
        xy, rag = _coords(polys.reshape(n * k, 2), "polygon coordinates"), Ragged(np.arange(n + 1) * k, check=False)
    elif hasattr(polys, "connectivity") and hasattr(polys, "offsets") and hasattr(polys, "points"):
        rag = getattr(polys, "ragged", None)
        xy, rag = (
            polys.points[polys.connectivity],
            rag if isinstance(rag, Ragged) else Ragged(polys.offsets, check=False),
        )
    elif hasattr(polys, "polygons") and callable(polys.polygons):
        return polygons(polys.polygons(), check=check)
    elif (
        isinstance(polys, tuple)
        and len(polys) == 2
        and (isinstance(polys[1], Ragged) or np.ndim(polys[1]) == 1)
        and np.ndim(polys[0]) == 2
    ):
        xy = _coords(polys[0], "polygon coordinates")
        rag = polys[1] if isinstance(polys[1], Ragged) else Ragged(polys[1])
        if rag.n_idx != len(xy):
            raise InputError(f"offsets end at {rag.n_idx} but there are {len(xy)} coordinates")
    else:
        arrs = [_coords(p, f"polygon {i}") for i, p in enumerate(polys)]
        rag = Ragged.from_sizes([len(a) for a in arrs])
        xy = np.concatenate(arrs) if arrs else np.zeros((0, 2))
    if check:
        small = np.flatnonzero(rag.sizes < 3)
        if len(small):
            raise InputError(f"polygon {small[0]} has {rag.sizes[small[0]]} vertices, at least 3 needed")
        if not np.all(np.isfinite(xy)):
            bad = int(np.searchsorted(rag.offsets, np.flatnonzero(~np.isfinite(xy).all(axis=1))[0], side="right") - 1)
            raise InputError(f"polygon {bad} has a non-finite coordinate")
    return xy, rag


def _coords(a, what):
    arr = np.asarray(a)
    if arr.size == 0:
        return np.zeros((0, 2))
    if np.iscomplexobj(arr):
        raise InputError(f"{what}: complex coordinates are not accepted")
    if arr.dtype.kind not in "biuf":
        raise InputError(f"{what}: coordinates must be real numbers, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InputError(f"{what}: expected shape (k, 2), got {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.float64)
