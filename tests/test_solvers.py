"""The solver contract: one Solution protocol, one linear-solve layer, one dispatch (docs/design.md#public-api)."""

from __future__ import annotations

import numpy as np
import pytest

import polyrefine as pr
from polyrefine import dg, linalg, problems, vem
from polyrefine.errors import InputError
from polyrefine.solution import COMMON_KEYS, STOKES_KEYS, Solution


@pytest.fixture(scope="module")
def mesh():
    return pr.meshes.voronoi(40, rng=3)


def _scalar_solutions(mesh):
    sine, adv = problems.get("sine"), problems.get("advection")
    return [
        (vem.solve_poisson(mesh, sine.f, sine.g), sine),
        (dg.solve_poisson(mesh, sine.f, sine.g, degree=2), sine),
        (dg.solve_advection_diffusion(mesh, adv.f, adv.beta, adv.g, degree=1), adv),
    ]


# ------------------------------------------------------------- the protocol
def test_vem_and_dg_answer_the_same_protocol(mesh):
    rng = np.random.default_rng(0)
    cells = rng.integers(0, mesh.n_cells, 7)
    pts = mesh.centroids[cells]
    for sol, prob in _scalar_solutions(mesh):
        assert isinstance(sol, Solution)
        assert sol.mesh is mesh and sol.ndofs > 0
        assert {"assemble", "solve"} <= set(sol.timings) and all(sol.timings[k] >= 0 for k in ("assemble", "solve"))
        err = sol.errors(prob)
        assert set(COMMON_KEYS) <= set(err) and all(np.isfinite(err[k]) and err[k] > 0 for k in COMMON_KEYS)
        values = sol.evaluate(pts, cells)
        assert values.shape == (7,)
        # located cells give the same values as the given ones (centroids lie inside these convex cells)
        np.testing.assert_array_equal(sol.evaluate(pts), values)
        # the discrete solution is close to the exact one at the centroids
        assert np.abs(values - prob.u(*pts.T)).max() < 0.2
        local = sol.local_errors(prob)
        assert local.shape == (mesh.n_cells,) and np.all(local >= 0)
    vem_sol, dg_sol, _ = (s for s, _ in _scalar_solutions(mesh))
    sine = problems.get("sine")
    # the local errors add up to the documented global key: VEM "h1", DG "energy" (= "dg")
    assert np.sqrt((vem_sol.local_errors(sine) ** 2).sum()) == pytest.approx(vem_sol.errors(sine)["h1"], rel=1e-12)
    e = dg_sol.errors(sine)
    assert e["energy"] == e["dg"] and e["h1"] < e["dg"]
    assert np.sqrt((dg_sol.local_errors(sine) ** 2).sum()) == pytest.approx(e["energy"], rel=1e-12)


def test_stokes_answers_the_protocol(mesh):
    prob = problems.get("stokes")
    sol = dg.solve_stokes(mesh, prob.f, prob.g, degree=2)
    assert isinstance(sol, Solution)
    err = sol.errors(prob)
    assert set(STOKES_KEYS) <= set(err)
    vel, p = sol.evaluate(mesh.centroids[:5], np.arange(5))
    assert vel.shape == (5, 2) and p.shape == (5,)
    assert sol.local_errors(prob).shape == (mesh.n_cells,)
    assert {"assemble", "solve"} <= set(sol.timings) and sol.multiplier is not None


def test_vem_evaluate_is_exact_for_linear_data():
    mesh = pr.meshes.nonconvex(3)
    lin = lambda x, y: 1 + 2 * x - 3 * y  # noqa: E731
    sol = vem.solve_poisson(mesh, 0.0, lin)
    pts = np.array([[0.21, 0.33], [0.5, 0.77], [0.9, 0.05]])
    np.testing.assert_allclose(sol.evaluate(pts), lin(*pts.T), atol=1e-12)
    with pytest.raises(InputError, match="outside"):
        sol.evaluate([[2.0, 2.0]])
    with pytest.raises(InputError, match="cells"):
        sol.evaluate(pts, [0, 1])


# ------------------------------------------------------------- linalg
def _dg_system(mesh, beta=None):
    space = dg.DGSpace(mesh, 2)
    prob = problems.get("sine")
    system = dg.assemble(space, prob.f, prob.g, beta=beta)
    A, b = system.A, system.b
    assert system.space is space
    return space, A, b


def test_linalg_choices_agree_on_a_dg_system(mesh):
    space, A, b = _dg_system(mesh)
    perm = space.dofs(linalg.nested_dissection(mesh)).ravel()
    ref = linalg.solve(A, b, "direct")
    scale = np.abs(ref).max()
    nd, info = linalg.solve(A, b, perm=perm, return_info=True)
    assert info["solver"] == "nested-dissection"  # what "auto" picks when given an order: the DG choice
    np.testing.assert_allclose(nd, ref, atol=1e-10 * scale)
    amg, info = linalg.solve(A, b, "amg-cg", rtol=1e-12, return_info=True)
    assert info["solver"] == "amg-cg" and info["iterations"] > 0
    np.testing.assert_allclose(amg, ref, atol=1e-8 * scale)
    # the advection matrix is not symmetric: GMRES with the AMG preconditioner
    _, Aa, ba = _dg_system(mesh, beta=(1.0, 0.0))
    refa = linalg.solve(Aa, ba, "direct")
    gm = linalg.solve(Aa, ba, "amg-cg", symmetric=False, rtol=1e-12)
    np.testing.assert_allclose(gm, refa, atol=1e-8 * np.abs(refa).max())


def test_linalg_choices_agree_on_a_vem_system(mesh):
    system = vem.assemble(mesh, problems.get("sine").f)
    free = np.setdiff1d(np.arange(mesh.n_points), mesh.boundary_points)
    A, b = system.K[free][:, free], system.F[free]
    ref, info = linalg.solve(A, b, return_info=True)
    assert info["solver"] == "direct"  # what "auto" picks for a small system without an order: the VEM choice
    for name in ("nested-dissection", "amg-cg"):
        x = linalg.solve(A, b, name, coords=mesh.points[free], rtol=1e-12)
        np.testing.assert_allclose(x, ref, atol=1e-9 * np.abs(ref).max())
    order = linalg.graph_nested_dissection(A, mesh.points[free])
    assert np.array_equal(np.sort(order), np.arange(len(free)))


def test_solver_choices_through_the_solvers(mesh):
    prob = problems.get("sine")
    ref = dg.solve_poisson(mesh, prob.f, prob.g, degree=1)
    assert ref.solver == "nested-dissection" and ref.iterations is None
    amg = dg.solve_poisson(mesh, prob.f, prob.g, degree=1, solver="amg-cg", rtol=1e-12)
    assert amg.solver == "amg-cg" and amg.iterations > 0
    np.testing.assert_allclose(amg.u, ref.u, atol=1e-8 * np.abs(ref.u).max())
    assert amg.errors(prob)["dg"] == pytest.approx(ref.errors(prob)["dg"], rel=1e-7)
    st = problems.get("stokes")
    a = dg.solve_stokes(mesh, st.f, st.g, degree=2)
    b = dg.solve_stokes(mesh, st.f, st.g, degree=2, solver="direct")
    np.testing.assert_allclose(b.u, a.u, atol=1e-9 * np.abs(a.u).max())
    with pytest.raises(InputError, match="saddle"):
        dg.solve_stokes(mesh, st.f, st.g, degree=2, solver="amg-cg")


def test_linalg_bad_input():
    import scipy.sparse as sps

    A = sps.identity(3, format="csr")
    with pytest.raises(InputError, match="unknown solver"):
        linalg.solve(A, np.ones(3), "cholesky")
    with pytest.raises(InputError, match="perm or coordinates"):
        linalg.solve(A, np.ones(3), "nested-dissection")
    np.testing.assert_array_equal(linalg.solve(A, np.arange(3.0)), np.arange(3.0))


# ------------------------------------------------------------- dispatch
@pytest.mark.parametrize(
    "method, name, degree",
    [
        ("vem", "sine", None),
        ("dg", "sine", 2),
        ("dg", "advection", None),
        ("dg", "stokes", None),
        ("dg", "boundary-layer", 1),
    ],
)
def test_pr_solve_equals_the_direct_calls(mesh, method, name, degree):
    prob = problems.get(name)
    sol = pr.solve(mesh, name, method=method, degree=degree)
    if method == "vem":
        direct = vem.solve_poisson(mesh, prob.f, prob.g)
    elif prob.is_stokes:
        direct = dg.solve_stokes(mesh, prob.f, prob.g, degree=2)
    elif prob.beta is not None:
        direct = dg.solve_advection_diffusion(mesh, prob.f, prob.beta, prob.g, degree=1)
    else:
        direct = dg.solve_poisson(mesh, prob.f, prob.g, degree=degree)
    np.testing.assert_array_equal(sol.u, direct.u)
    assert sol.errors(prob) == direct.errors(prob)
    got, times = pr.adapt.solve(mesh, prob, method, degree)
    np.testing.assert_array_equal(got.u, direct.u)
    assert times == {"assemble": got.timings["assemble"], "solve": got.timings["solve"]}


def test_dispatch_takes_nu_from_the_problem(mesh):
    base = problems.get("advection")
    prob = problems.Problem(base.u, base.grad, base.f, beta=base.beta, nu=0.5, name="half")
    sol = pr.solve(mesh, prob, "dg")
    ref = dg.solve_advection_diffusion(mesh, prob.f, prob.beta, prob.g, nu=0.5)
    np.testing.assert_array_equal(sol.u, ref.u)
    assert not np.array_equal(sol.u, dg.solve_advection_diffusion(mesh, prob.f, prob.beta, prob.g).u)
    sine = problems.get("sine")
    with pytest.raises(InputError, match="nu = 2.0"):
        pr.solve(mesh, problems.Problem(sine.u, sine.grad, sine.f, nu=2.0), "vem")
    with pytest.raises(InputError, match="unknown method"):
        pr.solve(mesh, "sine", "fem")
    with pytest.raises(InputError, match="lowest order"):
        pr.solve(mesh, "sine", "vem", degree=2)


# ------------------------------------------------------------- user data
def test_wrong_shape_callables_are_rejected(mesh):
    sine, st = problems.get("sine"), problems.get("stokes")
    # PolyDG evaluates data on (triangles, points) arrays: a result of one row broadcast silently before
    first_row = lambda x, y: np.ones(np.shape(x)[-1:])  # noqa: E731
    with pytest.raises(InputError, match=r"f\(x, y\) must return"):
        dg.solve_poisson(mesh, first_row, 0.0)
    with pytest.raises(InputError, match=r"g\(x, y\) must return"):
        dg.solve_poisson(mesh, 1.0, first_row)
    with pytest.raises(InputError, match=r"beta\[0\]"):
        dg.solve_advection_diffusion(mesh, 1.0, lambda x, y: (first_row(x, y), 0.0))
    with pytest.raises(InputError, match="beta must return a pair"):
        dg.solve_advection_diffusion(mesh, 1.0, lambda x, y: x)
    with pytest.raises(InputError, match=r"f\[1\]"):
        dg.solve_stokes(mesh, lambda x, y: (x, first_row(x, y)), st.g)
    with pytest.raises(InputError, match=r"f\(x, y\) must return"):
        vem.solve_poisson(mesh, lambda x, y: np.ones(3), 0.0)
    sol = dg.solve_poisson(mesh, sine.f, sine.g)
    bad = problems.Problem(first_row, sine.grad, sine.f)
    with pytest.raises(InputError, match=r"problem.u\(x, y\) must return"):
        sol.errors(bad)
    with pytest.raises(InputError, match=r"problem.u\(x, y\) must return"):
        vem.solve_poisson(mesh, sine.f, sine.g).errors(problems.Problem(lambda x, y: np.ones(3), sine.grad, sine.f))
    # a callable returning a scalar is a constant, as a number is
    np.testing.assert_array_equal(dg.solve_poisson(mesh, lambda x, y: 2.0, 0.0).u, dg.solve_poisson(mesh, 2.0, 0.0).u)


def test_errors_without_an_exact_solution_name_the_problem():
    """A problem given by its data only has no errors, but its estimate works (docs/design.md#solution-protocol)."""
    mesh = pr.meshes.voronoi(40, rng=3)
    problem = pr.problems.Problem(f=lambda x, y: np.ones_like(x), g=0.0, name="data-only")
    for method in ("vem", "dg"):
        sol = pr.solve(mesh, problem, method=method)
        with pytest.raises(pr.InputError, match="'data-only' has no exact solution"):
            sol.errors(problem)
        with pytest.raises(pr.InputError, match="no exact solution"):
            sol.local_errors(problem)
        eta = sol.estimate(problem)
        assert eta.shape == (mesh.n_cells,) and np.all(eta > 0)
