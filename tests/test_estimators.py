"""Residual a posteriori estimators (polyrefine.estimators): exactness, consistency of the terms, effectivity."""

import numpy as np
import pytest

import polyrefine as pr
import polyrefine.dg
import polyrefine.meshes
from polyrefine import estimators
from polyrefine.errors import InputError
from polyrefine.problems import Problem


def _zero(x, y):
    return np.zeros(np.shape(x))


@pytest.fixture(scope="module", params=["voronoi", "nonconvex", "triangles"])
def mesh(request):
    if request.param == "voronoi":
        return pr.meshes.voronoi(40, rng=1)
    if request.param == "nonconvex":
        return pr.meshes.nonconvex(3)
    return pr.meshes.triangles(4)


class _Data:
    """A problem given by its data only (no exact solution)."""

    def __init__(self, f, g=0.0, beta=None, nu=1.0):
        self.f, self.g, self.beta, self.nu = f, g, beta, nu


# ------------------------------------------------------------ zero on the discrete space
def test_vem_estimator_vanishes_for_linear_solution(mesh):
    def u(x, y):
        return 1 + 2 * x - 3 * y

    sol = pr.vem.solve_poisson(mesh, 0.0, g=u)
    est = estimators.residual(sol, _Data(_zero, u))
    assert est.indicators.shape == (mesh.n_cells,)
    assert est.total < 1e-10
    assert est.oscillation_total == 0.0
    np.testing.assert_allclose(sol.estimate(_Data(_zero, u)), est.indicators)


# polynomials of degree p with their Laplacians and gradients
POLY = {
    1: (lambda x, y: 1 + 2 * x - 3 * y, lambda x, y: 0 * x, lambda x, y: (2 + 0 * x, -3 + 0 * x)),
    2: (
        lambda x, y: x * x - 2 * x * y + 0.5 * y * y + x,
        lambda x, y: 3.0 + 0 * x,
        lambda x, y: (2 * x - 2 * y + 1, -2 * x + y),
    ),
    3: (
        lambda x, y: x**3 - 3 * x * y * y + y**3 + x * y,
        lambda x, y: 6 * x - 6 * x + 6 * y,
        lambda x, y: (3 * x * x - 3 * y * y + y, -6 * x * y + 3 * y * y + x),
    ),
}


@pytest.mark.parametrize("p", [1, 2, 3])
def test_dg_estimator_vanishes_for_polynomial_of_degree_p(mesh, p):
    u, lap, _ = POLY[p]
    f = lambda x, y: -lap(x, y)  # noqa: E731
    sol = pr.dg.solve_poisson(mesh, f, g=u, degree=p)
    est = estimators.residual(sol, _Data(f, u))
    scale = np.sqrt(np.sum(mesh.areas)) * 10.0  # |u|_1 is O(1) here
    assert est.total < 1e-9 * scale, est.term_totals()
    assert est.oscillation_total < 1e-7


@pytest.mark.parametrize("p", [1, 2])
def test_dg_advection_estimator_vanishes_for_polynomial(mesh, p):
    u, lap, grad = POLY[p]
    beta = (1.0, 0.5)

    def f(x, y):
        gx, gy = grad(x, y)
        return -lap(x, y) + beta[0] * gx + beta[1] * gy

    prob = Problem(u, grad, f, beta=beta)
    sol = pr.solve(mesh, prob, "dg", degree=p)
    est = estimators.residual(sol, prob)
    assert set(est.terms) == {"residual", "flux_jump", "jump", "upwind_jump"}
    assert est.total < 1e-9


def test_dg_laplacian_of_the_basis_matches_finite_differences():
    # the element residual of degree >= 2 needs Lap u_h: check the basis second derivatives
    m = pr.meshes.voronoi(8, rng=4)
    space = pr.dg.DGSpace(m, 3)
    cells = np.arange(m.n_cells)
    pts = m.centroids + 1e-3
    lap = pr.dg.residual.laplacians(space, pts, cells)
    d = 1e-4
    fd = sum(space.eval(pts + s, cells, gradient=False) for s in ([d, 0], [-d, 0], [0, d], [0, -d]))
    fd = (fd - 4 * space.eval(pts, cells, gradient=False)) / d**2
    np.testing.assert_allclose(lap, fd, rtol=1e-5, atol=1e-3 * np.abs(lap).max())


# ------------------------------------------------------------ the parts
def test_terms_sum_to_the_indicators():
    prob = pr.problems.get("boundary_layer")
    m = pr.meshes.voronoi(60, rng=2)
    for sol in (pr.vem.solve_poisson(m, prob.f, prob.g), pr.dg.solve_poisson(m, prob.f, g=prob.g, degree=2)):
        est = estimators.residual(sol, prob)
        np.testing.assert_allclose(sum(est.terms.values()), est.indicators**2, rtol=1e-12)
        assert est.total == pytest.approx(np.sqrt(np.sum(est.indicators**2)))
        assert np.all(est.indicators > 0) and np.all(est.oscillation >= 0)


def test_vem_oscillation_is_the_variation_of_f():
    m = pr.meshes.voronoi(30, rng=5)
    sol = pr.vem.solve_poisson(m, 1.0)
    est = estimators.residual(sol, _Data(lambda x, y: 1.0 + 0 * x))
    assert est.oscillation_total < 1e-12
    h = np.sqrt(m.areas)
    # residual term: h^2 ||mean f||^2 = h^2 |E| for f = 1
    np.testing.assert_allclose(est.terms["residual"], h**2 * m.areas, rtol=1e-12)
    est2 = estimators.residual(sol, _Data(lambda x, y: x))
    assert est2.oscillation_total > 0


def test_vem_stabilization_vanishes_on_triangles():
    # on triangles the VEM space is P1: u_h = Pi u_h
    m = pr.meshes.triangles(4)
    sol = pr.vem.solve_poisson(m, pr.problems.get("sine").f)
    est = estimators.residual(sol, pr.problems.get("sine"))
    assert est.terms["stabilization"].max() < 1e-24
    assert est.terms["flux_jump"].sum() > 0


def test_cell_size_choice():
    m = pr.meshes.voronoi(20, rng=1)
    np.testing.assert_array_equal(estimators.cell_size(m, "diameter"), m.diameters)
    np.testing.assert_allclose(estimators.cell_size(m, "area"), np.sqrt(m.areas))
    with pytest.raises(InputError, match="cell size"):
        estimators.cell_size(m, "width")


def test_bad_input():
    m = pr.meshes.triangles(2)
    adv = pr.problems.get("advection")
    vem = pr.vem.solve_poisson(m, 1.0)
    with pytest.raises(InputError, match="advection"):
        estimators.residual(vem, adv)
    st = pr.solve(m, "stokes", "dg")
    with pytest.raises(InputError, match="Stokes"):
        st.estimate(pr.problems.get("stokes"))
    with pytest.raises(InputError, match="Stokes"):
        estimators.residual(st, pr.problems.get("stokes"))
    with pytest.raises(InputError, match="source term"):
        estimators.residual(vem, object())
    with pytest.raises(InputError, match="no residual estimator"):
        estimators.residual(object(), pr.problems.get("sine"))


# ------------------------------------------------------------ effectivity
@pytest.mark.parametrize("method", ["vem", "dg"])
def test_effectivity_is_bounded_on_the_smooth_problem(method):
    # quasi-uniform refinement of a Voronoi mesh, 3 levels: the estimator follows the error
    prob = pr.problems.get("sine")
    m = pr.meshes.voronoi(40, rng=0)
    norm = "h1" if method == "vem" else "dg"
    eff, est, err, nd = [], [], [], []
    for _ in range(3):
        sol = pr.solve(m, prob, method)
        eta = float(np.sqrt(np.sum(sol.estimate(prob) ** 2)))
        e = sol.errors(prob)[norm]
        est.append(eta), err.append(e), eff.append(eta / e), nd.append(sol.ndofs)
        m = pr.refine(m, "mp")
    eff = np.array(eff)
    # measured: VEM 3.0-3.8, DG 1.6-2.3
    assert np.all((eff > 1.0) & (eff < 5.0)), eff
    assert eff.max() / eff.min() < 1.6, eff
    # the estimator decays at the error's rate (O(h), slope -1/2 in ndofs)
    r_est = np.polyfit(np.log(nd), np.log(est), 1)[0]
    r_err = np.polyfit(np.log(nd), np.log(err), 1)[0]
    assert abs(r_est - r_err) < 0.1 and r_est < -0.4


def test_advection_effectivity_is_bounded():
    # the paper's advection-diffusion problem (beta = (1, 0), nu = 1), uniform MP refinement: measured 1.9-2.5
    hist = pr.adapt.run(pr.meshes.voronoi(40, rng=0), "advection", "dg", "mp", steps=2, estimator="residual")
    eff = hist.effectivity
    assert np.all((eff > 1.0) & (eff < 5.0)) and eff.max() / eff.min() < 1.5, eff
    assert hist.rate("estimator") < -0.35
