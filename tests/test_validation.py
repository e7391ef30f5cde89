"""polyrefine.validation: one typed Defect per failure mode, and is_valid delegating to it."""

import dataclasses
import os
import re
from pathlib import Path

import numpy as np
import pytest

from polyrefine import geometry, validation
from polyrefine.errors import InputError, MeshError
from polyrefine.mesh import PolyMesh
from polyrefine.refinement import area_tolerance
from polyrefine.validation import Defect, check, defects

SQUARE = [[0, 0], [1, 0], [1, 1], [0, 1]]


def grid(n):
    x, y = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0))
    pts = np.stack([x.ravel(), y.ravel()], 1)
    cells = [
        [j * (n + 1) + i, j * (n + 1) + i + 1, (j + 1) * (n + 1) + i + 1, (j + 1) * (n + 1) + i]
        for j in range(n)
        for i in range(n)
    ]
    return PolyMesh(pts, cells)


def _fan(k, turns, closed):
    t = 2 * np.pi * turns * np.arange(k) / k
    pts = np.concatenate([[[0, 0]], np.stack([np.cos(t), np.sin(t)], 1)])
    n = k if closed else k - 1
    return PolyMesh(pts, [[0, 1 + i, 1 + (i + 1) % k] for i in range(n)])


def _pentagram():
    t = np.pi / 2 + 2 * np.pi * np.arange(5) / 5
    pts = np.concatenate([np.array(SQUARE, float), np.stack([np.cos(t), np.sin(t)], 1) + 5.0])
    return PolyMesh(pts, [[0, 1, 2, 3], [4, 6, 8, 5, 7]])


def _nonfinite():
    pts = np.array(SQUARE, float)
    pts[3, 1] = np.nan
    return PolyMesh(pts, [[0, 1, 2], [0, 2, 3]])


def _holed():
    m = grid(3)
    return PolyMesh(m.points, [c for i, c in enumerate(m.cells()) if i != 4])


# (mesh, kwargs, kind, cell, point)
CASES = {
    "empty": (lambda: PolyMesh(SQUARE, []), {}, "empty", None, None),
    "non-finite": (_nonfinite, {}, "non-finite", 1, 3),
    "too-few-vertices": (lambda: PolyMesh(SQUARE, [[0, 1, 2], [0, 2]]), {}, "too-few-vertices", 1, None),
    "index-out-of-range": (lambda: PolyMesh(SQUARE, [[0, 1, 2], [0, 2, 7]]), {}, "index-out-of-range", 1, 7),
    "repeated-vertex": (lambda: PolyMesh(SQUARE, [[0, 1, 2], [0, 2, 3, 2]]), {}, "repeated-vertex", 1, 2),
    "duplicate-points": (lambda: PolyMesh(SQUARE + [[1, 1]], [[0, 1, 2], [0, 4, 3]]), {}, "duplicate-points", 0, 2),
    "self-intersecting": (_pentagram, {}, "self-intersecting", 1, None),
    "clockwise": (lambda: PolyMesh(SQUARE, [[0, 1, 2], [0, 3, 2]]), {}, "clockwise", 1, None),
    "zero-area": (
        lambda: PolyMesh(SQUARE + [[2, 0], [3, 0], [4, 0]], [[0, 1, 2, 3], [4, 5, 6]]),
        {},
        "zero-area",
        1,
        None,
    ),
    "edge-overused": (
        lambda: PolyMesh([[0, 0], [1, 0], [0.5, 1], [0.5, -1], [0.5, 2]], [[0, 1, 2], [1, 0, 3], [4, 0, 1]]),
        {},
        "edge-overused",
        0,
        None,
    ),
    "same-direction": (
        lambda: PolyMesh([[0, 0], [1, 0], [0.5, 1], [0.5, 2]], [[0, 1, 2], [0, 1, 3]]),
        {},
        "same-direction",
        0,
        None,
    ),
    "t-junction": (
        lambda: PolyMesh(SQUARE + [[2, 0], [2, 0.5], [1, 0.5], [2, 1]], [[0, 1, 2, 3], [1, 4, 5, 6], [6, 5, 7, 2]]),
        {},
        "t-junction",
        0,
        6,
    ),
    "overlap": (lambda: _fan(7, 2, True), {}, "overlap", 0, 0),
    "boundary-overlap": (lambda: _fan(7, 2, False), {}, "boundary-overlap", 0, 0),
    "pinch": (lambda: PolyMesh(SQUARE + [[2, 1], [2, 2], [1, 2]], [[0, 1, 2, 3], [2, 4, 5, 6]]), {}, "pinch", 0, 2),
    "gap": (_holed, {}, "gap", None, None),
    "missing-hole": (lambda: grid(3).with_holes(1), {}, "missing-hole", None, None),
    "area-overlap": (
        lambda: PolyMesh(SQUARE + [[0.25, 0.25], [0.75, 0.25], [0.5, 0.75]], [[0, 1, 2, 3], [4, 5, 6]]),
        {"allow_holes": True},
        "area-overlap",
        None,
        None,
    ),
}


@pytest.mark.parametrize("name", list(CASES))
def test_each_failure_mode_has_its_kind(name):
    make, kw, kind, cell, point = CASES[name]
    mesh = make()
    found = defects(mesh, **kw)
    assert found and found[0].kind == kind
    assert (found[0].cell, found[0].point) == (cell, point)
    assert all(d.kind in validation.KINDS for d in found)
    # is_valid and check raise exactly the first defect's message
    assert mesh.is_valid(**kw) is False
    with pytest.raises(MeshError) as err:
        mesh.is_valid(raise_=True, **kw)
    assert str(err.value) == found[0].message
    with pytest.raises(MeshError, match="^" + re.escape(found[0].message) + "$"):
        check(mesh, **kw)


def test_every_kind_but_one_is_exercised():
    # a boundary loop that crosses itself while every angle test passes needs a contrived mesh;
    # the angle-sum and boundary-loop checks catch those overlaps first on small meshes
    assert set(validation.KINDS) - {c[2] for c in CASES.values()} == {"boundary-crossing"}


def test_valid_mesh_has_no_defects():
    m = grid(3)
    assert defects(m) == [] and check(m) is m and m.is_valid(raise_=True)
    assert defects(_holed(), allow_holes=True) == []
    assert defects(_holed().with_holes(1)) == [] and check(_holed().with_holes(1)).n_holes == 1


def _grid_without(n, removed, n_holes=0):
    """``grid(n)`` without the cells ``removed``, declaring ``n_holes``."""
    m = grid(n)
    return PolyMesh(m.points, [c for i, c in enumerate(m.cells()) if i not in removed], n_holes=n_holes)


def test_declared_holes_are_exactly_the_boundary_loops():
    # grid(5) without cells 6 and 18 (the squares (1, 1) and (3, 3)): two separate holes
    for declared in range(4):
        m = _grid_without(5, {6, 18}, declared)
        found = defects(m)
        if declared == 2:
            assert found == [] and m.is_valid()
        else:
            assert [d.kind for d in found] == ["gap" if declared < 2 else "missing-hole"], declared
            assert f"declares {declared} hole" in found[0].message and "forms 3 loops" in found[0].message
        assert defects(m, allow_holes=True) == []
        assert validation.count_holes(m) == 2


def test_a_hole_punched_into_a_mesh_that_declares_none_or_fewer_is_a_gap():
    m = _grid_without(5, {6}, 1)
    assert m.is_valid() and validation.count_holes(m) == 1
    punched = _grid_without(5, {6, 18}, 1)  # an interior cell removed besides the declared hole
    assert [d.kind for d in defects(punched)] == ["gap"]
    assert [d.kind for d in defects(_grid_without(5, {12}))] == ["gap"]


def test_two_holes_that_touch_at_a_corner_are_a_pinch_not_holes():
    # squares (1, 1) and (2, 2) of grid(4) share a corner: the boundary passes twice through it
    m = _grid_without(4, {5, 10}, 2)
    assert [d.kind for d in defects(m)] == ["pinch"] and validation.count_holes(m) == 0


def test_two_pieces_are_not_one_piece_with_a_hole():
    # two separate squares: 2 loops like a square with a hole, but both counter-clockwise
    pts = SQUARE + [[3, 0], [4, 0], [4, 1], [3, 1]]
    apart = PolyMesh(pts, [[0, 1, 2, 3], [4, 5, 6, 7]], n_holes=1)
    found = defects(apart)
    assert [d.kind for d in found] == ["gap"] and "2 separate pieces with 0 holes" in found[0].message
    assert validation.count_holes(apart) == 0 and defects(apart, allow_holes=True) == []
    # a piece inside the hole of another: 3 loops, of which one is a hole
    ring = _grid_without(3, {4}, 1)
    island = PolyMesh(
        np.concatenate([ring.points, [[1.25, 1.25], [1.75, 1.25], [1.75, 1.75], [1.25, 1.75]]]),
        [*ring.cells(), [16, 17, 18, 19]],
    )
    assert validation.count_holes(island) == 1
    assert [d.kind for d in defects(island.with_holes(1))] == ["gap"]
    assert [d.kind for d in defects(island.with_holes(2))] == ["gap"]  # 3 loops, but two pieces and one hole
    assert defects(island, allow_holes=True) == []


def test_count_holes_of_broken_boundaries_is_zero():
    assert validation.count_holes(PolyMesh(SQUARE, [])) == 0
    assert validation.count_holes(PolyMesh(SQUARE, [[0, 1, 2], [0, 2, 7]])) == 0
    assert validation.count_holes(grid(2)) == 0
    assert validation.count_holes(_holed()) == 1


def test_all_defects_of_the_failing_check_are_listed_and_limit_cuts():
    # cells 1 and 3 are clockwise
    pts = SQUARE + [[2, 0], [2, 1]]
    m = PolyMesh(pts, [[0, 1, 2], [0, 3, 2], [1, 4, 5, 2], [1, 2, 5, 4]])
    found = defects(m)
    assert [(d.kind, d.cell) for d in found] == [("clockwise", 1), ("clockwise", 3)]
    assert defects(m, limit=1) == found[:1]
    assert "cell 1 is clockwise" in found[0].message and "cell 3 is clockwise" in found[1].message


def test_defect_is_a_frozen_record():
    d = Defect("clockwise", cell=2, message="cell 2 is clockwise")
    assert str(d) == "cell 2 is clockwise" and d.point is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.cell = 3
    assert issubclass(MeshError, InputError)


def _spiral_strip(k=11, step=0.7):
    """A strip of k quads winding 1.2 turns around the origin: its one boundary loop crosses itself."""
    t = step * np.arange(k + 1)
    inner = (1 + 0.05 * t)[:, None] * np.stack([np.cos(t), np.sin(t)], 1)
    outer = (1.5 + 0.05 * t)[:, None] * np.stack([np.cos(t), np.sin(t)], 1)
    pts = np.concatenate([inner, outer])
    return PolyMesh(pts, [[i, k + 1 + i, k + 2 + i, i + 1] for i in range(k)])


def _two_squares_overlapping():
    pts = SQUARE + [[0.5, 0.5], [1.5, 0.5], [1.5, 1.5], [0.5, 1.5]]
    return PolyMesh(pts, [[0, 1, 2, 3], [4, 5, 6, 7]])


CROSSING = {
    "self": (_spiral_strip, {}, "boundary-crossing", None, 1),
    "two loops": (_two_squares_overlapping, {"allow_holes": True}, "boundary-crossing", None, 0),
}


@pytest.mark.parametrize("name", list(CROSSING))
def test_boundary_crossing_is_named(name):
    make, kw, kind, cell, point = CROSSING[name]
    mesh = make()
    assert np.all(mesh.areas > 0)
    found = defects(mesh, **kw)
    assert [(d.kind, d.cell, d.point) for d in found[:1]] == [(kind, cell, point)]
    assert "cross" in found[0].message and mesh.is_valid(**kw) is False


def test_every_kind_is_exercised():
    kinds = {c[2] for c in CASES.values()} | {c[2] for c in CROSSING.values()}
    assert kinds == set(validation.KINDS)


# ------------------------------------------------------------------ a point on an edge: the incidence rule


def test_points_on_segments_is_relative_to_the_edge_and_its_coordinates():
    rng = np.random.default_rng(3)
    for scale, shift in [(1.0, 0.0), (1e-6, 0.0), (1e3, 1e7), (1.0, -1e5)]:
        a = rng.normal(size=(500, 2)) * scale + shift
        b = a + rng.normal(size=(500, 2)) * scale
        t = rng.uniform(0.01, 0.99, size=(500, 1))
        on = a + t * (b - a)  # computed on the edge: within rounding of it
        assert geometry.points_on_segments(a, b, on).all()
        length = np.hypot(*(b - a).T)[:, None]
        normal = np.stack([a[:, 1] - b[:, 1], b[:, 0] - a[:, 0]], 1) / length
        tol = geometry.incidence_tolerance(a, b)[:, None]
        eps = np.finfo(float).eps
        np.testing.assert_allclose(tol[:, 0], 64 * eps * (length[:, 0] + np.abs(np.concatenate([a, b], 1)).max(1)))
        # beyond the tolerance (1e-9 of the edge, or a few rounding units far from the origin) off its line:
        # a different point (a thin cell)
        assert not geometry.points_on_segments(a, b, on + (1e-9 * length + 2 * tol) * normal).any()
        # 1e-12 of the edge or of its coordinates off its line is resolved (the old rule was 1e-10 of the mesh)
        size = np.maximum(length, np.abs(np.concatenate([a, b], 1)).max(1)[:, None])
        assert not geometry.points_on_segments(a, b, on + 1e-12 * size * normal).any()
        # the ends themselves and points beyond them are not inside the edge
        assert not geometry.points_on_segments(a, b, a).any()
        assert not geometry.points_on_segments(a, b, b + 0.01 * (b - a)).any()


def test_a_vertex_of_the_cell_is_never_its_t_junction():
    # vertex 3 lies 1e-14 above cell 0's own bottom edge, which cell 1 shares: a thin but simple cell
    pts = [[0, 0], [2, 0], [2, 1], [1, 1e-14], [0, 1], [0, -1], [2, -1], [5, 0], [6, 0], [6, 1], [5, 1]]
    assert geometry.points_on_segments([pts[0]], [pts[1]], [pts[3]])[0]  # within the incidence tolerance
    alone = PolyMesh(pts, [[0, 1, 2, 3, 4]])  # the edge on the boundary
    assert defects(alone) == [] and alone.is_valid(raise_=True)
    m = PolyMesh(pts, [[0, 1, 2, 3, 4], [5, 6, 1, 0]])  # the edge shared
    assert defects(m) == [] and m.is_valid(raise_=True)
    # with a defect elsewhere (a second piece) every point is searched against every edge: still no T-junction
    apart = PolyMesh(pts, [[0, 1, 2, 3, 4], [5, 6, 1, 0], [7, 8, 9, 10]])
    assert [d.kind for d in defects(apart)] == ["gap"] and defects(apart, allow_holes=True) == []
    # the same point as a vertex of a third cell only, off cell 0's list: a T-junction of cell 0 and 1's edge
    pts2 = [[0, 0], [2, 0], [2, 1], [0, 1], [0, -1], [2, -1], [1, 0.0]]
    m2 = PolyMesh(pts2, [[0, 1, 2, 3], [4, 5, 1, 6, 0]])
    found = defects(m2)
    assert [(d.kind, d.cell, d.point) for d in found] == [("t-junction", 0, 6)]


def test_issue_15_thin_triangle_refined_twice_is_valid():
    import polyrefine as pr

    m = pr.refine(pr.refine(PolyMesh([[0, 0], [1, 0], [0.5, 1e-9]], [[0, 1, 2]]), "mp"), "mp")
    assert m.is_valid(raise_=True)


def _thin(kind, h, apex):
    if kind == "sliver":  # a triangle of height h
        return np.array([[0, 0], [1, 0], [apex, h]])
    return np.array([[0, 0], [1, 0], [1 + 0.1 * apex, h], [0.1 * apex, h]])  # a needle quad of width h


@pytest.mark.parametrize("h", [1e-7, 1e-8, 1e-9])
@pytest.mark.parametrize("kind", ["sliver", "needle"])
def test_thin_cells_refined_twice_by_mp_stay_valid(h, kind):
    """Heights 1e-7..1e-9 of a unit cell, apex inside and outside the base, rotated and shifted: MP twice is valid.

    Each result is also checked by the shapely oracle (no overlap, no gap, no exact T-junction).
    """
    import polyrefine as pr

    for apex in (0.5, 0.3, 0.01, 0.999, 1.7, -0.4):
        for rot, shift in ((0.0, 0.0), (0.7, 0.0), (0.0, 1e3), (2.1, -50.0)):
            rmat = np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])
            p = _thin(kind, h, apex) @ rmat.T + shift
            m = PolyMesh(p, [list(range(len(p)))])
            assert m.is_valid(raise_=True)
            r = pr.refine(pr.refine(m, "mp"), "mp")
            found = defects(r)
            assert found == [], (apex, rot, shift, found[:1])
            # area conserved to the documented tolerance (docs/design.md#area-tolerance): relative, plus half an ulp
            # of the coordinates per unit of boundary length (a 1e-8 sliver at 1e3 loses ~3e-14 absolute)
            tol = area_tolerance(m.areas.sum(), np.abs(p).max(), geometry.perimeter(r.xy, r.offsets).sum())
            assert abs(r.areas.sum() - m.areas.sum()) <= tol, (apex, rot, shift)
            assert _oracle(r, area_rtol=max(1e-6, tol / m.areas.sum())) == (True, ""), (apex, rot, shift)


# ------------------------------------------------------------------ brute force against an O(n^2) shapely oracle


def _oracle(m, allow_holes=False, area_rtol=1e-9):
    """Validity by brute force with shapely: (valid, reason).

    Cells valid (shapely) and counter-clockwise; no two cells overlap (intersection
    areas of every intersecting pair); no used point on the (closed) edge of a cell that does not
    list it (exact GEOS point-segment test, all points against all edges); the union's
    boundary rings simple and pairwise disjoint (no pinch); without ``allow_holes`` the
    union one polygon with exactly ``m.n_holes`` holes.
    """
    import shapely

    polys = m.to_shapely()
    if not shapely.is_valid(polys).all() or np.any(m.areas <= 0):
        return False, "cell"
    i, j = shapely.STRtree(polys).query(polys, predicate="intersects")  # every intersecting pair (i, j)
    i, j = i[i < j], j[i < j]
    if np.any(shapely.area(shapely.intersection(polys[i], polys[j])) > area_rtol * m.areas.sum()):
        return False, "overlap"
    for v, c in _oracle_t_junctions(m):
        return False, f"t-junction {v} {c}"
    union = shapely.union_all(polys)
    if not shapely.is_simple(union.boundary):
        return False, "pinch"
    if not allow_holes and (union.geom_type != "Polygon" or len(union.interiors) != m.n_holes):
        return False, "gap"
    return True, ""


def _oracle_t_junctions(m):
    """Sorted pairs (point, cell): a used point on an edge of a cell that does not list it, all pairs tested.

    On the edge: GEOS's exact point-segment intersection, or (points computed on an
    edge in floating point) a GEOS distance to the segment within the documented
    incidence tolerance ``64 eps (length + max |coordinate|)`` and farther than that
    from both ends.
    """
    import shapely

    p, conn, owner = m.points, m.connectivity, m.cell_index
    a, b = p[conn], p[conn[m.next_index]]
    segs = shapely.linestrings(np.stack([a, b], 1))
    used = np.unique(conn)
    pts = shapely.points(p[used])[:, None]
    tol = 64 * np.finfo(float).eps * (np.hypot(*(b - a).T) + np.abs(np.concatenate([a, b], 1)).max(1))
    near = shapely.distance(pts, segs[None, :]) <= tol
    ends = np.minimum(
        shapely.distance(pts, shapely.points(a)[None, :]), shapely.distance(pts, shapely.points(b)[None, :])
    )
    hit = shapely.intersects(pts, segs[None, :]) | (near & (ends > tol))
    vi, k = np.nonzero(hit)
    pairs = {(int(used[i]), int(owner[j])) for i, j in zip(vi, k) if used[i] not in m.cell(owner[j])}
    return sorted(pairs, key=lambda vc: (vc[1], vc[0]))


def _hanging_grid(n, rng, both=False):
    """n x n unit squares with their edge midpoints (exact); each cell lists each of its midpoints at random.

    ``both=True``: a midpoint is listed by both cells of its edge or by neither (valid).
    Returns the mesh and the expected T-junctions: sorted (point, cell) pairs, a
    midpoint of an interior edge listed by one of its cells only, with the other cell.
    """
    pts = [[i, j] for j in range(n + 1) for i in range(n + 1)]
    mids = {}  # ("h" or "v", i, j) -> point index
    for j in range(n + 1):
        for i in range(n + 1):
            for kind, x, y, ok in (("h", i + 0.5, j, i < n), ("v", i, j + 0.5, j < n)):
                if ok:
                    mids[kind, i, j] = len(pts)
                    pts.append([x, y])
    bits = {key: rng.random(3) < 0.4 for key in mids}
    cells, listed = [], {}
    for j in range(n):
        for i in range(n):
            c = len(cells)
            corners = [j * (n + 1) + i, j * (n + 1) + i + 1, (j + 1) * (n + 1) + i + 1, (j + 1) * (n + 1) + i]
            sides = [("h", i, j), ("v", i + 1, j), ("h", i, j + 1), ("v", i, j)]  # bottom, right, top, left
            verts = []
            for s, (a, key) in enumerate(zip(corners, sides)):
                verts.append(a)
                # the two cells of an edge see it as sides s and s + 2: they draw different bits
                if bits[key][0] if both else bits[key][1 + s // 2]:
                    verts.append(mids[key])
                    listed.setdefault(mids[key], set()).add(c)
            cells.append(verts)
    expected = set()
    for (kind, i, j), mid in mids.items():
        if kind == "h":
            side = [(j - 1) * n + i, j * n + i] if 0 < j < n else []
        else:
            side = [j * n + i - 1, j * n + i] if 0 < i < n else []
        users = listed.get(mid, set())
        if users:
            expected |= {(mid, c) for c in side if c not in users}
    return PolyMesh(np.array(pts, float), cells), sorted(expected, key=lambda vc: (vc[1], vc[0]))


def test_t_junctions_found_are_exactly_the_brute_force_ones():
    """Random hanging nodes on exact grids: the t-junction defects are the oracle's, in (cell, point) order,
    and stay the same after rotating and shifting the coordinates (rounding off the lines)."""
    rng = np.random.default_rng(7)
    total = 0
    for trial in range(12):
        m, expected = _hanging_grid(4 + trial % 3, rng)
        assert _oracle_t_junctions(m) == expected
        found = defects(m)
        got = [(d.point, d.cell) for d in found]
        if expected:
            assert {d.kind for d in found} == {"t-junction"}
            assert got == expected
        else:
            assert found == []
        total += len(expected)
        rot = rng.uniform(0, 2 * np.pi)
        rmat = np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])
        for scale, shift in ((1.0, 0.0), (1e-4, 3e5), (7.0, -1e6)):
            q = PolyMesh(m.points @ rmat.T * scale + shift, (m.connectivity, m.offsets))
            assert [(d.point, d.cell) for d in defects(q)] == got
    assert total > 20  # many T-junctions exercised


def test_listing_midpoints_on_both_sides_is_valid_by_both():
    rng = np.random.default_rng(8)
    for _trial in range(6):
        m, expected = _hanging_grid(5, rng, both=True)
        assert expected == [] and _oracle(m) == (True, "") and defects(m) == []


def _broken(m, rng, how):
    """A copy of mesh ``m`` with one defect of the given kind (it may happen to stay valid)."""
    pts, cells = m.points.copy(), m.cells()
    if how == "moved vertex":
        v = rng.integers(m.n_points)
        pts[v] += rng.normal(scale=rng.choice([0.02, 0.1, 0.3]) * m.h, size=2)
        return PolyMesh(pts, cells)
    if how == "overlapping cell":
        c = rng.integers(m.n_cells)
        poly = m.polygons()[c]
        shrink = rng.choice([0.3, 0.9])
        offset = rng.normal(scale=0.3 * m.diameters[c], size=2) if rng.random() < 0.5 else 0.0
        new = (poly - poly.mean(0)) * shrink + poly.mean(0) + offset
        cells.append(np.arange(len(poly)) + len(pts))
        return PolyMesh(np.concatenate([pts, new]), cells)
    if how == "gap":
        del cells[rng.integers(m.n_cells)]
        return PolyMesh(pts, cells)
    if how == "hanging node":
        inner = np.flatnonzero(m.edge_cells[:, 1] >= 0)
        e = rng.choice(inner)
        a, b = m.edges[e]
        c = m.edge_cells[e, rng.integers(2)]
        cell = list(cells[c])
        k = next(k for k in range(len(cell)) if {cell[k], cell[(k + 1) % len(cell)]} == {a, b})
        cell.insert(k + 1, m.n_points)
        cells[c] = cell
        return PolyMesh(np.concatenate([pts, [0.5 * (pts[a] + pts[b])]]), cells)
    raise ValueError(how)


@pytest.mark.parametrize("how", ["moved vertex", "overlapping cell", "gap", "hanging node"])
def test_verdicts_agree_with_the_brute_force_oracle(how):
    """Random small meshes broken in one way: is_valid agrees with the O(n^2) shapely oracle, holes allowed or not."""
    from polyrefine import meshes

    rng = np.random.default_rng({"moved vertex": 1, "overlapping cell": 2, "gap": 3, "hanging node": 4}[how])
    base = [
        meshes.voronoi(20, rng=1),
        meshes.voronoi(35, rng=2),
        meshes.nonconvex(3),
        meshes.triangles(3),
        _hanging_grid(4, np.random.default_rng(0), both=True)[0],
    ]
    outcomes = set()
    for trial in range(60):
        m = _broken(base[trial % len(base)], rng, how)
        for holes in (False, True):
            expect, reason = _oracle(m, allow_holes=holes)
            got = defects(m, allow_holes=holes)
            assert (got == []) == expect, f"trial {trial} holes={holes}: oracle {expect} {reason}, got {got[:1]}"
            outcomes.add(expect)
        for declared in (1, 2):  # the same cells declaring holes: valid exactly with that many
            expect_h, reason = _oracle(m.with_holes(declared))
            got_h = defects(m.with_holes(declared))
            assert (got_h == []) == expect_h, (
                f"trial {trial} n_holes={declared}: oracle {expect_h} {reason}, got {got_h[:1]}"
            )
        if how == "hanging node":
            # the new point (the last) lies on the edge of the cell that does not list it
            assert got[0].kind == "t-junction" and got[0].point == m.n_points - 1
    assert outcomes == ({False} if how in ("overlapping cell", "hanging node") else {True, False})


def test_holed_domain_meshes_broken_agree_with_the_oracle():
    """Meshes of the square with a hole, broken (a vertex moved, a cell removed, inside or at the boundary):
    each declared hole count judged as the shapely oracle judges it."""
    from polyrefine import meshes

    rng = np.random.default_rng(7)
    base = [meshes.voronoi(100, rng=r, domain="square-with-hole") for r in range(3)]
    verdicts = set()
    for trial in range(24):
        m = base[trial % 3]
        if trial % 3 == 0:
            m = _broken(m, rng, "moved vertex")
        else:
            on_bnd = np.bincount(m.cell_index, weights=np.isin(m.connectivity, m.boundary_points), minlength=m.n_cells)
            pool = np.flatnonzero((on_bnd > 0) == (trial % 3 == 1))  # a cell at the boundary, or one inside
            c = rng.choice(pool)
            m = PolyMesh(m.points, [x for i, x in enumerate(m.cells()) if i != c])
        for declared in (0, 1, 2):
            d = m.with_holes(declared)
            expect, reason = _oracle(d)
            got = defects(d)
            assert (got == []) == expect, f"trial {trial} n_holes={declared}: oracle {expect} {reason}, got {got[:1]}"
            verdicts.add((declared, expect))
    assert {(1, True), (2, True), (0, False), (1, False), (2, False)} <= verdicts


def test_valid_random_meshes_pass_the_certificate_and_the_oracle():
    from polyrefine import meshes

    for m in [meshes.voronoi(60, rng=r) for r in range(4)] + [
        meshes.nonconvex(4),
        meshes.triangles(4, "alternate"),
        meshes.smoothed_voronoi(40, rng=0, iterations=5),
    ]:
        assert _oracle(m) == (True, "") and defects(m) == []


# ------------------------------------------------------------------ 10^5 cells: no size cap on any check


def _big():
    from polyrefine import meshes

    return meshes.triangles(224)  # 100 352 cells


@pytest.mark.slow
def test_large_mesh_checked_in_full():
    m = _big()
    assert m.n_cells > 100_000 and defects(m) == [] and defects(m, allow_holes=True) == []
    pts, conn, off = m.points, m.connectivity, m.offsets
    # a small triangle inside cell 70000 (holes allowed: only a covering test can tell; there was a union cap of 5000)
    c = 70000
    tri = pts[conn[off[c] : off[c + 1]]]
    inner = (tri - tri.mean(0)) * 0.5 + tri.mean(0)
    q = PolyMesh(
        np.concatenate([pts, inner]), (np.concatenate([conn, len(pts) + np.arange(3)]), np.append(off, off[-1] + 3))
    )
    found = defects(q, allow_holes=True)
    assert [d.kind for d in found] == ["area-overlap"]
    assert defects(q)[0].kind == "gap"
    # a cell removed inside: a hole
    keep = np.ones(m.n_cells, dtype=bool)
    keep[50000] = False
    cells = np.split(conn, off[1:-1])
    h = PolyMesh(pts, [cells[i] for i in np.flatnonzero(keep)])
    assert defects(h)[0].kind == "gap" and defects(h, allow_holes=True) == []
    # a hanging node on the diagonal of square 30000 listed by one of its two triangles only
    a, b = 2 * 30000, 2 * 30000 + 1
    ta = conn[off[a] : off[a + 1]]  # [ll, lr, ur]: the diagonal is ur -> ll
    mid = 0.5 * (pts[ta[0]] + pts[ta[2]])
    cells[a] = np.array([ta[0], ta[1], ta[2], len(pts)])
    t = PolyMesh(np.concatenate([pts, [mid]]), cells)
    found = defects(t)
    assert [(d.kind, d.cell, d.point) for d in found] == [("t-junction", b, len(pts))]


# ------------------------------------------------------------------ the speed-ups keep results identical


def _is_simple_reference(xy, rag):
    """geometry.is_simple before the convex certificate and the orientation matrix (all pairs of edges)."""
    out = np.ones(rag.n, dtype=bool)
    for k, ids, idx in rag.by_size():
        if k < 3:
            out[ids] = False
            continue
        i, j = np.triu_indices(k, 1)
        adjacent = (j == i + 1) | ((i == 0) & (j == k - 1))
        i, j = i[~adjacent], j[~adjacent]
        p = xy[idx]
        q = np.roll(p, -1, axis=1)
        hit = np.zeros(len(p), dtype=bool)
        if len(i):
            hit |= geometry.segments_intersect(p[:, i], q[:, i], p[:, j], q[:, j]).any(axis=1)
        a = q - p
        b = np.roll(a, -1, axis=1)
        cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
        hit |= ((cross == 0) & ((a * b).sum(-1) < 0)).any(axis=1)
        hit |= (a == 0).all(-1).any(axis=1)
        out[ids] = ~hit
    return out


def test_is_simple_matches_the_all_pairs_reference():
    """Random polygons (integer grids with touching and collinear vertices, rotated grids, slivers, stars,
    convex polygons perturbed by rounding, NaN): the same verdict, certified convex cells included."""
    from polyrefine.geometry import _certified_convex
    from polyrefine.ragged import Ragged

    rng = np.random.default_rng(11)
    certified = 0
    for trial in range(24):
        n, mode = 3000, trial % 8
        if mode < 4:
            rag = Ragged.from_sizes(rng.integers(2, 11, size=n))
            xy = {
                0: lambda: rng.integers(0, 4, size=(rag.n_idx, 2)).astype(float),
                1: lambda: rng.normal(size=(rag.n_idx, 2)),
                2: lambda: (rng.integers(0, 5, size=(rag.n_idx, 2)) @ np.array([[0.8, -0.6], [0.6, 0.8]])) * 1e3 + 1e5,
                3: lambda: np.where(rng.random((rag.n_idx, 1)) < 0.01, np.nan, rng.integers(0, 3, size=(rag.n_idx, 2))),
            }[mode]()
        else:
            k = int(rng.integers(3, 13))
            rag = Ragged.from_sizes(np.full(n, k))
            t = np.sort(rng.random((n, k)) * 2 * np.pi, axis=1)
            p = np.stack([np.cos(t), np.sin(t)], -1)
            if mode == 5:
                p[..., 1] *= 10.0 ** rng.integers(-17, -4, size=(n, 1))  # slivers
            elif mode == 6:
                p = p[:, (np.arange(k) * 2) % k] if k % 2 else p + rng.normal(size=p.shape) * 1e-15  # stars
            elif mode == 7:
                p = np.round(p * rng.integers(1, 6), 0) / 7 * 1e-9 + 3e2  # coarse grid: collinear, repeated
            xy = p.reshape(-1, 2)
        assert np.array_equal(geometry.is_simple(xy, rag), _is_simple_reference(xy, rag))
        cert = _certified_convex(xy, rag)
        assert not (cert & ~_is_simple_reference(xy, rag)).any()
        certified += cert.sum()
    assert certified > 5000


def test_close_pairs_are_the_kd_tree_pairs():
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(12)
    grid = np.stack(np.meshgrid(np.arange(30.0), np.arange(30.0)), -1).reshape(-1, 2) / 29
    for pts, r in [
        (rng.random((3000, 2)), 1e-12),
        (np.concatenate([grid, grid[::7] + 1e-13, grid[::11] + [3e-13, 0]]), 1e-12),  # aligned points, duplicates
        (np.concatenate([grid, grid[:50] + rng.normal(size=(50, 2)) * 2e-3]), 5e-3),  # larger radius, clusters
        (rng.random((500, 2)) * 1e-3 + 1e8, 1e-12 * 1e-3),
        (np.zeros((5, 2)), 0.0),
    ]:
        want = cKDTree(pts).query_pairs(r, output_type="ndarray")
        want = want[np.lexsort((want[:, 1], want[:, 0]))] if len(want) else want.reshape(0, 2)
        got = geometry.close_pairs(pts, r)
        assert np.array_equal(got, want)


def test_nested_holes_and_islands():
    """An island in a hole of an island in a hole: valid with holes allowed (winding 1, 0, 1, 0 outwards-in);
    flipping the island into the cells around it is an overlap whose message gives the shapely union area."""
    import re

    import shapely

    def square(lo, hi):
        return np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi]], float)

    def ring(outer, inner):  # four quads between two concentric squares
        o, i = square(*outer), square(*inner)
        return [np.array([o[k], o[(k + 1) % 4], i[(k + 1) % 4], i[k]]) for k in range(4)]

    polys = ring((0, 10), (2, 8)) + ring((3, 7), (4, 6)) + [square(4.5, 5.5)]
    m = PolyMesh.from_polygons(polys)
    assert _oracle(m, allow_holes=True) == (True, "") and defects(m, allow_holes=True) == []
    assert [d.kind for d in defects(m)] == ["gap"]
    # a small square inside a quad of the outer ring: covered twice
    bad = PolyMesh.from_polygons(polys + [square(0.5, 1.5) + [3, 0]])
    found = defects(bad, allow_holes=True)
    assert [d.kind for d in found] == ["area-overlap"]
    total, union = map(
        float, re.search(r"areas ([\d.e+-]+) exceeds the area of their union ([\d.e+-]+)", found[0].message).groups()
    )
    assert total == pytest.approx(bad.areas.sum(), rel=1e-12)
    assert union == pytest.approx(shapely.union_all(bad.to_shapely()).area, rel=1e-12)


# ../shared relative to the repository root (CI's layout); POLYREFINE_REAL_MESHES overrides it for a checkout elsewhere
REAL = Path(
    os.environ.get("POLYREFINE_REAL_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes" / "real")
)


@pytest.mark.slow
@pytest.mark.skipif(not REAL.is_dir(), reason=f"third-party meshes not found at {REAL} (they live in ../shared)")
def test_real_meshes_agree_with_the_oracle():
    """The community benchmark meshes (non-convex, many-vertex, hanging-node cells) are valid for both checks,
    and lose validity for both when a cell is removed (holes not allowed) or a vertex is moved."""
    from polyrefine import io

    files = sorted(REAL.glob("*.npz"))
    assert files
    rng = np.random.default_rng(13)
    for k, f in enumerate(files):
        m = io.read(f, validate=False)
        assert defects(m) == [], f.name
        if m.n_cells > 300:
            continue
        assert _oracle(m) == (True, ""), f.name
        q = _broken(m, rng, ("gap", "moved vertex")[k % 2])
        for holes in (False, True):
            assert (defects(q, allow_holes=holes) == []) == _oracle(q, allow_holes=holes)[0], (f.name, holes)
