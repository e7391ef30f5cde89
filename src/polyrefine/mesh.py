"""The polygonal mesh: points plus ragged cells, with cached topology.

Conventions (shared by every module of polyrefine):

- ``points``: ndarray of shape (n_points, 2), float64, coordinates (x, y).
- Cells are stored ragged, like VTK and shapely: ``connectivity`` of shape
  (n_idx,) and ``offsets`` of shape (n_cells + 1,), cell ``i`` being
  ``connectivity[offsets[i]:offsets[i + 1]]``, counter-clockwise.
- A *local edge* is a ragged entry ``k``: the edge of cell ``cell_index[k]``
  from vertex ``connectivity[k]`` to the next vertex of that cell,
  ``connectivity[next_index[k]]``.
- ``edges``: ndarray (n_edges, 2) of point indices, one row per undirected
  edge, oriented as in the cell ``edge_cells[e, 0]`` (so that cell lies on
  the left of ``edges[e, 0] -> edges[e, 1]`` and the right-hand normal
  points out of it). ``edge_cells[e, 1]`` is the cell on the other side, or
  -1 on the boundary. The first cell is the one with the smaller index.
- ``cell_edges``: ndarray (n_idx,), global edge of each local edge;
  ``cell_edge_sign``: +1 where the local edge runs along ``edges[e]``
  (the cell is ``edge_cells[e, 0]``), -1 otherwise.
- ``cell_neighbors``: ndarray (n_idx,), the cell across each local edge or -1.

- ``ragged``: the :class:`~polyrefine.ragged.Ragged` of the cells (sizes,
  owner of each entry, cyclic next / previous entry, batches by size).
- ``cell_data`` / ``point_data``: read-only mappings of field name to an
  array whose first axis runs over the cells / points (checked at
  construction, as meshio does).
- ``n_holes``: the declared boundary topology, the number of holes of the
  domain the mesh covers (0 by default). A mesh is one connected piece, so
  its boundary is one counter-clockwise loop plus ``n_holes`` clockwise ones;
  :meth:`PolyMesh.is_valid` holds the mesh to that count.

A mesh is immutable (docs/design.md#mesh): the constructor copies its arrays
and marks them, and every cached array, read-only; transforms build new
meshes (:meth:`PolyMesh.with_data`, :meth:`PolyMesh.with_parent`). The
constructor only checks shapes; :meth:`PolyMesh.is_valid` runs the full
check (:mod:`polyrefine.validation`, docs/design.md#validation).
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping, Sequence
from functools import cached_property
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt

from . import geometry
from . import ragged as _ragged
from .errors import InputError, MeshError
from .ragged import Ragged, readonly

__all__ = ["PolyMesh", "MeshError"]

_EMPTY = MappingProxyType({})


class PolyMesh:
    """A 2D polygonal mesh, immutable (docs/design.md#mesh).

    Parameters
    ----------
    points : array_like of shape (n_points, 2)
        Vertex coordinates.
    cells : sequence of sequences of int, or tuple (connectivity, offsets)
        Vertex indices of each cell, counter-clockwise. A ragged pair
        ``(connectivity (n_idx,), offsets (n_cells + 1,))`` of NumPy arrays
        (``offsets`` may be a :class:`~polyrefine.ragged.Ragged`) is read as
        such (a tuple of two lists is read as two cells).
    parent : array_like of shape (n_cells,), optional
        For a refined mesh, the index of each cell's parent in the coarser mesh.
    cell_data : mapping of str to array_like of shape (n_cells, ...), optional
    point_data : mapping of str to array_like of shape (n_points, ...), optional
        Fields carried with the mesh; the first axis runs over the cells
        (points) in mesh order.
    n_holes : int, optional
        The number of holes of the domain the mesh covers (default 0): the
        mesh's declared boundary topology. A mesh is one connected piece,
        so a valid mesh's boundary is one counter-clockwise loop around it
        and ``n_holes`` clockwise loops, one around each hole (so ``n_holes``
        is also the number of boundary loops minus one). :meth:`is_valid`
        accepts exactly that: a hole the mesh does not declare is a ``gap``
        and a declared hole that its cells fill is a ``missing-hole``
        (:mod:`polyrefine.validation`). The generators of
        :mod:`polyrefine.meshes` set it from their domain,
        :func:`polyrefine.io.read` from the file's boundary, and refinement
        and every transform keep it (:meth:`with_data`, :meth:`with_parent`,
        pickling); :meth:`with_holes` declares another count.

    Every array is copied and marked read-only, so a mesh never changes
    after construction (``mesh.points *= 2`` raises, and changing the
    caller's array leaves the mesh and its cached geometry intact); setting
    an attribute raises too. Transforms build new meshes: :meth:`with_data`,
    :meth:`with_parent`, :meth:`with_holes`. The constructor checks shapes
    and lengths only; :meth:`is_valid` runs the full check
    (:mod:`polyrefine.validation`).

    Raises
    ------
    MeshError
        ``points`` not of shape (n, 2), inconsistent offsets, a ``parent`` of
        the wrong length, an ``n_holes`` that is not a non-negative integer.
    InputError
        A data field whose first axis does not match the cells (points).

    Examples
    --------
    >>> m = PolyMesh([[0, 0], [1, 0], [1, 1], [0, 1]], [[0, 1, 2], [0, 2, 3]])
    >>> m.n_cells, m.is_valid()
    (2, True)
    >>> m.with_data(cell_data={"label": [3, 3]}).cell_data["label"].tolist()
    [3, 3]

    A square with a square hole, as four trapezoids:

    >>> pts = [[0, 0], [3, 0], [3, 3], [0, 3], [1, 1], [2, 1], [2, 2], [1, 2]]
    >>> ring = [[0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    >>> PolyMesh(pts, ring).is_valid(), PolyMesh(pts, ring, n_holes=1).is_valid()
    (False, True)
    """

    points: np.ndarray  #: (n_points, 2) float64, read-only
    connectivity: np.ndarray  #: (n_idx,) int64, read-only
    offsets: np.ndarray  #: (n_cells + 1,) int64, read-only
    ragged: Ragged
    parent: np.ndarray | None  #: (n_cells,) int64 or None
    cell_data: Mapping[str, np.ndarray]
    point_data: Mapping[str, np.ndarray]
    n_holes: int  #: the declared number of holes (see above)

    def __init__(
        self,
        points: npt.ArrayLike,
        cells: Sequence[Sequence[int]] | tuple[np.ndarray, np.ndarray | Ragged],
        parent: npt.ArrayLike | None = None,
        *,
        cell_data: Mapping[str, npt.ArrayLike] | None = None,
        point_data: Mapping[str, npt.ArrayLike] | None = None,
        n_holes: int = 0,
    ) -> None:
        pts = _coordinates(points)  # a copy: the mesh owns its arrays
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise MeshError(f"points must have shape (n_points, 2), got {pts.shape}")
        # a ragged pair is a tuple of two arrays; a tuple of two lists is two cells
        if (
            isinstance(cells, tuple)
            and len(cells) == 2
            and isinstance(cells[0], np.ndarray)
            and isinstance(cells[1], (np.ndarray, Ragged))
            and np.ndim(cells[0]) == 1
            and (isinstance(cells[1], Ragged) or (np.ndim(cells[1]) == 1 and len(cells[1]) >= 1))
        ):
            conn = _indices(cells[0], "connectivity")
            rag = cells[1] if isinstance(cells[1], Ragged) else None
            offsets = rag.offsets if rag is not None else _indices(cells[1], "offsets")
            if offsets[0] != 0 or offsets[-1] != len(conn) or np.any(np.diff(offsets) < 0):
                raise MeshError("offsets must start at 0, be non-decreasing and end at len(connectivity)")
            rag = rag if rag is not None else Ragged(offsets, check=False)
        else:
            seqs = [_indices(c, f"cell {i}") for i, c in enumerate(cells)]
            rag = Ragged.from_sizes([len(c) for c in seqs])
            conn = np.concatenate(seqs) if seqs else np.zeros(0, dtype=np.int64)
        n_cells = rag.n
        if parent is not None:
            parent = _indices(parent, "parent")
            if len(parent) != n_cells:
                raise MeshError(f"parent has {len(parent)} entries for {n_cells} cells")
            readonly(parent)
        d = self.__dict__
        d["points"] = readonly(pts)
        d["connectivity"] = readonly(conn)
        d["ragged"] = rag
        d["offsets"] = rag.offsets
        d["parent"] = parent
        d["cell_data"] = _fields(cell_data, n_cells, "cell")
        d["point_data"] = _fields(point_data, len(pts), "point")
        d["n_holes"] = _hole_count(n_holes)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(
            f"PolyMesh is immutable: cannot set {name!r} (build a new mesh, e.g. with with_data() or with_parent())"
        )

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"PolyMesh is immutable: cannot delete {name!r}")

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["cell_data"] = dict(self.cell_data)
        state["point_data"] = dict(self.point_data)
        return state

    def __setstate__(self, state: dict) -> None:
        # unpickled arrays are writeable again: re-mark every array (cached ones included)
        for value in state.values():
            for a in value if isinstance(value, tuple) else (value,):
                if isinstance(a, np.ndarray):
                    readonly(a)
        state["ragged"] = Ragged(state["offsets"], check=False)
        state["offsets"] = state["ragged"].offsets
        state["cell_data"] = MappingProxyType({k: readonly(v) for k, v in state["cell_data"].items()})
        state["point_data"] = MappingProxyType({k: readonly(v) for k, v in state["point_data"].items()})
        state.setdefault("n_holes", 0)  # a mesh pickled before the field existed declared no hole
        self.__dict__.update(state)

    def _replace(self, **fields: Any) -> PolyMesh:
        """A new mesh sharing this one's (read-only) arrays, cached geometry and ``n_holes``, with ``fields`` replaced."""
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new.__dict__.update(fields)
        return new

    def with_data(
        self,
        cell_data: Mapping[str, npt.ArrayLike | None] | None = None,
        point_data: Mapping[str, npt.ArrayLike | None] | None = None,
    ) -> PolyMesh:
        """The same mesh with the given data fields added or replaced (a value ``None`` removes a field).

        Parameters
        ----------
        cell_data : mapping of str to array_like of shape (n_cells, ...) or None, optional
        point_data : mapping of str to array_like of shape (n_points, ...) or None, optional

        Returns
        -------
        PolyMesh
            Same geometry, parent and ``n_holes`` (shared, read-only); this mesh is unchanged.
        """
        return self._replace(
            cell_data=_fields(_merged(self.cell_data, cell_data), self.n_cells, "cell"),
            point_data=_fields(_merged(self.point_data, point_data), self.n_points, "point"),
        )

    def with_parent(self, parent: npt.ArrayLike | None) -> PolyMesh:
        """The same mesh with ``parent`` (shape (n_cells,), or None) set; this mesh is unchanged."""
        if parent is not None:
            parent = _indices(parent, "parent")
            if len(parent) != self.n_cells:
                raise MeshError(f"parent has {len(parent)} entries for {self.n_cells} cells")
            readonly(parent)
        return self._replace(parent=parent)

    def with_holes(self, n_holes: int) -> PolyMesh:
        """The same mesh declaring ``n_holes`` holes (see the class docstring); this mesh is unchanged.

        Examples
        --------
        >>> pts = [[0, 0], [3, 0], [3, 3], [0, 3], [1, 1], [2, 1], [2, 2], [1, 2]]
        >>> m = PolyMesh(pts, [[0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]])
        >>> m.n_holes, m.with_holes(1).n_holes, m.with_holes(1).is_valid()
        (0, 1, True)
        """
        return self._replace(n_holes=_hole_count(n_holes))

    # ------------------------------------------------------------------ basics
    @classmethod
    def from_polygons(
        cls,
        polygons: Any,
        tol: float = 1e-12,
        parent: npt.ArrayLike | None = None,
        *,
        n_holes: int = 0,
    ) -> PolyMesh:
        """Build a mesh from polygon coordinates, merging coincident vertices.

        Parameters
        ----------
        polygons : sequence of ndarray of shape (k, 2), or anything :func:`polyrefine.ragged.polygons` accepts
        tol : float
            Vertices closer than ``tol`` times the size of the bounding box are merged.
        parent : array_like of shape (n_cells,), optional
        n_holes : int
            The holes of the domain the polygons tile (see the class docstring).
        """
        xy, rag = _ragged.polygons(polygons)
        points, inverse = geometry.merge_points(xy, tol)
        return cls(points, (inverse, rag), parent=parent, n_holes=n_holes)

    @property
    def n_cells(self) -> int:
        return self.ragged.n

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    def cell(self, i: int) -> np.ndarray:
        """Vertex indices of cell ``i`` (counter-clockwise)."""
        i = int(i)
        if not -self.n_cells <= i < self.n_cells:
            raise IndexError(f"cell {i} out of range for a mesh of {self.n_cells} cells")
        i %= self.n_cells
        return self.connectivity[self.offsets[i] : self.offsets[i + 1]]

    def cells(self) -> list[np.ndarray]:
        """Vertex indices of every cell, a list of int arrays."""
        return np.split(self.connectivity, self.offsets[1:-1])

    def polygons(self) -> list[np.ndarray]:
        """Coordinates of every cell, a list of ``(k, 2)`` arrays."""
        return np.split(self.points[self.connectivity], self.offsets[1:-1])

    def to_shapely(self) -> np.ndarray:
        """Every cell as a shapely Polygon, an object ndarray of shape (n_cells,) (built without a per-cell loop)."""
        # deferred: shapely costs ~25 ms at import, and most calls never need it
        import shapely

        # shapely's ragged polygons need closed rings: repeat each cell's first vertex at its end
        closed_offsets = self.offsets + np.arange(self.n_cells + 1)
        pos = np.arange(len(self.connectivity)) + self.cell_index
        coords = np.empty((len(self.connectivity) + self.n_cells, 2))
        coords[pos] = self.xy
        coords[closed_offsets[1:] - 1] = self.xy[self.offsets[:-1]]
        return shapely.from_ragged_array(
            shapely.GeometryType.POLYGON, coords, (closed_offsets, np.arange(self.n_cells + 1))
        )

    def __len__(self) -> int:
        return self.n_cells

    def __repr__(self) -> str:
        holes = f", n_holes={self.n_holes}" if self.n_holes else ""
        return f"PolyMesh(n_points={self.n_points}, n_cells={self.n_cells}{holes})"

    @property
    def cell_sizes(self) -> np.ndarray:
        """Number of vertices of each cell, shape (n_cells,)."""
        return self.ragged.sizes

    @property
    def cell_index(self) -> np.ndarray:
        """Cell owning each ragged entry, shape (n_idx,)."""
        return self.ragged.owner

    @property
    def next_index(self) -> np.ndarray:
        """Ragged position of the next vertex in the same cell, shape (n_idx,)."""
        return self.ragged.next

    @property
    def prev_index(self) -> np.ndarray:
        """Ragged position of the previous vertex in the same cell, shape (n_idx,)."""
        return self.ragged.prev

    # ---------------------------------------------------------------- geometry
    @cached_property
    def xy(self) -> np.ndarray:
        """Coordinates of each ragged entry, shape (n_idx, 2)."""
        return readonly(np.take(self.points, self.connectivity, axis=0))  # np.take: faster than fancy indexing

    @cached_property
    def areas(self) -> np.ndarray:
        """Signed area of each cell (positive for valid cells), shape (n_cells,)."""
        return self._area_centroid[0]

    @cached_property
    def centroids(self) -> np.ndarray:
        """Area centroid of each cell, shape (n_cells, 2)."""
        return self._area_centroid[1]

    @cached_property
    def _used_points(self) -> np.ndarray:
        """Sorted indices of the points the cells use (the input check and the refinement's tolerances)."""
        return readonly(geometry.unique_sorted(self.connectivity))

    @cached_property
    def _point_scale(self) -> tuple[float, float]:
        """(:func:`geometry.length_scale`, :func:`geometry.coordinate_resolution`) of the points the cells use."""
        used = np.take(self.points, self._used_points, axis=0)
        return geometry.length_scale(used), geometry.coordinate_resolution(used)

    @cached_property
    def _area_centroid(self) -> tuple[np.ndarray, np.ndarray]:
        # one pass of shoelace terms for both, the operations of geometry.signed_area and geometry.centroid
        xy, rag = self.xy, self.ragged
        # geometry._cross_terms, with the row gather through np.take (several times faster)
        loc = xy - np.take(xy, rag.starts[rag.owner], axis=0)
        nxt = rag.next
        x0, y0 = loc[:, 0], loc[:, 1]
        cross = x0 * loc[nxt, 1] - loc[nxt, 0] * y0
        a = 0.5 * rag.sum(cross)
        cx = rag.sum((loc[:, 0] + loc[nxt, 0]) * cross)
        cy = rag.sum((loc[:, 1] + loc[nxt, 1]) * cross)
        ok = np.abs(a) > 0
        out = np.empty((rag.n, 2))
        if not ok.all():  # degenerate cells: their vertex mean (per cell, as geometry.centroid)
            out[~ok] = geometry.vertex_mean(xy, rag)[~ok]
        base = np.take(xy, rag.starts[ok], axis=0)
        out[ok, 0] = base[:, 0] + cx[ok] / (6.0 * a[ok])
        out[ok, 1] = base[:, 1] + cy[ok] / (6.0 * a[ok])
        return readonly(a), readonly(out)

    @cached_property
    def diameters(self) -> np.ndarray:
        """Diameter (largest vertex distance) of each cell, shape (n_cells,)."""
        return readonly(geometry.diameter(self.xy, self.ragged))

    @property
    def h(self) -> float:
        """Mesh size: the largest cell diameter."""
        return float(self.diameters.max()) if self.n_cells else 0.0

    # ---------------------------------------------------------------- topology
    @cached_property
    def _topology(self) -> tuple[np.ndarray, ...]:
        conn = self.connectivity
        a = conn
        b = conn[self.next_index]
        n = max(self.n_points, 1)
        n_idx = len(conn)
        if n_idx == 0:
            empty = np.zeros(0, dtype=np.int64)
            return tuple(readonly(x) for x in (empty.reshape(0, 2), empty.reshape(0, 2), empty, empty, empty))
        key = np.minimum(a, b) * n + np.maximum(a, b)
        # an unstable sort (17 ms against 58 ms stable on the 598 851 entries of meshes.voronoi(100000));
        # the first use of each edge (the smallest ragged entry, hence the smallest cell) is taken as a minimum
        order = np.argsort(key)
        skey = key[order]
        start = np.ones(n_idx, dtype=bool)
        start[1:] = skey[1:] != skey[:-1]
        starts = np.flatnonzero(start)
        edge_of_sorted = np.cumsum(start) - 1
        cell_edges = np.empty(n_idx, dtype=np.int64)
        cell_edges[order] = edge_of_sorted
        counts = np.diff(np.append(starts, n_idx))
        first = np.minimum.reduceat(order, starts)  # ragged entry of the first use of each edge
        edges = np.stack([a[first], b[first]], axis=1)
        edge_cells = np.full((len(starts), 2), -1, dtype=np.int64)
        edge_cells[:, 0] = self.cell_index[first]
        is_first = np.zeros(n_idx, dtype=bool)
        is_first[first] = True
        second = np.flatnonzero(~is_first)
        # for edges used exactly twice the second use fills column 1
        edge_cells[cell_edges[second], 1] = self.cell_index[second]
        sign = np.where(a == np.take(edges[:, 0], cell_edges), 1, -1).astype(np.int64)
        return tuple(readonly(x) for x in (edges, edge_cells, cell_edges, sign, counts))

    @property
    def edges(self) -> np.ndarray:
        """Undirected edges as point pairs, shape (n_edges, 2) (see module docstring)."""
        return self._topology[0]

    @property
    def edge_cells(self) -> np.ndarray:
        """The two cells of each edge, shape (n_edges, 2); -1 marks the boundary."""
        return self._topology[1]

    @property
    def cell_edges(self) -> np.ndarray:
        """Global edge of each local edge, ragged shape (n_idx,)."""
        return self._topology[2]

    @property
    def cell_edge_sign(self) -> np.ndarray:
        """+1 where a local edge runs along ``edges[e]``, -1 where it runs against it; (n_idx,)."""
        return self._topology[3]

    @property
    def edge_counts(self) -> np.ndarray:
        """Number of local edges (cell sides) on each edge, shape (n_edges,): 1 on the boundary, 2 inside."""
        return self._topology[4]

    @cached_property
    def cell_neighbors(self) -> np.ndarray:
        """Cell across each local edge (-1 on the boundary), ragged shape (n_idx,)."""
        ec = self.edge_cells[self.cell_edges]
        return readonly(np.where(ec[:, 0] == self.cell_index, ec[:, 1], ec[:, 0]))

    @cached_property
    def boundary_edges(self) -> np.ndarray:
        """Indices of the edges on the boundary, shape (n_boundary_edges,)."""
        return readonly(np.flatnonzero(self.edge_cells[:, 1] < 0))

    @cached_property
    def boundary_points(self) -> np.ndarray:
        """Sorted indices of the points on the boundary."""
        return readonly(geometry.unique_sorted(self.edges[self.boundary_edges].ravel()))

    @cached_property
    def edge_lengths(self) -> np.ndarray:
        """Length of each edge, shape (n_edges,)."""
        d = self.points[self.edges[:, 1]] - self.points[self.edges[:, 0]]
        return readonly(np.hypot(d[:, 0], d[:, 1]))

    @cached_property
    def edge_normals(self) -> np.ndarray:
        """Unit normal of each edge pointing out of ``edge_cells[e, 0]``, shape (n_edges, 2)."""
        d = self.points[self.edges[:, 1]] - self.points[self.edges[:, 0]]
        with np.errstate(invalid="ignore", divide="ignore"):
            return readonly(np.stack([d[:, 1], -d[:, 0]], axis=1) / self.edge_lengths[:, None])

    # ---------------------------------------------------------------- validity
    def is_valid(self, raise_: bool = False, *, allow_holes: bool = False) -> bool:
        """Check that the mesh is a valid, conforming tiling by simple CCW polygons.

        Checks, in order: finite coordinates; cells with at least 3 vertices,
        indices in range, no repeated vertex in a cell; no duplicate points
        (closer than 1e-12 of the bounding box); positive area (a negative
        area is reported as clockwise); simple cells (no self-intersection);
        edges used at most twice and never twice in the same direction; no
        T-junction (a point lying inside an edge without being one of its
        cell's vertices, up to rounding relative to the edge); no overlaps
        and no gaps: the boundary edges form simple, pairwise disjoint loops
        with the cells on their left and nothing on their right, which is
        exactly a tiling of the domain the loops enclose (no polygon union
        is computed, at any size); and the boundary topology the mesh
        declares: one counter-clockwise loop (one piece) and
        :attr:`n_holes` clockwise loops (its holes). The checks live in
        :mod:`polyrefine.validation` (docs/design.md#validation);
        :func:`polyrefine.validation.defects` lists the defects as typed
        records.

        Parameters
        ----------
        raise_ : bool
            Raise :class:`MeshError` (an :class:`~polyrefine.errors.InputError`)
            naming the first problem instead of returning False.
        allow_holes : bool
            Accept any number of boundary loops, whatever :attr:`n_holes`
            declares: holes, and several pieces. Every other check still
            applies.

        Returns
        -------
        bool
        """
        # validation is listed before mesh but imported here to keep `mesh` light at import
        from . import validation

        found = validation.defects(self, allow_holes=allow_holes, limit=1)
        if found and raise_:
            raise MeshError(found[0].message)
        return not found

    def validate(self, **kwargs: Any) -> PolyMesh:
        """Raise :class:`MeshError` if the mesh is not valid; return the mesh otherwise (takes ``allow_holes``)."""
        self.is_valid(raise_=True, **kwargs)
        return self


def _hole_count(n_holes):
    """``n_holes`` as a non-negative int; a bool, a fraction or a negative number is refused."""
    if isinstance(n_holes, (bool, np.bool_)) or not isinstance(n_holes, numbers.Integral) or n_holes < 0:
        raise MeshError(f"n_holes must be a non-negative integer (the number of holes), got {n_holes!r}")
    return int(n_holes)


def _fields(data, n, kind):
    """Checked, read-only copy of a data mapping: name -> ndarray whose first axis has length ``n``."""
    if data is None or (isinstance(data, Mapping) and not data):
        return _EMPTY
    if not isinstance(data, Mapping):
        raise InputError(f"{kind}_data must be a mapping of field names to arrays, got {type(data).__name__}")
    out = {}
    for name, values in data.items():
        if not isinstance(name, str) or not name:
            raise InputError(f"{kind} data names must be non-empty strings, got {name!r}")
        # a read-only array that owns its memory (another mesh's field) is shared; anything else is copied
        shared = isinstance(values, np.ndarray) and not values.flags.writeable and values.base is None
        a = values if shared else np.array(values)
        if a.ndim == 0 or a.shape[0] != n:
            got = "a scalar" if a.ndim == 0 else f"{a.shape[0]} entries"
            raise InputError(f"{kind} data '{name}' has {got} for {n} {kind}s (shape {a.shape})")
        out[name] = readonly(a)
    return MappingProxyType(out)


def _merged(old, new):
    """``old`` updated with ``new``, where a value None removes the field."""
    out = dict(old)
    for name, values in (new or {}).items():
        if values is None:
            out.pop(name, None)
        else:
            out[name] = values
    return out


def _coordinates(points):
    """``points`` as a new float64 ``(n, 2)`` array; complex or non-numeric input is refused, not coerced."""
    arr = np.asarray(points)
    if np.iscomplexobj(arr):
        raise MeshError("points must be real coordinates, got complex numbers")
    if arr.size and arr.dtype.kind not in "biuf":
        raise MeshError(f"points must be real numbers, got dtype {arr.dtype}")
    return np.array(arr, dtype=np.float64)


def _indices(values, what):
    """``values`` as a new flat int64 array; an index that is not a whole number is refused (no truncation)."""
    arr = np.asarray(values)
    if arr.size == 0:
        return np.zeros(0, dtype=np.int64)
    if arr.dtype.kind in "iu":
        return np.array(arr, dtype=np.int64).reshape(-1)
    if arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
        return arr.astype(np.int64).reshape(-1)
    raise MeshError(f"{what}: vertex indices must be integers, got {arr.ravel()[:6].tolist()} (dtype {arr.dtype})")
