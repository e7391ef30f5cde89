"""Lowest-order VEM: patch tests to round-off, known matrices, convergence rates, solvers."""

import numpy as np
import pytest
from scipy.spatial import Voronoi

from polyrefine import linalg, problems, vem
from polyrefine.errors import InputError
from polyrefine.mesh import PolyMesh
from polyrefine.quadrature import triangulate


# ------------------------------------------------------------- test meshes
# Built here so that these tests depend only on PolyMesh (polyrefine.meshes is tested on its own).
def square_grid(n, per_edge=0):
    """n x n unit-square quads, with `per_edge` extra aligned vertices on every edge."""
    polys = []
    t = np.linspace(0, 1, per_edge + 2)[:-1]
    for i in range(n):
        for j in range(n):
            x0, y0, h = i / n, j / n, 1 / n
            c = np.array([[x0, y0], [x0 + h, y0], [x0 + h, y0 + h], [x0, y0 + h]])
            pts = [c[k] + s * (c[(k + 1) % 4] - c[k]) for k in range(4) for s in t]
            polys.append(np.array(pts))
    return PolyMesh.from_polygons(polys)


def triangles(n):
    pts = np.array([[i / n, j / n] for j in range(n + 1) for i in range(n + 1)])
    cells = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            b, c, d = a + 1, a + n + 2, a + n + 1
            cells += [[a, b, c], [a, c, d]]
    return PolyMesh(pts, cells)


def voronoi(seeds):
    """Bounded Voronoi mesh of the unit square (seeds reflected across the four sides).

    Large quasi-uniform seed sets only reflect a band of seeds near each side (cheaper qhull).
    """
    s = np.asarray(seeds, float)
    band = 1.0 if len(s) < 500 else 4.0 / np.sqrt(len(s))
    mirrors = [s]
    for axis, side in ((0, 0.0), (0, 1.0), (1, 0.0), (1, 1.0)):
        r = s[np.abs(s[:, axis] - side) < band].copy()
        r[:, axis] = 2 * side - r[:, axis]
        mirrors.append(r)
    vor = Voronoi(np.concatenate(mirrors))
    regions = [vor.regions[k] for k in vor.point_region[: len(s)]]
    sizes = np.array([len(r) for r in regions])
    conn = np.concatenate(regions)
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    for k in np.unique(sizes):  # counter-clockwise by angle about the seed
        ids = np.flatnonzero(sizes == k)
        idx = offsets[ids][:, None] + np.arange(k)
        d = vor.vertices[conn[idx]] - s[ids][:, None, :]
        conn[idx] = np.take_along_axis(conn[idx], np.argsort(np.arctan2(d[..., 1], d[..., 0]), axis=1), axis=1)
    used, inverse = np.unique(conn, return_inverse=True)
    return PolyMesh(np.clip(vor.vertices[used], 0, 1), (inverse, offsets))


def lloyd(n_cells, iterations=30, rng=0):
    rng = np.random.default_rng(rng)
    s = rng.uniform(0, 1, (n_cells, 2))
    for _ in range(iterations):
        m = voronoi(s)
        s = m.centroids
    return voronoi(s)


def with_midpoints(mesh):
    """Insert the midpoint of every edge (cells gain aligned vertices)."""
    polys = []
    for p in mesh.polygons():
        q = np.roll(p, -1, axis=0)
        polys.append(np.stack([p, 0.5 * (p + q)], axis=1).reshape(-1, 2))
    return PolyMesh.from_polygons(polys)


def zigzag(n):
    """n x n blocks, each split along a zigzag into two non-convex cells (2 n^2 cells)."""
    bottom = np.array([[0, 0], [1, 0], [1, 0.5], [0.75, 0.8], [0.5, 0.2], [0.25, 0.8], [0, 0.5]])
    top = np.array([[0, 0.5], [0.25, 0.8], [0.5, 0.2], [0.75, 0.8], [1, 0.5], [1, 1], [0, 1]])
    polys = []
    for i in range(n):
        for j in range(n):
            off = np.array([i, j])
            polys += [(bottom + off) / n, (top + off) / n]
    return PolyMesh.from_polygons(polys)


def linear(x, y):
    return 1 + 2 * x - 3 * y


LINEAR = problems.Problem(
    u=linear, grad=lambda x, y: (np.full(np.shape(x), 2.0), np.full(np.shape(x), -3.0)), f=lambda x, y: 0 * x
)


def _mesh_families():
    rng = np.random.default_rng(1)
    return {
        "triangles": triangles(4),
        "voronoi": voronoi(rng.uniform(size=(40, 2))),
        "lloyd": lloyd(40, iterations=10),
        "nonconvex": zigzag(3),
        "hanging": square_grid(3, per_edge=4),
        "aligned_voronoi": with_midpoints(with_midpoints(voronoi(rng.uniform(size=(25, 2))))),
        "aligned_nonconvex": with_midpoints(zigzag(2)),
    }


MESHES = _mesh_families()


def test_test_meshes_are_what_they_claim():
    for name, m in MESHES.items():
        assert m.is_valid(raise_=True), name
    # the non-convex families really need ear clipping, the aligned ones really have many vertices
    assert not triangulate(MESHES["nonconvex"]).fan.any()
    assert MESHES["aligned_voronoi"].cell_sizes.min() >= 12
    assert MESHES["hanging"].cell_sizes.min() == 20


# -------------------------------------------------------------- patch test
@pytest.mark.parametrize("name", list(MESHES))
def test_patch_test_linear_solution_exact(name):
    mesh = MESHES[name]
    sol = vem.solve_poisson(mesh, 0.0, linear)
    np.testing.assert_allclose(sol.u, linear(*mesh.points.T), atol=1e-10)
    # Pi^nabla reproduces the linear function on every cell, so all three errors vanish
    np.testing.assert_allclose(sol.gradients, np.tile([2.0, -3.0], (mesh.n_cells, 1)), atol=1e-9)
    err = sol.errors(LINEAR)
    assert max(err.values()) < 1e-9, err


@pytest.mark.parametrize("solver", ["direct", "nested-dissection", "amg-cg"])
def test_patch_test_both_solvers(solver):
    mesh = MESHES["aligned_nonconvex"]
    sol = vem.solve_poisson(mesh, 0.0, linear, solver=solver, rtol=1e-13)
    assert sol.solver == solver
    np.testing.assert_allclose(sol.u, linear(*mesh.points.T), atol=1e-10)


def test_patch_test_on_generated_and_refined_meshes():
    import polyrefine as pr
    from polyrefine import meshes

    cases = [meshes.voronoi(30, rng=0), meshes.smoothed_voronoi(30, rng=0, iterations=20), meshes.nonconvex()]
    # MP refinement, then a partial one: neighbours of refined cells get many aligned vertices
    cases.append(pr.refine(meshes.smoothed_voronoi(20, rng=1, iterations=20), strategy="mp"))
    cases.append(pr.refine(cases[-1], strategy="mp", marked=np.arange(0, cases[-1].n_cells, 3)))
    cases.append(pr.refine(pr.refine(meshes.nonconvex(), strategy="mp"), strategy="mp", marked=[0, 5, 9]))
    assert cases[-2].cell_sizes.max() >= 8
    for mesh in cases:
        assert mesh.is_valid()
        sol = vem.solve_poisson(mesh, 0.0, linear)
        np.testing.assert_allclose(sol.u, linear(*mesh.points.T), atol=1e-10)


# ----------------------------------------------------- matrices, load, projector
def _p1_stiffness(mesh):
    """Independent P1 finite-element stiffness on a triangle mesh."""
    n = mesh.n_points
    K = np.zeros((n, n))
    for c in mesh.cells():
        p = mesh.points[c]
        M = np.c_[np.ones(3), p]
        grads = np.linalg.inv(M)[1:]  # rows: d/dx, d/dy of the three hat functions
        area = 0.5 * abs(np.linalg.det(M))
        K[np.ix_(c, c)] += area * grads.T @ grads
    return K


def test_vem_on_triangles_is_p1_fem():
    # on a triangle D is invertible, Pi = I, the stabilization vanishes and K_E is the P1 stiffness
    mesh = voronoi(np.random.default_rng(5).uniform(size=(12, 2)))
    tri = PolyMesh(
        mesh.points, [t for c in mesh.cells() for t in ([c[0], c[i], c[i + 1]] for i in range(1, len(c) - 1))]
    )
    K = vem.assemble(tri).K.toarray()
    np.testing.assert_allclose(K, _p1_stiffness(tri), atol=1e-12)


@pytest.mark.parametrize("name", ["lloyd", "nonconvex", "aligned_voronoi"])
def test_stiffness_symmetric_psd_kernel_constants(name):
    mesh = MESHES[name]
    K = vem.assemble(mesh).K
    Kd = K.toarray()
    np.testing.assert_allclose(Kd, Kd.T, atol=1e-12)
    np.testing.assert_allclose(K @ np.ones(mesh.n_points), 0, atol=1e-11)
    w = np.linalg.eigvalsh(Kd)
    assert w[0] > -1e-11 and w[1] > 1e-6  # only the constants in the kernel
    # consistency: for linear p, q the discrete bilinear form is exact: int grad p . grad q = 2*(-1)+(-3)*1
    p, q = linear(*mesh.points.T), (lambda x, y: 4 - x + y)(*mesh.points.T)
    assert p @ (K @ q) == pytest.approx(2 * (-1) + (-3) * 1, abs=1e-10)


def test_projector_reproduces_linears_and_load_integrates_f():
    mesh = MESHES["aligned_nonconvex"]
    sysm = vem.assemble(mesh, f=lambda x, y: 1 + x - 2 * y)
    # sum of the basis functions is 1, so the load vector sums to int f = 1 + 1/2 - 1
    assert sysm.F.sum() == pytest.approx(0.5, abs=1e-13)
    # Pi* D = I on every cell: the projection of the interpolant of m_a is m_a
    cells = mesh.cell_index
    xc, h = sysm.centroids[cells], sysm.diameters[cells]
    D = np.c_[np.ones(len(cells)), (mesh.xy - xc) / h[:, None]]
    for a in range(3):
        for b in range(3):
            got = np.bincount(cells, weights=sysm.pistar[:, a] * D[:, b])
            np.testing.assert_allclose(got, float(a == b), atol=1e-12)


def test_constant_dirichlet_data_and_local_errors_consistent():
    mesh = MESHES["lloyd"]
    sol = vem.solve_poisson(mesh, 0.0, 2.5)
    np.testing.assert_allclose(sol.u, 2.5, atol=1e-12)
    prob = problems.get("sine")
    sol = vem.solve_poisson(mesh, prob.f, 0.0)
    loc = sol.local_errors(prob)
    assert loc.shape == (mesh.n_cells,) and np.all(loc > 0)
    assert np.sqrt((loc**2).sum()) == pytest.approx(sol.errors(prob)["h1"], rel=1e-12)
    assert sol.ndofs == mesh.n_points and sol.u.shape == (mesh.n_points,)


# -------------------------------------------------------------- convergence
def _rates(meshes, prob):
    rows = []
    for m in meshes:
        sol = vem.solve_poisson(m, prob.f, prob.g)
        e = sol.errors(prob)
        rows.append((sol.ndofs, e["h1"], e["energy"], e["l2"]))
    r = np.array(rows)
    h = r[:, 0] ** -0.5
    return {k: np.polyfit(np.log(h), np.log(r[:, j + 1]), 1)[0] for j, k in enumerate(["h1", "energy", "l2"])}


def test_convergence_lloyd_sine():
    rates = _rates([lloyd(n, iterations=10, rng=0) for n in (64, 256, 1024, 4096)], problems.get("sine"))
    assert rates["h1"] == pytest.approx(1, abs=0.15), rates
    assert rates["energy"] == pytest.approx(1, abs=0.15), rates
    assert rates["l2"] == pytest.approx(2, abs=0.25), rates


@pytest.mark.parametrize("family", ["nonconvex", "hanging"])
def test_convergence_nonconvex_and_aligned(family):
    build = {"nonconvex": zigzag, "hanging": lambda n: square_grid(n, per_edge=2)}[family]
    rates = _rates([build(n) for n in (4, 8, 16, 32)], problems.get("sine"))
    assert rates["h1"] == pytest.approx(1, abs=0.15), rates
    assert rates["energy"] == pytest.approx(1, abs=0.15), rates
    assert rates["l2"] == pytest.approx(2, abs=0.25), rates


def test_convergence_boundary_layer_nonconvex():
    # steeper solution: the asymptotic regime starts later, so finer meshes
    rates = _rates([zigzag(n) for n in (8, 16, 32, 64)], problems.get("boundary_layer"))
    assert rates["h1"] == pytest.approx(1, abs=0.15), rates
    assert rates["l2"] == pytest.approx(2, abs=0.25), rates


# ------------------------------------------------------------------ solvers
def test_direct_and_amg_agree(monkeypatch):
    mesh = lloyd(1500, iterations=5, rng=3)
    prob = problems.get("sine")
    a = vem.solve_poisson(mesh, prob.f, 0.0, solver="direct")
    b = vem.solve_poisson(mesh, prob.f, 0.0, solver="amg-cg", rtol=1e-12)
    assert (a.solver, b.solver) == ("direct", "amg-cg")
    assert a.iterations is None and 0 < b.iterations < 100
    np.testing.assert_allclose(b.u, a.u, atol=1e-9 * np.abs(a.u).max())
    assert vem.solve_poisson(mesh, prob.f, 0.0).solver == "direct"
    monkeypatch.setattr(linalg, "AUTO_DIRECT_MAX", 100)
    assert vem.solve_poisson(mesh, prob.f, 0.0).solver == "amg-cg"
    assert vem.solve_poisson(mesh, prob.f, 0.0, solver="amg").solver == "amg-cg"  # the old name still works


# ---------------------------------------------------------------- bad input
def test_bad_input_raises_value_error():
    mesh = MESHES["triangles"]
    with pytest.raises(InputError, match="solver"):
        vem.solve_poisson(mesh, 0.0, solver="cholesky")
    with pytest.raises(InputError, match=r"f\(x, y\) must return an array of the shape"):
        vem.solve_poisson(mesh, lambda x, y: np.ones(3), 0.0)
    with pytest.raises(InputError, match=r"g\(x, y\) must return an array of the shape"):
        vem.solve_poisson(mesh, 1.0, lambda x, y: np.stack([x, y]))
    with pytest.raises(ValueError, match="f must be"):
        vem.solve_poisson(mesh, "one")
    with pytest.raises(ValueError, match="g returned a non-finite"):
        vem.solve_poisson(mesh, 0.0, lambda x, y: np.full(np.shape(x), np.nan))
    flipped = PolyMesh(mesh.points, [c[::-1] for c in mesh.cells()])
    with pytest.raises(ValueError, match="cell 0"):
        vem.solve_poisson(flipped, 1.0)


# --------------------------------------------------------------------- CLI
def test_cli_solve_vem_writes_point_data(tmp_path, capsys):
    from polyrefine import io
    from polyrefine.cli import main

    mesh = MESHES["nonconvex"]
    src = tmp_path / "mesh.vtu"
    io.write(src, mesh)
    out = tmp_path / "sol.vtu"
    assert main(["solve", str(src), "--method", "vem", "--problem", "sine", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    prob = problems.get("sine")
    sol = vem.solve_poisson(io.read(src), prob.f, prob.g)
    err = sol.errors(prob)
    assert f"ndofs {sol.ndofs}" in text
    for key in ("h1", "l2", "energy"):
        assert f"{err[key]:.6e}" in text
    back = io.read(out)
    np.testing.assert_allclose(back.point_data["u"], sol.u, rtol=1e-12)
    np.testing.assert_allclose(back.point_data["u_exact"], prob.u(*back.points.T), atol=1e-12)
    assert back.cell_data["h1_error"].shape == (mesh.n_cells,)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--problem", "stokes"], "Stokes"),
        (["--problem", "advection"], "advection"),
        (["--problem", "nope"], "unknown problem"),
        (["--degree", "2"], "degree"),
        (["--method", "fem"], "unknown method"),
    ],
)
def test_cli_solve_bad_input_one_line_exit_2(tmp_path, capsys, extra, message):
    from polyrefine import io
    from polyrefine.cli import main

    src = tmp_path / "mesh.npz"
    io.write(src, MESHES["triangles"])
    out = tmp_path / "sol.vtu"
    assert main(["solve", str(src), *extra, "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
    assert not out.exists()
    assert main(["solve", str(tmp_path / "missing.vtu")]) == 2
