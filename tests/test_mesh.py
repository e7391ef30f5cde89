"""PolyMesh: construction, topology on hand-made meshes, and every is_valid failure mode."""

import numpy as np
import pytest

from polyrefine import geometry
from polyrefine.errors import InputError
from polyrefine.mesh import MeshError, PolyMesh

SQUARE = [[0, 0], [1, 0], [1, 1], [0, 1]]


def grid(n, m=None):
    """n x m unit squares as a PolyMesh (points row-major)."""
    m = n if m is None else m
    x, y = np.meshgrid(np.arange(n + 1.0), np.arange(m + 1.0))
    pts = np.stack([x.ravel(), y.ravel()], 1)
    cells = []
    for j in range(m):
        for i in range(n):
            a = j * (n + 1) + i
            cells.append([a, a + 1, a + n + 2, a + n + 1])
    return PolyMesh(pts, cells)


def invalid(mesh, pattern):
    """The mesh is invalid, is_valid returns False and the error matches ``pattern``."""
    assert mesh.is_valid() is False
    with pytest.raises(MeshError, match=pattern):
        mesh.is_valid(raise_=True)
    with pytest.raises(ValueError):  # MeshError is a ValueError
        mesh.validate()


# ------------------------------------------------------------------ construction


def test_list_and_ragged_constructors_agree():
    a = PolyMesh(SQUARE, [[0, 1, 2], [0, 2, 3]])
    b = PolyMesh(SQUARE, (np.array([0, 1, 2, 0, 2, 3]), np.array([0, 3, 6])))
    for m in (a, b):
        assert m.n_cells == 2 and m.n_points == 4 and len(m) == 2
        assert m.connectivity.dtype == np.int64 and m.offsets.tolist() == [0, 3, 6]
        assert m.cell(1).tolist() == [0, 2, 3] and m.cell(-1).tolist() == [0, 2, 3]
        assert [c.tolist() for c in m.cells()] == [[0, 1, 2], [0, 2, 3]]
        polys = m.polygons()
        assert len(polys) == 2 and polys[0].shape == (3, 2)
        np.testing.assert_array_equal(polys[1], [[0, 0], [1, 1], [0, 1]])
        assert m.is_valid()
    with pytest.raises(IndexError):
        a.cell(2)
    assert "n_cells=2" in repr(a)


def test_tuple_of_two_lists_is_two_cells():
    m = PolyMesh(SQUARE, ([0, 1, 2], [0, 2, 3]))
    assert m.n_cells == 2 and m.cell_sizes.tolist() == [3, 3] and m.is_valid()


def test_mixed_cell_sizes_and_derived_geometry():
    m = PolyMesh([[0, 0], [2, 0], [2, 1], [1, 1], [0, 1], [1, 2]], [[0, 1, 2, 3, 4], [4, 3, 5]])
    assert m.cell_sizes.tolist() == [5, 3]
    np.testing.assert_allclose(m.areas, [2.0, 0.5])
    np.testing.assert_allclose(m.centroids, [[1, 0.5], [2 / 3, 4 / 3]])
    np.testing.assert_allclose(m.diameters, [np.sqrt(5), np.sqrt(2)])
    assert m.h == pytest.approx(np.sqrt(5))
    assert m.is_valid(raise_=True)  # (1, 1) is a hanging node of cell 0: allowed


@pytest.mark.parametrize(
    "points, cells, pattern",
    [
        (np.zeros((3, 3)), [[0, 1, 2]], "shape"),
        (SQUARE, (np.array([0, 1, 2]), np.array([1, 3])), "offsets"),
        (SQUARE, (np.array([0, 1, 2]), np.array([0, 2])), "offsets"),
        (SQUARE, (np.array([0, 1, 2, 3]), np.array([0, 3, 2, 4])), "offsets"),
    ],
)
def test_constructor_rejects_bad_arrays(points, cells, pattern):
    with pytest.raises(MeshError, match=pattern):
        PolyMesh(points, cells)


def test_parent_length_checked():
    assert PolyMesh(SQUARE, [[0, 1, 2], [0, 2, 3]], parent=[0, 0]).parent.tolist() == [0, 0]
    with pytest.raises(MeshError, match="parent"):
        PolyMesh(SQUARE, [[0, 1, 2], [0, 2, 3]], parent=[0])


def test_from_polygons_merges_shared_vertices():
    polys = [np.array([[0, 0], [1, 0], [1, 1]]), np.array([[0, 0], [1, 1 + 1e-15], [0, 1]])]
    m = PolyMesh.from_polygons(polys)
    assert m.n_points == 4 and m.n_edges == 5
    assert m.is_valid(raise_=True)


# ------------------------------------------------------------------ topology


def test_topology_of_two_triangles():
    m = PolyMesh(SQUARE, [[0, 1, 2], [0, 2, 3]])
    edges = {tuple(e) for e in m.edges.tolist()}
    assert edges == {(0, 1), (1, 2), (2, 0), (2, 3), (3, 0)}
    e = [tuple(x) for x in m.edges.tolist()].index((2, 0))  # oriented as in cell 0
    assert m.edge_cells[e].tolist() == [0, 1]
    assert sorted(m.edge_cells[:, 1].tolist()) == [-1, -1, -1, -1, 1]
    assert m.boundary_edges.tolist() == np.flatnonzero(m.edge_cells[:, 1] < 0).tolist()
    assert len(m.boundary_edges) == 4
    assert m.boundary_points.tolist() == [0, 1, 2, 3]
    assert m.cell_neighbors.tolist() == [-1, -1, 1, 0, -1, -1]
    assert m.cell_edges[2] == m.cell_edges[3] == e
    assert m.cell_edge_sign.tolist() == [1, 1, 1, -1, 1, 1]
    np.testing.assert_allclose(m.edge_lengths[e], np.sqrt(2))
    # normal of the diagonal points out of cell 0 (the lower-right triangle)
    np.testing.assert_allclose(m.edge_normals[e], [-np.sqrt(0.5), np.sqrt(0.5)])


def test_topology_of_grid():
    m = grid(3, 2)
    assert m.n_cells == 6 and m.n_points == 12
    assert m.n_edges == 3 * 3 + 4 * 2  # horizontal + vertical
    assert len(m.boundary_edges) == 10
    # cell 4 (middle of the top row): neighbours below (1), right (5), none above, left (3)
    assert m.cell_neighbors[m.offsets[4] : m.offsets[5]].tolist() == [1, 5, -1, 3]
    interior = m.edge_cells[:, 1] >= 0
    assert np.all(m.edge_cells[interior, 0] < m.edge_cells[interior, 1])  # first cell = smaller index
    np.testing.assert_array_equal(m.boundary_points, [0, 1, 2, 3, 4, 7, 8, 9, 10, 11])


def test_topology_invariants_on_random_polygonal_mesh():
    from polyrefine import meshes

    m = meshes.voronoi(60, rng=3)
    e, ec = m.edges, m.edge_cells
    k = np.arange(len(m.connectivity))
    a, b = m.connectivity, m.connectivity[m.next_index]
    # each local edge maps to its global edge with the right sign
    along = (e[m.cell_edges, 0] == a) & (e[m.cell_edges, 1] == b)
    against = (e[m.cell_edges, 0] == b) & (e[m.cell_edges, 1] == a)
    assert np.all(along == (m.cell_edge_sign > 0)) and np.all(along | against)
    # the cell of edge_cells[e, 0] runs along the edge, the other one against it
    assert np.all(ec[m.cell_edges[along], 0] == m.cell_index[k[along]])
    assert np.all(ec[m.cell_edges[against], 1] == m.cell_index[k[against]])
    n_int = int((ec[:, 1] >= 0).sum())
    assert len(m.connectivity) == 2 * n_int + len(m.boundary_edges)
    assert m.n_points - m.n_edges + m.n_cells == 1  # Euler characteristic of a disk
    # neighbours are symmetric
    pairs = {(int(c), int(n)) for c, n in zip(m.cell_index, m.cell_neighbors) if n >= 0}
    assert all((n, c) in pairs for c, n in pairs)
    # sum of outward normals times lengths vanishes on every closed cell
    s = m.cell_edge_sign[:, None] * m.edge_normals[m.cell_edges] * m.edge_lengths[m.cell_edges, None]
    np.testing.assert_allclose(np.add.reduceat(s, m.offsets[:-1]), 0, atol=1e-14)
    # boundary points lie on the square's sides
    bp = m.points[m.boundary_points]
    assert np.all(np.min(np.abs(np.concatenate([bp, 1 - bp], 1)), axis=1) == 0)


def test_topology_is_cached():
    m = grid(2)
    assert m.edges is m.edges and m.cell_neighbors is m.cell_neighbors


# ------------------------------------------------------------------ is_valid: valid meshes


def test_valid_meshes():
    assert grid(4).is_valid(raise_=True)
    lshape = PolyMesh([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2], [2, 2]], [[0, 1, 2, 3, 4, 5], [3, 2, 6, 4]])
    assert lshape.is_valid(raise_=True)  # non-convex cell
    assert grid(4).validate() is not None


# ------------------------------------------------------------------ is_valid: failure modes


def test_clockwise_cell_named():
    invalid(PolyMesh(SQUARE, [[0, 1, 2], [0, 3, 2]]), r"cell 1 is clockwise")


def test_self_intersecting_cell_named():
    t = np.pi / 2 + 2 * np.pi * np.arange(5) / 5
    star = np.stack([np.cos(t), np.sin(t)], 1) + 5.0
    pts = np.concatenate([np.array(SQUARE, float), star])
    # cell 1 is a pentagram: positive signed area, but its edges cross
    invalid(PolyMesh(pts, [[0, 1, 2, 3], [4, 6, 8, 5, 7]]), r"cell 1 is self-intersecting")


def test_bowtie_reported():
    pts = [[0, 0], [1, 0], [1, 1], [0, 1], [2, 0], [4, 0], [2, 1], [3, 1.5]]
    # cell 1 crosses itself; its signed area is positive (unequal lobes)
    m = PolyMesh(pts, [[0, 1, 2, 3], [4, 5, 6, 7]])
    assert geometry.signed_area(m)[1] > 0
    invalid(m, r"cell 1 is self-intersecting")


def test_zero_area_cell_named():
    pts = SQUARE + [[2, 0], [3, 0], [4, 0]]
    invalid(PolyMesh(pts, [[0, 1, 2, 3], [4, 5, 6]]), r"cell 1 has zero area")


def test_repeated_vertex_named():
    invalid(PolyMesh(SQUARE, [[0, 1, 2], [0, 2, 3, 2]]), r"cell 1 repeats vertex 2")


def test_index_out_of_range_named():
    invalid(PolyMesh(SQUARE, [[0, 1, 2], [0, 2, 7]]), r"cell 1 refers to point 7, out of range")
    invalid(PolyMesh(SQUARE, [[0, 1, 2], [0, -1, 3]]), r"cell 1 refers to point -1")


def test_too_few_vertices_named():
    invalid(PolyMesh(SQUARE, [[0, 1, 2], [0, 2]]), r"cell 1 has 2 vertices")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_point_named(bad):
    pts = np.array(SQUARE, float)
    pts[3, 1] = bad
    invalid(PolyMesh(pts, [[0, 1, 2], [0, 2, 3]]), r"point 3 \(used by cells \[1\]\) has a non-finite")


def test_duplicate_points_named():
    pts = SQUARE + [[1, 1]]  # point 4 duplicates point 2
    invalid(PolyMesh(pts, [[0, 1, 2], [0, 4, 3]]), r"points 2 and 4 are duplicates .*cells \[0, 1\]")


def test_edge_used_three_times_named():
    pts = [[0, 0], [1, 0], [0.5, 1], [0.5, -1], [0.5, 2]]
    m = PolyMesh(pts, [[0, 1, 2], [1, 0, 3], [1, 0, 4][::-1]])
    # third cell [4, 0, 1] uses edge 0-1 again (clockwise check passes: it is CCW)
    assert np.all(m.areas > 0)
    invalid(m, r"edge \[0, 1\] is used by 3 cells \[0, 1, 2\]")


def test_edge_twice_in_same_direction_named():
    pts = [[0, 0], [1, 0], [0.5, 1], [0.5, 2]]
    invalid(PolyMesh(pts, [[0, 1, 2], [0, 1, 3]]), r"cells 0 and 1 traverse edge \[0, 1\] in the same direction")


def test_t_junction_named():
    # left: unit square; right: two squares whose shared point (1, 0.5) lies on the left square's edge
    pts = SQUARE + [[2, 0], [2, 0.5], [1, 0.5], [2, 1]]
    m = PolyMesh(pts, [[0, 1, 2, 3], [1, 4, 5, 6], [6, 5, 7, 2]])
    invalid(m, r"T-junction: point 6 lies on edge \[1, 2\] of cell 0")
    # inserting the point into cell 0 (a hanging node) makes the mesh valid
    assert PolyMesh(pts, [[0, 1, 6, 2, 3], [1, 4, 5, 6], [6, 5, 7, 2]]).is_valid(raise_=True)


def test_overlap_around_interior_vertex_named():
    # seven CCW triangles around point 0 whose angles sum to 4 pi: the fan wraps twice
    k = 7
    t = 4 * np.pi * np.arange(k) / k
    pts = np.concatenate([[[0, 0]], np.stack([np.cos(t), np.sin(t)], 1)])
    cells = [[0, 1 + i, 1 + (i + 1) % k] for i in range(k)]
    m = PolyMesh(pts, cells)
    assert np.all(m.areas > 0)
    invalid(m, r"cells \[0, 1, 2, 3, 4, 5, 6\] overlap around point 0.*720")


def test_overlap_of_separate_cells():
    pts = SQUARE + [[0.5, 0.5], [1.5, 0.5], [1.5, 1.5], [0.5, 1.5]]
    invalid(PolyMesh(pts, [[0, 1, 2, 3], [4, 5, 6, 7]]), r"overlap|loops")


def test_overlap_by_union_area():
    # a triangle lying inside a square: with holes allowed, only the area of the union can tell
    pts = SQUARE + [[0.25, 0.25], [0.75, 0.25], [0.5, 0.75]]
    m = PolyMesh(pts, [[0, 1, 2, 3], [4, 5, 6]])
    invalid(m, r"2 loops")
    assert m.is_valid(allow_holes=True) is False
    with pytest.raises(MeshError, match=r"sum of cell areas 1\.125 exceeds the area of their union 1\b"):
        m.is_valid(raise_=True, allow_holes=True)


def test_overlap_at_boundary_point_named():
    # an open fan of CCW triangles around boundary point 0 sweeping 6 * 4 pi / 7 > 2 pi
    t = 4 * np.pi * np.arange(7) / 7
    pts = np.concatenate([[[0, 0]], np.stack([np.cos(t), np.sin(t)], 1)])
    m = PolyMesh(pts, [[0, 1 + i, 2 + i] for i in range(6)])
    assert np.all(m.areas > 0)
    invalid(m, r"cells \[0, 1, 2, 3, 4, 5\] overlap at boundary point 0")


def test_gap_detected():
    m = grid(3)
    keep = [c for i, c in enumerate(m.cells()) if i != 4]  # remove the centre square
    holed = PolyMesh(m.points, keep)
    invalid(holed, r"gap")
    assert holed.is_valid(allow_holes=True)


def test_declared_hole_is_valid_and_an_undeclared_one_is_a_gap():
    m = grid(5)

    def without(*removed, n_holes=1):
        return PolyMesh(m.points, [c for i, c in enumerate(m.cells()) if i not in removed], n_holes=n_holes)

    holed = without(6)  # square (1, 1) removed
    assert holed.n_holes == 1 and holed.is_valid(raise_=True) and holed.validate() is holed
    assert without(6, 22).is_valid()  # square (2, 4) is on the boundary: a notch, not a hole
    punched = without(6, 18)  # and square (3, 3) inside: a second hole
    invalid(punched, r"forms 3 loops \(the mesh declares 1 hole, so 2 loops\).*gap")
    assert punched.with_holes(2).is_valid() and punched.is_valid(allow_holes=True)
    invalid(without(18, n_holes=0), r"forms 2 loops \(the mesh declares 0 holes, so 1 loop\).*gap")
    # a declared hole that the cells fill
    invalid(m.with_holes(1), r"forms 1 loop \(the mesh declares 1 hole, so 2 loops\).*cover a declared hole")
    invalid(holed.with_holes(2), r"declares 2 holes")


@pytest.mark.parametrize("bad", [-1, 1.5, True, "1", None])
def test_n_holes_must_be_a_non_negative_integer(bad):
    with pytest.raises(MeshError, match="n_holes must be a non-negative integer"):
        PolyMesh(SQUARE, [[0, 1, 2, 3]], n_holes=bad)
    with pytest.raises(MeshError, match="n_holes"):
        grid(1).with_holes(bad)


def test_n_holes_is_kept_by_every_transform():
    import pickle

    holed = PolyMesh(grid(3).points, [c for i, c in enumerate(grid(3).cells()) if i != 4], n_holes=np.int64(1))
    assert type(holed.n_holes) is int and holed.n_holes == 1
    assert grid(3).n_holes == 0 and repr(grid(3)) == "PolyMesh(n_points=16, n_cells=9)"
    assert repr(holed) == "PolyMesh(n_points=16, n_cells=8, n_holes=1)"
    d = holed.with_data(cell_data={"q": np.arange(8)}, point_data={"u": np.zeros(16)})
    p = d.with_parent(np.arange(8))
    for m in (d, p, p.with_data(cell_data={"q": None}), p.with_parent(None), pickle.loads(pickle.dumps(p))):
        assert m.n_holes == 1 and m.is_valid(), m
    back = pickle.loads(pickle.dumps(p))
    assert back.cell_data["q"].tolist() == list(range(8)) and back.parent.tolist() == list(range(8))
    assert holed.with_holes(0).n_holes == 0 and holed.n_holes == 1  # a new mesh; this one is unchanged
    with pytest.raises(AttributeError, match="immutable"):
        holed.n_holes = 0
    sq = np.array(SQUARE, float)
    polys = [sq, sq + [1, 0], sq + [2, 0], sq + [0, 1], sq + [2, 1], sq + [0, 2], sq + [1, 2], sq + [2, 2]]
    fp = PolyMesh.from_polygons(polys, n_holes=1)
    assert fp.n_holes == 1 and fp.is_valid() and not PolyMesh.from_polygons(polys).is_valid()


def test_a_mesh_pickled_without_n_holes_declares_none():
    state = grid(2).__getstate__()
    del state["n_holes"]
    m = object.__new__(PolyMesh)
    m.__setstate__(state)
    assert m.n_holes == 0 and m.is_valid()


def test_disconnected_cells_detected():
    pts = SQUARE + [[3, 0], [4, 0], [4, 1], [3, 1]]
    invalid(PolyMesh(pts, [[0, 1, 2, 3], [4, 5, 6, 7]]), r"2 loops")


def test_pinched_boundary_named():
    pts = SQUARE + [[2, 1], [2, 2], [1, 2]]
    invalid(PolyMesh(pts, [[0, 1, 2, 3], [2, 4, 5, 6]]), r"cells \[0, 1\] meet only at point 2")


def test_empty_mesh_invalid():
    invalid(PolyMesh(SQUARE, []), "no cells")


# ------------------------------------------------------------------ tolerances follow the mesh, not the origin


@pytest.mark.parametrize("offset", [0.0, 1e3, 1e6, 1e8])
@pytest.mark.parametrize("size", [1e-3, 1.0, 1e3])
def test_validity_is_translation_and_scale_invariant(offset, size):
    from polyrefine import meshes

    m = meshes.voronoi(40, rng=1)
    q = PolyMesh(m.points * size + offset, (m.connectivity, m.offsets))
    assert q.is_valid(raise_=True)
    # and defects are still found there
    pts = q.points.copy()
    pts[5] = pts[6] + 1e-13 * size  # a near-duplicate point
    invalid(PolyMesh(pts, (q.connectivity, q.offsets)), r"duplicates|zero area|self-intersecting|overlap|T-junction")
    cells = q.cells()
    cells[3] = cells[3][::-1]
    invalid(PolyMesh(q.points, cells), r"cell 3 is clockwise")


# ------------------------------------------------------------------ brute force: is_valid against shapely


def _valid_by_shapely(m):
    import shapely

    polys = shapely.polygons([shapely.linearrings(p) for p in m.polygons()])
    if not all(shapely.is_valid(polys)) or np.any(geometry.signed_area(m) <= 0):
        return False
    union = shapely.union_all(polys)
    return (
        abs(union.area - shapely.area(polys).sum()) < 1e-12
        and union.geom_type == "Polygon"
        and len(union.interiors) == 0
    )


def test_is_valid_agrees_with_shapely_on_perturbed_meshes():
    """Move one vertex of a valid mesh at random: is_valid must agree with a shapely check."""
    from polyrefine import meshes

    rng = np.random.default_rng(0)
    base = [meshes.voronoi(25, rng=1), meshes.nonconvex(3), meshes.triangles(3)]
    outcomes = []
    for trial in range(300):
        m = base[trial % 3]
        interior = np.setdiff1d(np.arange(m.n_points), m.boundary_points)
        pts = m.points.copy()
        v = rng.choice(interior if trial % 2 else np.arange(m.n_points))  # boundary points too
        pts[v] += rng.normal(scale=rng.choice([0.02, 0.1, 0.3]), size=2)
        q = PolyMesh(pts, (m.connectivity, m.offsets))
        expect = _valid_by_shapely(q)
        assert q.is_valid() == expect, f"trial {trial}: shapely says {expect}"
        outcomes.append(expect)
    assert 40 < sum(outcomes) < 260  # both outcomes exercised


def test_to_shapely_matches_cells():
    import shapely

    from polyrefine import meshes

    mesh = meshes.voronoi(40, rng=5)
    geoms = mesh.to_shapely()
    assert len(geoms) == mesh.n_cells
    np.testing.assert_allclose(shapely.area(geoms), mesh.areas, rtol=1e-12)
    for g, p in zip(geoms[:5], mesh.polygons()[:5]):
        np.testing.assert_array_equal(np.asarray(g.exterior.coords)[:-1], p)


def test_figure_eight_named_self_intersecting_not_zero_area():
    # a bow-tie's signed area is exactly zero; the defect to report is the crossing
    invalid(PolyMesh([[0, 0], [1, 1], [1, 0], [0, 1]], [[0, 1, 2, 3]]), r"cell 0 is self-intersecting")


# ------------------------------------------------------------------ immutability and data fields


def test_arrays_are_read_only_copies():
    pts = np.array(SQUARE, float)
    conn, off = np.array([0, 1, 2, 0, 2, 3]), np.array([0, 3, 6])
    parent = np.array([0, 0])
    m = PolyMesh(pts, (conn, off), parent=parent)
    area0 = m.areas.copy()
    for name in ("points", "connectivity", "offsets", "parent", "xy", "areas", "centroids", "edges", "edge_cells"):
        a = getattr(m, name)
        assert not a.flags.writeable, name
    with pytest.raises(ValueError, match="read-only"):
        m.points *= 2
    with pytest.raises(ValueError, match="read-only"):
        m.connectivity[0] = 3
    # the caller's arrays are copied: changing them leaves the mesh (and its cached areas) alone
    pts *= 2
    conn[:] = 0
    off[1] = 2
    parent[:] = 7
    np.testing.assert_array_equal(m.points, SQUARE)
    assert m.connectivity.tolist() == [0, 1, 2, 0, 2, 3] and m.offsets.tolist() == [0, 3, 6]
    assert m.parent.tolist() == [0, 0]
    np.testing.assert_array_equal(m.areas, area0)
    np.testing.assert_allclose(PolyMesh(m.points, m.cells()).areas, area0)
    assert m.ragged.offsets is m.offsets and m.ragged.sizes.tolist() == [3, 3]
    np.testing.assert_array_equal(m.xy, m.points[m.connectivity])


def test_attributes_cannot_be_set():
    m = grid(1)
    for name in ("points", "cell_data", "parent", "anything"):
        with pytest.raises(AttributeError, match="immutable"):
            setattr(m, name, None)
    with pytest.raises(AttributeError, match="immutable"):
        del m.points


def test_cell_and_point_data_are_checked_read_only_fields():
    m = grid(2)
    assert dict(m.cell_data) == {} and dict(m.point_data) == {}
    labels = np.array([4, 4, 3, 3])
    d = PolyMesh(m.points, m.cells(), cell_data={"label": labels}, point_data={"x": m.points[:, 0]})
    labels[0] = 9
    assert d.cell_data["label"].tolist() == [4, 4, 3, 3]
    assert not d.cell_data["label"].flags.writeable and not d.point_data["x"].flags.writeable
    with pytest.raises(TypeError):
        d.cell_data["other"] = labels  # a MappingProxyType
    with pytest.raises(InputError, match=r"cell data 'label' has 3 entries for 4 cells"):
        PolyMesh(m.points, m.cells(), cell_data={"label": [1, 2, 3]})
    with pytest.raises(InputError, match=r"point data 'u' has 8 entries for 9 points"):
        PolyMesh(m.points, m.cells(), point_data={"u": np.zeros(8)})
    with pytest.raises(InputError, match="scalar"):
        PolyMesh(m.points, m.cells(), cell_data={"c": 1.0})
    with pytest.raises(InputError, match="names"):
        PolyMesh(m.points, m.cells(), cell_data={3: [1, 2, 3, 4]})


def test_with_data_and_with_parent_build_new_meshes():
    m = grid(2)
    areas = m.areas
    a = m.with_data(cell_data={"q": np.arange(4.0)}, point_data={"u": np.ones(9)})
    assert dict(m.cell_data) == {} and a is not m
    assert a.cell_data["q"].tolist() == [0, 1, 2, 3] and a.point_data["u"].shape == (9,)
    assert a.points is m.points and a.areas is areas  # geometry and caches shared, all read-only
    b = a.with_data(cell_data={"q": None, "r": np.zeros((4, 2))})
    assert list(b.cell_data) == ["r"] and list(b.point_data) == ["u"]
    with pytest.raises(InputError, match="cell data 'r' has 2 entries for 4 cells"):
        a.with_data(cell_data={"r": np.zeros((2, 4))})
    p = b.with_parent([0, 0, 1, 1])
    assert p.parent.tolist() == [0, 0, 1, 1] and not p.parent.flags.writeable and b.parent is None
    assert list(p.cell_data) == ["r"]
    with pytest.raises(MeshError, match="parent has 3 entries"):
        b.with_parent([0, 0, 1])
    assert p.with_parent(None).parent is None


def test_pickle_round_trip_keeps_data_and_read_only_arrays():
    import pickle

    m = grid(2).with_data(cell_data={"q": np.arange(4)}).with_parent([0, 1, 2, 3])
    _ = m.edges, m.areas
    back = pickle.loads(pickle.dumps(m))
    np.testing.assert_array_equal(back.points, m.points)
    np.testing.assert_array_equal(back.edges, m.edges)
    assert back.cell_data["q"].tolist() == [0, 1, 2, 3] and back.parent.tolist() == [0, 1, 2, 3]
    assert not back.points.flags.writeable and not back.cell_data["q"].flags.writeable
    assert not back.edges.flags.writeable and not back.ragged.offsets.flags.writeable
    with pytest.raises(AttributeError):
        back.points = None


def test_data_given_as_a_read_only_view_is_still_copied():
    base = np.arange(4.0)
    view = base[:]
    view.flags.writeable = False
    m = grid(2).with_data(cell_data={"v": view})
    base[0] = 99.0  # changes the view, not the mesh
    assert m.cell_data["v"].tolist() == [0, 1, 2, 3]
    assert m.with_data(point_data={"u": np.zeros(9)}).cell_data["v"] is m.cell_data["v"]  # shared between meshes


def test_topology_equals_the_stable_sort_construction():
    """The unstable sort of _topology plus a minimum for the first use gives the stable sort's arrays."""
    from polyrefine import meshes

    def reference(m):
        conn = m.connectivity
        a, b = conn, conn[m.next_index]
        n = max(m.n_points, 1)
        key = np.minimum(a, b) * n + np.maximum(a, b)
        order = np.argsort(key, kind="stable")
        skey = key[order]
        start = np.ones(len(skey), dtype=bool)
        start[1:] = skey[1:] != skey[:-1]
        cell_edges = np.empty(len(conn), dtype=np.int64)
        cell_edges[order] = np.cumsum(start) - 1
        first = order[start]
        edges = np.stack([a[first], b[first]], axis=1)
        edge_cells = np.full((len(first), 2), -1, dtype=np.int64)
        edge_cells[:, 0] = m.cell_index[first]
        is_first = np.zeros(len(conn), dtype=bool)
        is_first[first] = True
        second = np.flatnonzero(~is_first)
        edge_cells[cell_edges[second], 1] = m.cell_index[second]
        sign = np.where(a == edges[cell_edges, 0], 1, -1)
        return edges, edge_cells, cell_edges, sign, np.bincount(cell_edges, minlength=len(first))

    rng = np.random.default_rng(5)
    cases = [meshes.voronoi(300, rng=2), meshes.nonconvex(4), meshes.triangles(5)]
    for _ in range(100):  # random cells: edges used once, twice or more, in any direction
        npts = int(rng.integers(7, 30))
        cases.append(
            PolyMesh(
                rng.random((npts, 2)),
                [
                    rng.choice(npts, size=int(rng.integers(3, 7)), replace=False)
                    for _ in range(int(rng.integers(1, 60)))
                ],
            )
        )
    for m in cases:
        for got, want in zip(m._topology, reference(m)):
            assert np.array_equal(got, want)
    empty = PolyMesh(SQUARE, [])
    assert empty.edges.shape == (0, 2) and empty.n_edges == 0 and len(empty.cell_edges) == 0


@pytest.mark.parametrize("cells", [[[0, 1.5, 2]], [np.array([0.0, 1.0, 2.2])], [["0", "1", "2"]]])
def test_non_integer_vertex_indices_are_refused_not_truncated(cells):
    """An index of 1.5 used to become 1 silently."""
    with pytest.raises(MeshError, match="vertex indices must be integers"):
        PolyMesh([[0, 0], [1, 0], [0, 1]], cells)


def test_whole_float_indices_and_real_points_are_accepted():
    m = PolyMesh(np.array([[0, 0], [1, 0], [0, 1]], dtype=np.float32), [np.array([0.0, 1.0, 2.0])])
    assert m.connectivity.dtype == np.int64 and m.connectivity.tolist() == [0, 1, 2]


def test_complex_points_are_refused():
    with pytest.raises(MeshError, match="complex"):
        PolyMesh(np.array([[0, 0], [1, 0], [0, 1j]]), [[0, 1, 2]])
