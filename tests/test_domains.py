"""Meshes of polygonal domains: exact boundaries, validity with their declared holes, and the solvers on them."""

import numpy as np
import pytest
import shapely

import polyrefine as pr
from polyrefine import meshes
from polyrefine.errors import InputError
from polyrefine.problems import Problem

# a non-convex user polygon with a triangular hole and slanted edges
ARROW = shapely.Polygon(
    [(0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (1.0, 0.4), (0.0, 1.0)],
    [[(0.3, 0.2), (0.5, 0.5), (0.6, 0.2)]],
)

GENS = {
    "triangles": lambda d: meshes.triangles(8, domain=d),
    "triangles-delaunay": lambda d: meshes.triangles(7, domain=d),  # not a union of grid squares
    "voronoi": lambda d: meshes.voronoi(120, rng=5, domain=d),
    "smoothed_voronoi": lambda d: meshes.smoothed_voronoi(120, rng=5, iterations=30, domain=d),
}


def _check_exact_boundary(mesh, poly):
    """Valid tiling of ``poly``, declaring its holes; corners are vertices; boundary vertices on its edges; loops = rings."""
    assert mesh.n_holes == len(poly.interiors) == pr.validation.count_holes(mesh)
    assert mesh.is_valid(raise_=True)
    assert abs(mesh.areas.sum() - poly.area) < 1e-12 * poly.area
    b = mesh.points[mesh.boundary_points]
    scale = max(poly.bounds[2] - poly.bounds[0], poly.bounds[3] - poly.bounds[1])
    assert shapely.distance(shapely.points(b), poly.boundary).max() < 1e-13 * scale
    corners = meshes._domain_corners(poly)
    d = np.linalg.norm(mesh.points[None, :, :] - corners[:, None, :], axis=2).min(axis=1)
    np.testing.assert_array_equal(d, 0.0)  # every domain vertex is exactly a mesh vertex
    # the union of the cells is the domain
    union = shapely.union_all(shapely.polygons([shapely.linearrings(p) for p in mesh.polygons()]))
    assert shapely.symmetric_difference(union, poly).area < 1e-12 * poly.area
    # one boundary loop per ring of the domain: each boundary vertex has one outgoing boundary edge,
    # so the loops are the components of the boundary graph
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    e = mesh.edges[mesh.boundary_edges]
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(mesh.n_points,) * 2)
    n_comp, lab = connected_components(g, directed=False)
    assert len(np.unique(lab[mesh.boundary_points])) == 1 + len(poly.interiors)


def test_domain_polygons():
    sq, ls, sh = meshes.domain("square"), meshes.domain("lshape"), meshes.domain("square-with-hole")
    assert sq.area == 1.0 and sq.bounds == (0.0, 0.0, 1.0, 1.0)
    assert ls.area == 3.0 and ls.bounds == (-1.0, -1.0, 1.0, 1.0)
    assert not ls.contains(shapely.Point(0.5, -0.5)) and ls.contains(shapely.Point(-0.5, -0.5))
    assert sh.area == 0.75 and len(sh.interiors) == 1
    assert not sh.contains(shapely.Point(0.5, 0.5))
    assert meshes.domain() == sq and meshes.domain("square_with_hole").equals(sh) and meshes.domain("l-shape") == ls
    for p in (sq, ls, sh):
        assert p.is_valid and p.exterior.is_ccw
    assert set(meshes.DOMAINS) == {"square", "lshape", "square-with-hole"}


def test_unknown_or_bad_domain_raises_input_error():
    with pytest.raises(InputError, match="lshape"):
        meshes.domain("circle")
    with pytest.raises(InputError, match="shapely Polygon"):
        meshes.voronoi(10, rng=0, domain=[(0, 0), (1, 0), (0, 1)])
    bowtie = shapely.Polygon([(0, 0), (1, 1), (1, 0), (0, 1)])
    with pytest.raises(InputError, match="valid"):
        meshes.triangles(4, domain=bowtie)
    with pytest.raises(InputError, match="unit square only"):
        meshes.generate("nonconvex", domain="lshape")
    with pytest.raises(InputError, match="re-entrant corners"):
        meshes.voronoi(8, rng=0, domain="square-with-hole")  # 4 reflex corners take 8 seeds


@pytest.mark.parametrize("dom", ["lshape", "square-with-hole", "arrow"])
@pytest.mark.parametrize("gen", list(GENS))
def test_meshes_of_domains_are_valid_with_exact_boundary(gen, dom):
    poly = ARROW if dom == "arrow" else meshes.domain(dom)
    mesh = GENS[gen](poly if dom == "arrow" else dom)
    _check_exact_boundary(mesh, poly)
    if gen.startswith("voronoi") or gen.startswith("smoothed"):
        assert mesh.n_cells >= 120  # one cell per seed, plus the pieces of cells the domain splits


def test_square_default_is_unchanged():
    """domain="square", the unit square as a polygon and no domain give the same meshes."""
    box = shapely.Polygon([(0, 0), (1, 0), (1, 1), (0, 1)])
    for make in (
        lambda **k: meshes.triangles(5, **k),
        lambda **k: meshes.voronoi(60, rng=3, **k),
        lambda **k: meshes.smoothed_voronoi(30, rng=3, iterations=10, **k),
    ):
        ref = make()
        for d in ("square", box, shapely.box(0, 0, 1, 1, ccw=False)):
            m = make(domain=d)
            np.testing.assert_array_equal(m.points, ref.points)
            np.testing.assert_array_equal(m.connectivity, ref.connectivity)
            np.testing.assert_array_equal(m.offsets, ref.offsets)


def test_structured_triangles_on_lshape_and_hole():
    m = meshes.triangles(4, domain="lshape")
    assert m.n_cells == 24 and m.n_points == 21  # 12 of the 16 squares, 25 - 4 grid points
    grid = np.arange(-1.0, 1.0 + 1e-12, 0.5)
    assert np.isin(m.points, grid).all()  # the grid points exactly
    h = meshes.triangles(8, domain="square-with-hole")
    assert h.n_cells == 2 * (64 - 16)
    np.testing.assert_allclose(h.areas, 1 / 128, rtol=1e-14)
    # an odd n does not fit the L-shape's grid: Delaunay of boundary samples and grid points
    d = meshes.triangles(5, domain="lshape")
    _check_exact_boundary(d, meshes.domain("lshape"))
    assert d.edge_lengths.max() <= 2 * (2 / 5)  # no long edges: h = 2 / 5


def test_voronoi_cells_do_not_wrap_reentrant_corners():
    """At a reflex corner of the domain no cell has a reflex angle (the corner lies on a Voronoi edge)."""
    for dom in ("lshape", "square-with-hole"):
        poly = meshes.domain(dom)
        corners, _, _ = meshes._reflex_corners(poly)
        assert len(corners) == (1 if dom == "lshape" else 4)
        smooth = meshes.smoothed_voronoi(200, rng=1, iterations=20, domain=dom)
        for m in (meshes.voronoi(200, rng=1, domain=dom), smooth):
            ang = pr.geometry.interior_angles(m.points[m.connectivity], m.offsets)
            is_corner = (np.abs(m.points[:, None] - corners[None]).sum(2) == 0).any(1)
            at = np.isin(m.connectivity, np.flatnonzero(is_corner))
            assert at.sum() >= 2 * len(corners)
            assert ang[at].max() < np.pi


def test_mesh_cli_domain(tmp_path):
    from polyrefine.cli import main

    out = tmp_path / "m.vtu"
    assert main(["mesh", "voronoi", "-n", "300", "--seed", "2", "--domain", "lshape", "-o", str(out)]) == 0
    mesh = pr.io.read(out)
    assert mesh.n_cells >= 300 and abs(mesh.areas.sum() - 3.0) < 1e-12
    out2 = tmp_path / "h.vtu"
    assert main(["mesh", "triangles", "-n", "8", "--domain", "square-with-hole", "-o", str(out2)]) == 0
    holed = pr.io.read(out2)  # the file's boundary declares its hole
    assert holed.n_cells == 96 and holed.n_holes == 1 and holed.is_valid()


TWO_HOLES = shapely.Polygon(
    [(0.0, 0.0), (3.0, 0.0), (3.0, 1.0), (0.0, 1.0)],
    [[(0.4, 0.3), (0.6, 0.7), (0.8, 0.3)], [(2.0, 0.2), (2.0, 0.8), (2.6, 0.8), (2.6, 0.2)]],
)


@pytest.mark.parametrize("seed", [0, 1, 6, 17, 123])
def test_meshes_with_holes_are_valid_without_arguments(seed):
    m = meshes.voronoi(200, rng=seed, domain="square-with-hole")
    assert m.n_holes == 1 and m.is_valid(raise_=True)
    s = meshes.smoothed_voronoi(80, rng=seed, iterations=5, domain="square-with-hole")
    assert s.n_holes == 1 and s.is_valid(raise_=True)
    g = meshes.generate("voronoi", 150, rng=seed, domain=TWO_HOLES)
    assert g.n_holes == 2 and g.is_valid(raise_=True)
    assert meshes.voronoi(60, rng=seed, domain="lshape").n_holes == 0


def test_generators_declare_the_holes_of_their_domain():
    for gen in GENS.values():
        for dom, holes in (("square", 0), ("lshape", 0), ("square-with-hole", 1), (ARROW, 1), (TWO_HOLES, 2)):
            m = gen(dom)
            assert m.n_holes == holes and m.is_valid(raise_=True), (gen, dom)
    assert meshes.generate("triangles", 8, domain=TWO_HOLES).n_holes == 2
    assert meshes.nonconvex(3).n_holes == 0 and meshes.triangles(4).n_holes == 0


def test_a_hole_punched_into_a_domain_mesh_is_a_gap():
    """Removing an interior cell far from the domain's boundary makes a hole the mesh does not declare."""
    m = meshes.voronoi(200, rng=6, domain="square-with-hole")
    # a cell with no vertex on the boundary: removing it leaves a new boundary loop, disjoint from the others
    bnd = np.zeros(m.n_points, dtype=bool)
    bnd[m.boundary_points] = True
    on_bnd = np.bincount(m.cell_index, weights=bnd[m.connectivity], minlength=m.n_cells) > 0
    c = int(np.flatnonzero(~on_bnd)[0])
    punched = pr.PolyMesh(m.points, [x for i, x in enumerate(m.cells()) if i != c], n_holes=m.n_holes)
    found = pr.validation.defects(punched)
    assert [d.kind for d in found] == ["gap"] and "forms 3 loops" in found[0].message
    assert punched.with_holes(2).is_valid() and pr.validation.count_holes(punched) == 2
    # the hole declared but filled: the domain meshed without it
    assert [d.kind for d in pr.validation.defects(meshes.voronoi(200, rng=6).with_holes(1))] == ["missing-hole"]


# ----------------------------------------------------------------- solvers on the domains
def _poly_problem(degree):
    """u = a polynomial of total degree ``degree`` (not zero on the boundary), f = -Lap u."""
    if degree == 1:
        return Problem(lambda x, y: 1 + 2 * x - 3 * y, lambda x, y: (2 + 0 * x, -3 + 0 * y), lambda x, y: 0 * x)
    return Problem(
        lambda x, y: 1 + x - y + x * x + 3 * x * y - 2 * y * y,
        lambda x, y: (1 + 2 * x + 3 * y, -1 + 3 * x - 4 * y),
        lambda x, y: 2 + 0 * x,  # -(2 - 4)
    )


@pytest.fixture(scope="module")
def domain_meshes():
    out = {}
    for dom in ("lshape", "square-with-hole"):
        out[dom, "triangles"] = meshes.triangles(8, domain=dom)
        out[dom, "voronoi"] = meshes.voronoi(60, rng=11, domain=dom)
        out[dom, "smoothed_voronoi"] = meshes.smoothed_voronoi(60, rng=11, iterations=20, domain=dom)
    return out


@pytest.mark.parametrize("method,degree", [("vem", 1), ("dg", 1), ("dg", 2)])
@pytest.mark.parametrize("gen", ["triangles", "voronoi", "smoothed_voronoi"])
@pytest.mark.parametrize("dom", ["lshape", "square-with-hole"])
def test_patch_tests_on_domains(domain_meshes, dom, gen, method, degree):
    mesh = domain_meshes[dom, gen]
    prob = _poly_problem(degree)
    sol = pr.solve(mesh, prob, method, degree=degree)
    err = sol.errors(prob)
    assert err["l2"] < 1e-10 and err["h1"] < 1e-9, err
    if method == "vem":  # the nodal values themselves
        used = np.isfinite(sol.u)
        np.testing.assert_allclose(sol.u[used], prob.u(*mesh.points[used].T), atol=1e-10)


def test_vem_lshape_singularity_rate():
    """Uniform refinement on the L-shape: H1 error ~ ndofs^(-1/3) (u in H^(1 + 2/3 - eps) only)."""
    prob = pr.problems.get("lshape")
    assert prob.domain == "lshape"
    for start in (meshes.triangles(8, domain="lshape"), meshes.voronoi(40, rng=3, domain="lshape")):
        mesh, err, nd = start, [], []
        for _ in range(3):
            sol = pr.solve(mesh, prob, "vem")
            err.append(sol.errors(prob)["h1"])
            nd.append(sol.ndofs)
            mesh = pr.refine(mesh, "mp")
        rate = -np.diff(np.log(err)) / np.diff(np.log(nd))
        assert np.all(np.diff(err) < 0), err
        assert np.all((rate > 0.25) & (rate < 0.45)), (nd, err, rate)


def test_vem_lshape_smooth_converges_faster():
    prob = pr.problems.get("lshape-smooth")
    err, nd = [], []
    for n in (8, 16, 32):
        sol = pr.solve(meshes.triangles(n, domain="lshape"), prob, "vem")
        err.append(sol.errors(prob)["h1"])
        nd.append(sol.ndofs)
    rate = -np.diff(np.log(err)) / np.diff(np.log(nd))
    assert np.all(rate > 0.45), rate  # optimal 1/2 in ndofs (h^1)


def test_errors_without_exact_solution_raise_input_error():
    prob = Problem(f=lambda x, y: 1 + 0 * x, g=0.0)
    assert not prob.has_exact
    mesh = meshes.voronoi(40, rng=1, domain="lshape")
    for method in ("vem", "dg"):
        sol = pr.solve(mesh, prob, method)  # solving needs no exact solution
        assert sol.ndofs > 0
        with pytest.raises(InputError):
            sol.errors(prob)
        with pytest.raises(InputError):
            sol.local_errors(prob)
