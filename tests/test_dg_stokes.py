"""PolyDG Stokes: P_p velocity / P_{p-1} pressure, zero-mean pressure, non-zero Dirichlet velocity."""

from __future__ import annotations

import numpy as np
import pytest
from test_dg_meshes import MESHES, voronoi

import polyrefine as pr
from polyrefine import dg


class Poly:
    """A polynomial sum c_ab x^a y^b (coefficients in a dict), with exact derivatives."""

    def __init__(self, coef):
        self.coef = {k: v for k, v in coef.items() if v != 0}

    @classmethod
    def random(cls, degree, rng):
        rng = np.random.default_rng(rng)
        return cls({(a, d - a): rng.normal() for d in range(degree + 1) for a in range(d + 1)})

    def __call__(self, x, y):
        x = np.asarray(x, float)
        return sum((c * x**a * np.asarray(y, float) ** b for (a, b), c in self.coef.items()), 0 * x)

    def dx(self):
        return Poly({(a - 1, b): a * c for (a, b), c in self.coef.items() if a > 0})

    def dy(self):
        return Poly({(a, b - 1): b * c for (a, b), c in self.coef.items() if b > 0})


def stokes_polynomial(p, rng):
    """Divergence-free velocity of degree p (curl of a stream function of degree p + 1), pressure of degree p - 1."""
    psi = Poly.random(p + 1, rng)
    u1, u2 = psi.dy(), Poly({k: -v for k, v in psi.dx().coef.items()})
    q = Poly.random(p - 1, rng + 100)

    def lap(w):
        return lambda x, y: w.dx().dx()(x, y) + w.dy().dy()(x, y)

    return pr.problems.Problem(
        u=lambda x, y: (u1(x, y), u2(x, y)),
        grad=lambda x, y: ((u1.dx()(x, y), u1.dy()(x, y)), (u2.dx()(x, y), u2.dy()(x, y))),
        f=lambda x, y: (-lap(u1)(x, y) + q.dx()(x, y), -lap(u2)(x, y) + q.dy()(x, y)),
        p=q,
    )


@pytest.mark.parametrize("name", list(MESHES))
@pytest.mark.parametrize("p", [1, 2, 3])
def test_stokes_reproduces_polynomial_pairs(name, p):
    mesh = MESHES[name]()
    prob = stokes_polynomial(p, rng=p)
    sol = dg.solve_stokes(mesh, prob.f, prob.u, degree=p)
    err = sol.errors(prob)
    assert err["velocity_dg"] < 1e-8, err
    assert err["pressure_l2"] < 1e-8, err
    # the discrete pressure has zero mean; the exact one need not
    space = sol.space
    quad = space.volume_quadrature(2 * p)
    ph = np.einsum(
        "tqi,ti->tq",
        space.eval(quad.tri_points, quad.tri_cell[:, None], gradient=False)[..., : sol.pressure.shape[1]],
        sol.pressure[quad.tri_cell],
    )
    assert abs((quad.tri_weights * ph).sum()) < 1e-10
    nb = (p + 1) * (p + 2) // 2
    assert sol.ndofs == mesh.n_cells * (2 * nb + p * (p + 1) // 2)


def test_stokes_not_exact_beyond_its_spaces():
    # a pressure of degree p is outside Q_{p-1}: the patch test must fail then
    prob = stokes_polynomial(2, rng=0)
    q = Poly.random(2, 5)
    f0 = prob.f
    prob2 = pr.problems.Problem(
        u=prob.u,
        grad=prob.grad,
        p=lambda x, y: prob.p(x, y) + q(x, y),
        f=lambda x, y: (f0(x, y)[0] + q.dx()(x, y), f0(x, y)[1] + q.dy()(x, y)),
    )
    err = dg.solve_stokes(MESHES["voronoi"](), prob2.f, prob2.u, degree=2).errors(prob2)
    assert err["pressure_l2"] > 1e-4


def test_stokes_convergence_on_lloyd_meshes():
    prob = pr.problems.get("stokes")
    meshes = [voronoi(n, rng=3, lloyd=30) for n in (64, 256, 1024)]
    h = np.array([1 / np.sqrt(m.n_cells) for m in meshes])
    errs = [dg.solve_stokes(m, prob.f, prob.g, degree=2).errors(prob) for m in meshes]
    rate = {k: np.polyfit(np.log(h), np.log([e[k] for e in errs]), 1)[0] for k in errs[0]}
    assert rate["velocity_h1"] >= 1.75, rate
    assert rate["pressure_l2"] >= 1.75, rate
    assert rate["velocity_l2"] >= 2.7, rate


def test_stokes_solution_object():
    prob = pr.problems.get("stokes")
    mesh = voronoi(30, rng=2, lloyd=5)
    sol = dg.solve_stokes(mesh, prob.f, prob.g, degree=2)
    loc = sol.local_errors(prob)
    err = sol.errors(prob)
    assert loc.shape == (mesh.n_cells,)
    assert np.isclose((loc**2).sum(), err["velocity_dg"] ** 2 + err["pressure_l2"] ** 2, rtol=1e-10)
    pts = np.random.default_rng(1).random((20, 2))
    vel, p = sol.evaluate(pts)
    assert vel.shape == (20, 2) and p.shape == (20,)
    assert np.abs(vel - np.stack(prob.u(*pts.T), 1)).max() < 0.5
    with pytest.raises(ValueError, match="pressure"):
        sol.errors(pr.problems.get("sine"))
    with pytest.raises(ValueError, match="pair"):
        dg.solve_stokes(mesh, lambda x, y: x, prob.g)
