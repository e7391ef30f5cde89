"""Manufactured problems: the data must satisfy the PDE they claim to."""

import numpy as np
import pytest
from scipy import integrate

import polyrefine as pr
from polyrefine import problems
from polyrefine.errors import InputError

H = 1e-4
rng = np.random.default_rng(0)
X, Y = rng.uniform(0.05, 0.95, size=(2, 200))


def _fd_grad(fun, x, y):
    return (fun(x + H, y) - fun(x - H, y)) / (2 * H), (fun(x, y + H) - fun(x, y - H)) / (2 * H)


def _fd_lap(fun, x, y):
    h = 1e-3
    return (fun(x + h, y) + fun(x - h, y) + fun(x, y + h) + fun(x, y - h) - 4 * fun(x, y)) / h**2


@pytest.mark.parametrize("name", ["sine", "boundary_layer", "advection"])
def test_scalar_problem_satisfies_pde(name):
    prob = problems.get(name)
    gx, gy = prob.grad(X, Y)
    fx, fy = _fd_grad(prob.u, X, Y)
    np.testing.assert_allclose(gx, fx, atol=1e-6)
    np.testing.assert_allclose(gy, fy, atol=1e-6)
    bx, by = prob.beta_at(X, Y)
    residual = -prob.nu * _fd_lap(prob.u, X, Y) + bx * gx + by * gy - prob.f(X, Y)
    scale = np.abs(prob.f(X, Y)).max()
    assert np.abs(residual).max() < 1e-4 * scale


@pytest.mark.parametrize("name", ["sine", "boundary_layer", "advection"])
def test_scalar_problem_vanishes_on_boundary(name):
    prob = problems.get(name)
    t = np.linspace(0, 1, 101)
    for x, y in [(t, 0 * t), (t, 0 * t + 1), (0 * t, t), (0 * t + 1, t)]:
        np.testing.assert_allclose(prob.g(x, y), 0.0, atol=1e-14)


def test_stokes_problem():
    prob = problems.get("stokes")
    assert prob.is_stokes

    def u1(x, y):
        return prob.u(x, y)[0]

    def u2(x, y):
        return prob.u(x, y)[1]

    (a, b), (c, d) = prob.grad(X, Y)
    np.testing.assert_allclose(np.stack([a, b]), np.stack(_fd_grad(u1, X, Y)), atol=1e-5)
    np.testing.assert_allclose(np.stack([c, d]), np.stack(_fd_grad(u2, X, Y)), atol=1e-5)
    np.testing.assert_allclose(a + d, 0.0, atol=1e-12)  # divergence free
    px, py = _fd_grad(prob.p, X, Y)
    f1, f2 = prob.f(X, Y)
    scale = np.abs(f1).max()
    assert np.abs(-_fd_lap(u1, X, Y) + px - f1).max() < 1e-4 * scale
    assert np.abs(-_fd_lap(u2, X, Y) + py - f2).max() < 1e-4 * scale
    mean, _ = integrate.dblquad(lambda y, x: prob.p(x, y), 0, 1, 0, 1, epsabs=1e-13)
    assert abs(mean - prob.p_mean) < 1e-11
    # not zero on the boundary: the Dirichlet data matter
    assert np.abs(prob.g(np.zeros(5), np.linspace(0.1, 0.4, 5))[0]).max() > 0.1


def test_user_problem_and_constant_g():
    prob = pr.problems.Problem(
        u=lambda x, y: x + y, grad=lambda x, y: (1 + 0 * x, 1 + 0 * y), f=lambda x, y: 0 * x, g=2.0
    )
    np.testing.assert_array_equal(prob.g(np.zeros(3), np.ones(3)), 2.0)
    assert problems.Problem(u=prob.u, grad=prob.grad, f=prob.f).g is prob.u


def test_unknown_problem_lists_valid_names():
    with pytest.raises(InputError, match="sine"):
        problems.get("nope")
    assert problems.get("boundary-layer").name == "boundary_layer"


def test_bad_problem_data_raise_input_error():
    base = problems.get("advection")
    with pytest.raises(InputError, match="Problem.f must be"):
        problems.Problem(base.u, base.grad, 1.0)
    with pytest.raises(InputError, match="Problem.g must be"):
        problems.Problem(base.u, base.grad, base.f, g="zero")
    # a constant field broadcasts; a callable must return its input's shape
    const = problems.Problem(base.u, base.grad, base.f, beta=(1.0, 0.5))
    bx, by = const.beta_at(X, Y)
    assert bx.shape == by.shape == X.shape and np.all(by == 0.5)
    bad = problems.Problem(base.u, base.grad, base.f, beta=lambda x, y: (np.ones(3), 0 * x))
    with pytest.raises(InputError, match=r"beta\[0\]"):
        bad.beta_at(X, Y)


def test_symbolic_check():
    sp = pytest.importorskip("sympy")
    x, y = sp.symbols("x y")
    u = (1 - sp.exp(-10 * x)) * (x - 1) * sp.sin(sp.pi * y)
    f = sp.simplify(-sp.diff(u, x, 2) - sp.diff(u, y, 2))
    fn = sp.lambdify((x, y), f, "numpy")
    np.testing.assert_allclose(fn(X, Y), problems.get("boundary_layer").f(X, Y), rtol=1e-10, atol=1e-10)


# ------------------------------------------------------------ L-shape problems
LS = np.array([[-1.0, -1.0], [0.0, -1.0], [0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [-1.0, 1.0]])


def _lshape_points(n, margin):
    """Points of the L-shape at least ``margin`` from its boundary and from the corner."""
    import shapely

    poly = shapely.Polygon(LS)
    p = rng.uniform(-1, 1, size=(20 * n, 2))
    ok = shapely.contains_xy(poly, p[:, 0], p[:, 1])
    ok &= shapely.distance(shapely.points(p), poly.boundary) > margin
    return p[ok][:n].T


def test_lshape_singularity():
    prob = problems.get("lshape")
    assert prob.domain == "lshape" and prob.has_exact
    x, y = _lshape_points(300, 0.01)
    gx, gy = prob.grad(x, y)
    fx, fy = _fd_grad(prob.u, x, y)
    np.testing.assert_allclose(gx, fx, atol=1e-6)
    np.testing.assert_allclose(gy, fy, atol=1e-6)
    # harmonic: the 5-point stencil with a step h = r / 100 proportional to the distance to the corner
    # has a relative truncation error ~ (h / r)^2 against the size r^(-4/3) of the second derivatives
    r = np.hypot(x, y)
    h = r / 100
    lap = (prob.u(x + h, y) + prob.u(x - h, y) + prob.u(x, y + h) + prob.u(x, y - h) - 4 * prob.u(x, y)) / h**2
    assert np.abs(lap * r ** (4 / 3)).max() < 1e-3
    uxx = (prob.u(x + h, y) - 2 * prob.u(x, y) + prob.u(x - h, y)) / h**2
    assert np.abs(uxx * r ** (4 / 3)).max() > 0.1  # not harmonic by being flat
    np.testing.assert_array_equal(prob.f(x, y), 0.0)
    # u = r^(2/3) sin(2 theta / 3), theta from the positive x axis in [0, 3 pi / 2] on the domain
    r, t = np.hypot(x, y), np.mod(np.arctan2(y, x), 2 * np.pi)
    np.testing.assert_allclose(prob.u(x, y), r ** (2 / 3) * np.sin(2 * t / 3), atol=1e-15)
    s = np.linspace(0, 1, 51)
    np.testing.assert_allclose(prob.g(s, 0 * s), 0.0, atol=1e-15)  # edge of the re-entrant corner
    np.testing.assert_allclose(prob.g(0 * s, -s), 0.0, atol=1e-15)  # the other edge
    np.testing.assert_allclose(prob.g(s, -1e-17 + 0 * s), 0.0, atol=1e-10)  # a rounding error off the edge
    np.testing.assert_allclose(prob.g(1e-17 + 0 * s, -s), 0.0, atol=1e-10)
    assert prob.g(-0.5, 1.0) > 0.5  # the rest of the boundary carries data
    np.testing.assert_allclose(prob.u(0.0, 1.0), np.sin(np.pi / 3))


def test_lshape_smooth():
    prob = problems.get("lshape-smooth")
    assert prob.domain == "lshape" and prob.name == "lshape_smooth"
    x, y = _lshape_points(300, 0.0)
    residual = -_fd_lap(prob.u, x, y) - prob.f(x, y)
    assert np.abs(residual).max() < 1e-4 * np.abs(prob.f(x, y)).max()
    gx, gy = prob.grad(x, y)
    np.testing.assert_allclose(np.stack([gx, gy]), np.stack(_fd_grad(prob.u, x, y)), atol=1e-6)
    # u = g = 0 on every edge of the L-shape
    t = np.linspace(0, 1, 41)[:, None, None]
    pts = (LS[None] + t * (np.roll(LS, -1, axis=0) - LS)[None]).reshape(-1, 2)
    np.testing.assert_allclose(prob.g(*pts.T), 0.0, atol=1e-15)


def test_existing_problems_live_on_the_square():
    for name in ("sine", "boundary_layer", "advection", "stokes"):
        assert problems.get(name).domain == "square"


def test_problem_without_exact_solution():
    prob = problems.Problem(f=lambda x, y: 1 + 0 * x, g=0.5, domain="lshape", name="load")
    assert not prob.has_exact and prob.u is None and prob.grad is None
    np.testing.assert_array_equal(prob.g(np.zeros(4), np.ones(4)), 0.5)
    with pytest.raises(InputError, match="Dirichlet"):
        problems.Problem(f=prob.f)
    with pytest.raises(InputError, match="both"):
        problems.Problem(u=lambda x, y: x, f=prob.f)
    with pytest.raises(InputError, match="source term"):
        problems.Problem(g=0.0)
    with pytest.raises(InputError, match="domain"):
        problems.Problem(f=prob.f, g=0.0, domain=3)
