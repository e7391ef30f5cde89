"""linalg's "auto" choice and the block AMG-CG of the PolyDG SIPG system (docs/design.md#linear-solvers)."""

import numpy as np
import pytest

import polyrefine as pr
from polyrefine import dg, linalg
from polyrefine.dg import poisson as dg_poisson
from polyrefine.dg.poisson import assemble
from polyrefine.dg.space import DGSpace
from polyrefine.errors import InputError


def sipg(n_cells, degree=1, rng=0):
    m = pr.meshes.voronoi(n_cells, rng=rng)

    def f(x, y):
        return 2 * np.pi**2 * np.sin(np.pi * x) * np.sin(np.pi * y)

    space = DGSpace(m, degree, 10.0)
    s = assemble(space, f, 0.0)
    return m, space, s.A, s.b


def test_auto_choice_thresholds():
    big = linalg.AUTO_BLOCK_DIRECT_MAX + 1
    assert linalg.auto_choice(linalg.AUTO_BLOCK_DIRECT_MAX, ordered=True, blocksize=3) == "nested-dissection"
    assert linalg.auto_choice(big, ordered=True, blocksize=3) == "amg-cg"
    # non-symmetric (advection) and systems without declared blocks (Stokes) keep the LU at any size
    assert linalg.auto_choice(big, ordered=True, blocksize=3, symmetric=False) == "nested-dissection"
    assert linalg.auto_choice(big, ordered=True) == "nested-dissection"
    # the VEM's choice is unchanged
    assert linalg.auto_choice(linalg.AUTO_DIRECT_MAX, ordered=False) == "direct"
    assert linalg.auto_choice(linalg.AUTO_DIRECT_MAX + 1, ordered=False) == "amg-cg"
    # every PolyDG system of the reproduction study (at most 95,640 unknowns) stays on the LU
    assert linalg.AUTO_BLOCK_DIRECT_MAX > 95_640


def test_near_nullspace_represents_one_x_y():
    m, space, A, b = sipg(300)
    B = dg_poisson._near_nullspace(space)
    pts = m.centroids + 0.1 * (m.points[m.connectivity[m.offsets[:-1]]] - m.centroids)  # inside each cell
    cells = np.arange(m.n_cells)
    xc = space.centre.mean(axis=0)
    vals = [dg.DGSolution(space, B[:, j], {}).evaluate(pts, cells) for j in range(3)]
    np.testing.assert_allclose(vals[0], 1.0, rtol=1e-12)
    np.testing.assert_allclose(vals[1], pts[:, 0] - xc[0], atol=1e-12)
    np.testing.assert_allclose(vals[2], pts[:, 1] - xc[1], atol=1e-12)
    # constants are in the kernel of the SIPG operator away from the boundary: A @ 1 vanishes on interior cells
    r = (A @ B[:, 0]).reshape(m.n_cells, -1)
    inner = np.ones(m.n_cells, bool)
    inner[m.edge_cells[m.edge_cells[:, 1] < 0, 0]] = False
    assert np.abs(r[inner]).max() < 1e-9 * np.abs(A).max()


@pytest.mark.parametrize("degree", [1, 2])
def test_block_amg_cg_matches_lu(degree):
    m, space, A, b = sipg(1500, degree)
    perm = space.dofs(linalg.nested_dissection(m)).ravel()
    ref = linalg.solve(A, b, "nested-dissection", perm=perm)
    B = dg_poisson._near_nullspace(space)
    x, info = linalg.solve(A, b, "amg-cg", blocksize=space.n_basis, near_nullspace=B, rtol=1e-12, return_info=True)
    # measured 67 (p = 1) and 166 (p = 2: the candidates 1, x, y do not span the quadratic block)
    assert info["solver"] == "amg-cg" and 0 < info["iterations"] < (120 if degree == 1 else 250)
    np.testing.assert_allclose(x, ref, atol=1e-8 * np.abs(ref).max())
    assert np.linalg.norm(A @ x - b) <= 1e-10 * np.linalg.norm(b)  # CG stops on its recursive residual (1e-12)


def test_block_amg_iterations_nearly_mesh_independent():
    its = []
    for n in (1500, 6000):
        m, space, A, b = sipg(n)
        _, info = linalg.solve(
            A, b, "amg-cg", blocksize=3, near_nullspace=dg_poisson._near_nullspace(space), rtol=1e-12, return_info=True
        )
        its.append(info["iterations"])
    # measured 4x the cells: 67 -> 76 at rtol 1e-12 (and 77 -> 78 from 3 x 10^4 to 10^5 cells at 1e-10);
    # a scalar smoothed aggregation grows far faster (352 iterations at 10^4 cells, > 1000 at 10^5)
    assert its[0] > 10 and its[1] <= 1.3 * its[0], its


def test_auto_switches_above_threshold(monkeypatch):
    m = pr.meshes.voronoi(800, rng=3)

    def f(x, y):
        return 2 * np.pi**2 * np.sin(np.pi * x) * np.sin(np.pi * y)

    lu = dg.solve_poisson(m, f, 0.0)
    assert lu.solver == "nested-dissection"
    # below the threshold "auto" is the nested-dissection LU to the bit
    nd = dg.solve_poisson(m, f, 0.0, solver="nested-dissection")
    assert np.array_equal(lu.u, nd.u)
    monkeypatch.setattr(linalg, "AUTO_BLOCK_DIRECT_MAX", 1000)
    it = dg.solve_poisson(m, f, 0.0, rtol=1e-12)
    assert it.solver == "amg-cg" and it.iterations > 0
    np.testing.assert_allclose(it.u, lu.u, atol=1e-8 * np.abs(lu.u).max())
    # advection-diffusion is not symmetric: "auto" keeps the LU
    adv = dg.solve_advection_diffusion(m, f, (1.0, 0.5), 0.0)
    assert adv.solver == "nested-dissection"


def test_blocksize_must_divide():
    m, space, A, b = sipg(100)
    with pytest.raises(InputError, match="blocksize"):
        linalg.solve(A, b, "amg-cg", blocksize=7)


def test_vem_amg_iterations_stay_flat():
    """The scalar AMG-CG of the VEM with strength threshold 0.08: iterations nearly mesh independent.

    Measured (Voronoi): 3000 -> 30000 cells 16 -> 19 iterations (pyamg's default threshold 0: 20 -> 32),
    10^6 cells 24 (default: 54).
    """

    def f(x, y):
        return 2 * np.pi**2 * np.sin(np.pi * x) * np.sin(np.pi * y)

    its = []
    for n in (3000, 30000):
        sol = pr.vem.solve_poisson(pr.meshes.voronoi(n, rng=0), f, 0.0, solver="amg-cg")
        assert sol.solver == "amg-cg"
        its.append(sol.iterations)
    assert its[1] <= 24 and its[1] <= 1.3 * its[0], its
