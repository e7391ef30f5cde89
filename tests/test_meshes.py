"""Mesh generators: sizes, validity, determinism, Voronoi against shapely, Lloyd, edge collapse, CLI."""

import numpy as np
import pytest
import shapely

from polyrefine import geometry, meshes
from polyrefine.cli import main
from polyrefine.mesh import PolyMesh

CORNERS = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)


def same(a, b):
    return (
        np.array_equal(a.points, b.points)
        and np.array_equal(a.connectivity, b.connectivity)
        and np.array_equal(a.offsets, b.offsets)
    )


def on_square_boundary(p):
    return np.min(np.abs(np.concatenate([p, 1 - p], axis=1)), axis=1) == 0


def assert_tiles_unit_square(m):
    assert m.is_valid(raise_=True)
    assert m.areas.sum() == pytest.approx(1.0, abs=1e-13)
    assert np.all(on_square_boundary(m.points[m.boundary_points]))
    for c in CORNERS:
        assert np.any(np.all(m.points == c, axis=1)), f"corner {c} missing"
    assert np.all((m.points >= 0) & (m.points <= 1))


# ------------------------------------------------------------------ triangles


@pytest.mark.parametrize("diagonal", ["/", "\\", "alternate"])
@pytest.mark.parametrize("n", [1, 4, 7])
def test_triangles(n, diagonal):
    m = meshes.triangles(n, diagonal=diagonal)
    assert m.n_cells == 2 * n * n and m.n_points == (n + 1) ** 2
    assert np.all(m.cell_sizes == 3)
    np.testing.assert_allclose(m.areas, 1 / (2 * n * n), rtol=1e-12)
    assert m.n_edges == 2 * n * (n + 1) + n * n
    assert_tiles_unit_square(m)


def test_triangles_diagonal_direction():
    pts = meshes.triangles(1).polygons()
    assert {tuple(map(tuple, p)) for p in pts} == {((0, 0), (1, 0), (1, 1)), ((0, 0), (1, 1), (0, 1))}
    d = meshes.triangles(1, diagonal="\\")
    assert not any(np.array_equal(e, [0, 3]) or np.array_equal(e, [3, 0]) for e in d.edges)


@pytest.mark.parametrize("bad", [0, -2, 2.5, "4", True])
def test_triangles_bad_n(bad):
    with pytest.raises(ValueError, match="n must"):
        meshes.triangles(bad)


def test_triangles_bad_diagonal():
    with pytest.raises(ValueError, match="diagonal"):
        meshes.triangles(2, diagonal="x")


# ------------------------------------------------------------------ non-convex


@pytest.mark.parametrize("n, rows", [(1, 2), (3, 4), (3, 5), (6, 8), (10, 10)])
def test_nonconvex_counts_and_validity(n, rows):
    m = meshes.nonconvex(n, rows=rows)
    assert m.n_cells == n * rows + (rows + 1) // 2
    assert_tiles_unit_square(m)
    convex = geometry.is_convex(m)
    touches_side = np.zeros(m.n_cells, dtype=bool)
    x = m.points[m.connectivity, 0]
    side = (x == 0) | (x == 1)
    touches_side[m.cell_index[side]] = True
    if rows % 2 == 0:
        # every cell not touching the left/right sides is non-convex
        assert not np.any(convex & ~touches_side)
    interior = np.ones(m.n_cells, dtype=bool)
    interior[m.edge_cells[m.boundary_edges, 0]] = False
    assert not np.any(convex & interior)
    assert np.any(~convex)


def test_nonconvex_paper_shape():
    m = meshes.nonconvex(3, rows=4)
    assert m.n_cells == 14
    convex = geometry.is_convex(m)
    assert int((~convex).sum()) == 10  # the 4 convex cells are the half cells on the sides
    ang = geometry.interior_angles(m)
    reflex = np.bincount(m.cell_index, weights=(ang > np.pi + 1e-9).astype(float), minlength=m.n_cells)
    assert np.array_equal(reflex > 0, ~convex)
    assert m.cell_sizes.max() == 6
    # the default is n + 1 layers
    assert same(meshes.nonconvex(3), m)


@pytest.mark.parametrize(
    "kwargs", [{"n": 0}, {"n": 3, "rows": 1}, {"n": 3, "amplitude": 1.0}, {"n": 3, "amplitude": 0}]
)
def test_nonconvex_bad_arguments(kwargs):
    with pytest.raises(ValueError):
        meshes.nonconvex(**kwargs)


# ------------------------------------------------------------------ Voronoi


@pytest.mark.parametrize("n", [2, 3, 9, 50, 500])
def test_voronoi_valid_convex(n):
    m = meshes.voronoi(n, rng=n)
    assert m.n_cells == n
    assert_tiles_unit_square(m)
    assert np.all(geometry.is_convex(m))


def test_voronoi_matches_shapely():
    """Cell i is the Voronoi cell of the i-th seed clipped to the square (areas and centroids)."""
    n = 300
    seeds = meshes._seeds(n, np.random.default_rng(5))
    m = meshes.voronoi(n, rng=5)
    box = shapely.box(0, 0, 1, 1)
    cells = shapely.voronoi_polygons(shapely.MultiPoint(seeds), extend_to=box, ordered=True).geoms
    ref = [c.intersection(box) for c in cells]
    np.testing.assert_allclose(m.areas, [r.area for r in ref], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(m.centroids, [[r.centroid.x, r.centroid.y] for r in ref], atol=1e-9)
    # each cell contains its seed
    assert np.all(geometry.points_in_polygons(seeds, m))


def test_voronoi_widens_the_mirror_band():
    """Seeds crowded near one side leave big cells: mirroring a narrow band is not enough."""
    rng = np.random.default_rng(0)
    seeds = np.concatenate([rng.random((200, 2)) * [0.05, 1.0] + [0.001, 0], [[0.9, 0.5], [0.7, 0.1]]])
    m = meshes._voronoi_mesh(seeds, 0.0)
    assert_tiles_unit_square(m)
    box = shapely.box(0, 0, 1, 1)
    cells = shapely.voronoi_polygons(shapely.MultiPoint(seeds), extend_to=box, ordered=True).geoms
    np.testing.assert_allclose(m.areas, [c.intersection(box).area for c in cells], rtol=1e-9, atol=1e-13)


def test_voronoi_cocircular_seeds():
    """A regular lattice of seeds: every Voronoi vertex is degenerate (4 cocircular seeds)."""
    t = (np.arange(5) + 0.5) / 5
    x, y = np.meshgrid(t, t)
    seeds = np.stack([x.ravel(), y.ravel()], 1)
    m = meshes._voronoi_mesh(seeds, 0.0)
    assert_tiles_unit_square(m)
    assert np.all(m.cell_sizes == 4) and m.n_points == 36
    np.testing.assert_allclose(m.areas, 1 / 25, rtol=1e-12)


def test_voronoi_deterministic():
    a = meshes.voronoi(100, rng=42)
    b = meshes.voronoi(100, rng=np.random.default_rng(42))
    assert same(a, b)
    assert not same(a, meshes.voronoi(100, rng=43))


@pytest.mark.parametrize("bad", [1, 0, 3.0, None])
def test_voronoi_bad_count(bad):
    with pytest.raises(ValueError, match="n_cells"):
        meshes.voronoi(bad)


def test_voronoi_moderately_large_is_valid():
    m = meshes.voronoi(10_000, rng=7)
    assert m.n_cells == 10_000
    assert m.is_valid(raise_=True)
    assert m.areas.sum() == pytest.approx(1.0, abs=1e-12)


# ------------------------------------------------------------------ Lloyd


def test_lloyd_error_closed_form():
    n = 16
    areas = np.full(n, 1 / n)
    seeds = np.random.default_rng(0).random((n, 2))
    d = 1e-3
    assert meshes.lloyd_error(areas, seeds, seeds + [d, 0]) == pytest.approx(d * np.sqrt(n), rel=1e-12)
    # scale invariant: a square of side 10 with displacements scaled by 10 gives the same error
    assert meshes.lloyd_error(100 * areas, 10 * seeds, 10 * seeds + [10 * d, 0]) == pytest.approx(d * np.sqrt(n))
    assert meshes.lloyd_error(areas, seeds, seeds) == 0


def test_smoothed_voronoi_converges_and_is_centroidal():
    m, info = meshes.smoothed_voronoi(30, rng=3, iterations=500, tol=1e-4, collapse=0.0, return_info=True)
    assert info["converged"] and info["errors"][-1] < 1e-4
    assert info["iterations"] == len(info["errors"]) - 1
    assert info["errors"][-1] < 0.05 * info["errors"][0]
    assert m.n_cells == 30
    assert_tiles_unit_square(m)
    # centroidal: the Voronoi diagram of the cells' centroids is (nearly) the same mesh
    again = meshes._voronoi_mesh(m.centroids, 0.0)
    np.testing.assert_allclose(again.areas, m.areas, atol=2e-3 / 30)


def test_smoothed_voronoi_more_uniform_than_voronoi():
    raw = meshes.voronoi(200, rng=11)
    smooth = meshes.smoothed_voronoi(200, rng=11, iterations=50)
    cv = lambda a: a.std() / a.mean()  # noqa: E731
    assert cv(smooth.areas) < 0.3 * cv(raw.areas)
    e = smooth.edge_lengths
    assert e.min() / e.mean() > 0.05 and e.min() / e.mean() > 3 * raw.edge_lengths.min() / raw.edge_lengths.mean()
    assert_tiles_unit_square(smooth)


def test_smoothed_voronoi_iterations_limit_and_zero():
    m0 = meshes.smoothed_voronoi(40, rng=1, iterations=0, collapse=0.0)
    assert same(m0, meshes.voronoi(40, rng=1))
    _, info = meshes.smoothed_voronoi(40, rng=1, iterations=3, tol=0.0, return_info=True)
    assert info["iterations"] == 3 and len(info["errors"]) == 4 and not info["converged"]
    assert all(b < a for a, b in zip(info["errors"], info["errors"][1:]))


def test_smoothed_voronoi_deterministic():
    assert same(meshes.smoothed_voronoi(25, rng=9, iterations=20), meshes.smoothed_voronoi(25, rng=9, iterations=20))


@pytest.mark.parametrize("kwargs", [{"iterations": -1}, {"iterations": 2.5}, {"tol": -1}, {"collapse": np.nan}])
def test_smoothed_voronoi_bad_arguments(kwargs):
    with pytest.raises(ValueError):
        meshes.smoothed_voronoi(10, **kwargs)


# ------------------------------------------------------------------ edge collapse


def test_collapse_removes_short_edges_and_keeps_the_square():
    raw = meshes.voronoi(400, rng=2)
    frac = 0.2
    out = meshes.collapse_short_edges(raw, fraction=frac)
    assert out.n_cells == raw.n_cells and out.n_points < raw.n_points
    assert_tiles_unit_square(out)

    def n_short(m):
        ec = m.edge_cells
        a = np.where(ec[:, 1] >= 0, np.minimum(m.areas[ec[:, 0]], m.areas[ec[:, 1]]), m.areas[ec[:, 0]])
        return int((m.edge_lengths < frac * np.sqrt(a)).sum())

    assert n_short(out) < 0.2 * n_short(raw)
    assert n_short(raw) > 20


def test_collapse_interior_edge_to_boundary():
    eps = 1e-3
    pts = [[0, 0], [0.5, 0], [1, 0], [1, 1], [0.5, 1], [0, 1], [0.5, 1 - eps]]
    m = PolyMesh(pts, [[0, 1, 6, 4, 5], [1, 2, 3, 4, 6]])
    assert m.is_valid(raise_=True)
    out = meshes.collapse_short_edges(m, fraction=0.0, min_length=2 * eps)
    assert out.n_points == 6 and out.cell_sizes.tolist() == [4, 4]
    assert out.is_valid(raise_=True)
    np.testing.assert_allclose(out.areas, [0.5, 0.5])


def test_collapse_interior_edge_to_midpoint():
    # four quads around a short vertical interior edge from (0.5, 0.5 - e) to (0.5, 0.5 + e)
    e = 1e-3
    pts = [[0, 0], [0.5, 0], [1, 0], [0, 0.5], [1, 0.5], [0, 1], [0.5, 1], [1, 1], [0.5, 0.5 - e], [0.5, 0.5 + e]]
    cells = [[0, 1, 8, 3], [1, 2, 4, 8], [8, 4, 7, 6, 9], [3, 8, 9, 6, 5]]
    m = PolyMesh(pts, cells)
    assert m.is_valid(raise_=True)
    out = meshes.collapse_short_edges(m, min_length=3 * e, fraction=0.0)
    assert out.n_points == 9 and out.is_valid(raise_=True)
    assert np.any(np.all(out.points == [0.5, 0.5], axis=1))
    np.testing.assert_allclose(out.areas, 0.25, rtol=1e-12)


def test_collapse_never_breaks_a_mesh():
    """On triangles every collapse would kill a cell: nothing may change."""
    m = meshes.triangles(3)
    out = meshes.collapse_short_edges(m, fraction=10.0)
    assert out is m


def test_collapse_keeps_corners_and_boundary():
    m = meshes.nonconvex(4, rows=4)
    out = meshes.collapse_short_edges(m, fraction=1.0)
    assert_tiles_unit_square(out)
    assert out.n_cells == m.n_cells


# ------------------------------------------------------------------ paper meshes and registry


def test_paper_meshes():
    d = meshes.paper_meshes()
    assert list(d) == ["triangles", "voronoi", "smoothed_voronoi", "nonconvex"]
    counts = {k: v.n_cells for k, v in d.items()}
    assert counts == {"triangles": 32, "voronoi": 9, "smoothed_voronoi": 10, "nonconvex": 14}
    for m in d.values():
        assert_tiles_unit_square(m)
    again = meshes.paper_meshes()
    assert all(same(d[k], again[k]) for k in d)
    # no tiny edges in the paper's random grids
    for k in ("voronoi", "smoothed_voronoi"):
        assert d[k].edge_lengths.min() > 0.05 * d[k].edge_lengths.max()


def test_paper_adaptive_meshes():
    d = meshes.paper_adaptive_meshes()
    assert {k: v.n_cells for k, v in d.items()} == {
        "triangles": 128,
        "voronoi": 36,
        "smoothed_voronoi": 40,
        "nonconvex": 52,
    }
    coarse = meshes.paper_meshes()
    for k, m in d.items():
        assert_tiles_unit_square(m)
        assert 3.5 <= m.n_cells / coarse[k].n_cells <= 4.0


def test_registry_and_generate():
    assert {"triangles", "voronoi", "smoothed-voronoi", "smoothed_voronoi", "nonconvex"} <= set(meshes.GENERATORS)
    paper = meshes.paper_meshes()
    assert same(meshes.generate("triangles"), paper["triangles"])
    assert same(meshes.generate("voronoi"), paper["voronoi"])
    assert same(meshes.generate("smoothed-voronoi"), paper["smoothed_voronoi"])
    assert same(meshes.generate("nonconvex"), paper["nonconvex"])
    assert meshes.generate("voronoi", 30, rng=1).n_cells == 30
    assert meshes.generate("triangles", 3).n_cells == 18
    assert meshes.generate("nonconvex", 2).n_cells == 2 * 3 + 2


@pytest.mark.parametrize("name", ["triangles", "voronoi", "smoothed-voronoi", "nonconvex"])
def test_every_generator_valid_and_deterministic(name):
    n = {"triangles": 5, "voronoi": 70, "smoothed-voronoi": 70, "nonconvex": 5}[name]
    a = meshes.generate(name, n, rng=123)
    b = meshes.generate(name, n, rng=123)
    assert same(a, b)
    assert_tiles_unit_square(a)


def test_generate_unknown_name_lists_valid_ones():
    with pytest.raises(ValueError, match=r"unknown mesh generator 'hexagons'.*nonconvex.*triangles.*voronoi"):
        meshes.generate("hexagons")
    with pytest.raises(ValueError, match="unknown"):
        meshes.generate(None)


# ------------------------------------------------------------------ CLI


@pytest.mark.parametrize(
    "kind, n, cells", [("triangles", 3, 18), ("voronoi", 40, 40), ("smoothed-voronoi", 12, 12), ("nonconvex", 2, 8)]
)
def test_cli_mesh_round_trip(tmp_path, capsys, kind, n, cells):
    from polyrefine import io

    out = tmp_path / "m.vtu"
    assert main(["mesh", kind, "-n", str(n), "--seed", "4", "-o", str(out)]) == 0
    assert f"{cells} cells" in capsys.readouterr().out
    m = io.read(out)
    assert m.n_cells == cells and m.is_valid()
    assert m.areas.sum() == pytest.approx(1.0, abs=1e-12)


def test_cli_mesh_default_is_paper_mesh(tmp_path):
    from polyrefine import io

    out = tmp_path / "p.npz"
    assert main(["mesh", "voronoi", "-o", str(out)]) == 0
    m = io.read(out)
    ref = meshes.paper_meshes()["voronoi"]
    np.testing.assert_allclose(m.points, ref.points)
    assert np.array_equal(m.connectivity, ref.connectivity)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["mesh", "voronoi", "-n", "1"], "n_cells must be at least 2"),
        (["mesh", "triangles", "-n", "0"], "n must be at least 1"),
        (["mesh", "voronoi", "-n", "5", "-o", "{tmp}/m.txt"], "extension"),
        (["mesh", "voronoi", "-n", "5", "-o", "{tmp}/missing/m.vtu"], "does not exist"),
    ],
)
def test_cli_mesh_bad_input(tmp_path, capsys, argv, message):
    if "-o" not in argv:
        argv = argv + ["-o", "{tmp}/m.vtu"]
    argv = [a.format(tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_cli_mesh_unknown_kind(tmp_path, capsys):
    assert main(["mesh", "hexagons", "-o", str(tmp_path / "m.vtu")]) == 2
    assert "invalid choice" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_collapse_keeps_the_declared_holes():
    m = meshes.voronoi(150, rng=4, domain="square-with-hole")
    c = meshes.collapse_short_edges(m, fraction=0.3)
    assert c is not m and c.n_edges < m.n_edges  # something was collapsed
    assert c.n_holes == 1 and c.is_valid(raise_=True)
    assert abs(c.areas.sum() - 0.75) < 1e-12
