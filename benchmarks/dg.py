"""PolyDG benchmark: assembly and solve times of SIPG Poisson, and a comparison with reyna.

Usage::

    python benchmarks/dg.py [--sizes 1000 10000 100000] [--degrees 1 2] [--reyna /tmp/reyna-venv/bin/python]
                            [--reyna-max 10000] [--iterations 5]

For each size a Lloyd-smoothed Voronoi mesh of (0, 1)^2 (``meshes.smoothed_voronoi``
with ``--iterations`` Lloyd steps, all cells convex) is built once; the
"sine" Poisson problem is solved with ``dg.solve_poisson`` for each degree.
Printed per run: cells, dofs, assembly and solve times (CPU seconds of this
process, ``time.process_time``, and wall seconds), and the "l2", "h1" and
"dg" errors. The scaling exponent is the slope of log(time) against
log(cells).

reyna (a Python PolyDG library on PyPI; numba-compiled, one Python loop per
element) must live in a separate virtual environment, never this project's:
``python -m venv /tmp/reyna-venv && /tmp/reyna-venv/bin/pip install reyna``.
When ``--reyna PYTHON`` names that interpreter, the same mesh (written to an
``.npz``) and the same problem are solved there in a subprocess up to
``--reyna-max`` cells, and the ratios of reyna's times (geometry + assembly
+ solve, wall seconds; numba compilation is excluded: a warm-up solve on a
tiny mesh first, and the data functions' compilation in ``add_data`` is not
timed) to ours, and of our L2 / H1 errors to reyna's, are printed.
Both use total-degree Legendre bases on bounding boxes, SIPG, a sparse
direct solve; the penalties differ in their constants (reyna: C = 10 with
an inverse-estimate factor), so the "dg" norms are not comparable; L2 and
broken H1 are.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import polyrefine as pr
from polyrefine import dg, linalg

REYNA_SCRIPT = r"""
import json, sys, time
import numpy as np
from reyna.polymesher.two_dimensional.domains import RectangleDomain
from reyna.polymesher.two_dimensional._auxilliaries.abstraction import PolyMesh
from reyna.geometry.two_dimensional.DGFEM import DGFEMGeometry
from reyna.DGFEM.two_dimensional.main import DGFEM

def diffusion(x):
    out = np.zeros((x.shape[0], 2, 2))
    for i in range(x.shape[0]):
        out[i, 0, 0] = 1.0
        out[i, 1, 1] = 1.0
    return out

def forcing(x):
    return 2.0 * np.pi ** 2 * np.sin(np.pi * x[:, 0]) * np.sin(np.pi * x[:, 1])

def dirichlet(x):
    return np.zeros(x.shape[0])

def exact(x):
    return np.sin(np.pi * x[:, 0]) * np.sin(np.pi * x[:, 1])

def grad_exact(x):
    return np.stack([np.pi * np.cos(np.pi * x[:, 0]) * np.sin(np.pi * x[:, 1]),
                     np.pi * np.sin(np.pi * x[:, 0]) * np.cos(np.pi * x[:, 1])], axis=1)

def run(path, degree, with_errors=True):
    d = np.load(path)
    conn, offs = d["connectivity"], d["offsets"]
    regions = [conn[offs[i]:offs[i + 1]] for i in range(len(offs) - 1)]
    mesh = PolyMesh(d["points"], regions, d["centroids"], RectangleDomain(np.array([[0.0, 1.0], [0.0, 1.0]])))
    t0 = time.perf_counter()
    geom = DGFEMGeometry(mesh)
    solver = DGFEM(geom, polynomial_degree=degree)
    # add_data numba-compiles the data functions (explicit signatures): not counted
    solver.add_data(diffusion=diffusion, forcing=forcing, dirichlet_bcs=dirichlet)
    t1 = time.perf_counter()
    solver.dgfem(solve=False)
    t2 = time.perf_counter()
    from scipy.sparse.linalg import spsolve
    solver.solution = spsolve(solver.B, solver.L)
    t3 = time.perf_counter()
    out = {"geometry": t1 - t0, "assemble": t2 - t1, "solve": t3 - t2, "ndofs": int(solver.dim_system)}
    if with_errors:
        l2, dgn, h1 = solver.errors(exact_solution=exact, grad_exact_solution=grad_exact,
                                    div_advection=lambda x: np.zeros(x.shape[0]))
        out.update(l2=float(l2), h1=float(h1), dg=float(dgn))
    return out

warm, path = sys.argv[1], sys.argv[2]
degrees = [int(p) for p in sys.argv[3].split(",")]
for p in degrees:
    run(warm, p)  # numba compilation
res = {p: run(path, p) for p in degrees}
print(json.dumps(res))
"""


def _save(mesh, path):
    np.savez(path, points=mesh.points, connectivity=mesh.connectivity, offsets=mesh.offsets, centroids=mesh.centroids)


def _ours(mesh, degree, problem):
    c0, w0 = time.process_time(), time.perf_counter()
    space = dg.DGSpace(mesh, degree)
    system = dg.assemble(space, problem.f, problem.g)
    A, b = system.A, system.b
    c1, w1 = time.process_time(), time.perf_counter()
    perm = space.dofs(linalg.nested_dissection(mesh)).ravel()
    u = linalg.solve(A, b, "nested-dissection", perm=perm)
    c2, w2 = time.process_time(), time.perf_counter()
    err = dg.DGSolution(space, u).errors(problem)
    return {
        "ndofs": space.ndofs,
        "assemble_cpu": c1 - c0,
        "solve_cpu": c2 - c1,
        "assemble": w1 - w0,
        "solve": w2 - w1,
        **err,
    }


def _reyna(python, mesh, degrees, tmp):
    warm = Path(tmp) / "warm.npz"
    path = Path(tmp) / "mesh.npz"
    script = Path(tmp) / "reyna_run.py"
    script.write_text(REYNA_SCRIPT)
    _save(pr.meshes.smoothed_voronoi(8, rng=1, iterations=3), warm)
    _save(mesh, path)
    proc = subprocess.run(
        [python, str(script), str(warm), str(path), ",".join(map(str, degrees))], capture_output=True, text=True
    )
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "reyna run failed")
    return {int(k): v for k, v in json.loads(proc.stdout.strip().splitlines()[-1]).items()}


def compare_library():
    """Hand-written kernels against the library that exists: Legendre basis, non-convex
    sub-triangulation, 3 x 3 inverse. Same process, best of 7; prints the time ratios."""
    import shapely

    from polyrefine import quadrature as Q
    from polyrefine.dg import basis
    from polyrefine.vem import inv3

    def best(f, n=7):
        ts = []
        for _ in range(n):
            t0 = time.perf_counter()
            f()
            ts.append(time.perf_counter() - t0)
        return min(ts)

    rng = np.random.default_rng(0)
    # --- Legendre: hand-written recurrence vs numpy.polynomial.legendre
    t = rng.uniform(-1, 1, (40000, 12))
    for p in (1, 2, 3, 4):
        scale = np.sqrt(2 * np.arange(p + 1) + 1.0)
        Dm = np.polynomial.legendre.legder(np.eye(p + 1), axis=0)  # (p, p+1): derivative coefficients of each L_n

        def lib():
            V = np.polynomial.legendre.legvander(t, p)
            D = V[..., :p] @ Dm if p else np.zeros_like(V)
            return np.moveaxis(V * scale, -1, 0), np.moveaxis(D * scale, -1, 0)

        ours = lambda: basis.legendre(p, t)
        a = ours()
        b = lib()
        same = all(np.array_equal(x, y) for x, y in zip(a, b))
        err = max(np.abs(x - y).max() for x, y in zip(a, b))
        to, tl = best(ours), best(lib)
        print(
            f"legendre p={p}: ours {to * 1e3:.2f} ms, numpy.polynomial.legendre {tl * 1e3:.2f} ms, ratio lib/ours {tl / to:.2f}, identical {same} (max diff {err:.1e})"
        )

    # --- non-convex sub-triangulation: ear clipping vs shapely.constrained_delaunay_triangles
    U = np.array(
        [[0, 0], [3, 0], [3, 3], [2, 3], [2, 1], [1, 1], [1, 3], [0, 3]], float
    )  # U-shape: the centroid fan is invalid
    C = np.array([[0, 0], [4, 0], [4, 1], [1, 1], [1, 2], [4, 2], [4, 3], [0, 3]], float)  # C-shape
    shapes = [(U if i % 2 else C) * rng.uniform(0.5, 2) + rng.uniform(0, 10, 2) for i in range(20000)]
    tri = Q.triangulate(shapes)
    print("synthetic U/C cells:", len(shapes), "of which", int((~tri.fan).sum()), "need more than the fan")
    xy, rag = pr.ragged.polygons(shapes)
    off = np.asarray(rag.offsets)

    def ear():
        return Q.triangulate(xy, off, method="ear")

    polys = shapely.polygons(shapes)

    def cdt():
        g = shapely.constrained_delaunay_triangles(polys)
        parts, index = shapely.get_parts(g, return_index=True)
        return shapely.get_coordinates(parts).reshape(-1, 4, 2)[:, :3], index

    te, tc = best(ear), best(cdt)
    print(
        f"non-fan cells: ear clipping {te * 1e3:.1f} ms, shapely.constrained_delaunay_triangles (+ triangle coordinates) {tc * 1e3:.1f} ms, ratio shapely/ours {tc / te:.2f}"
    )

    # --- closed-form 3x3 inverse vs numpy.linalg.inv
    G = rng.normal(size=(200000, 3, 3)) + 3 * np.eye(3)
    ti, tn = best(lambda: inv3(G)), best(lambda: np.linalg.inv(G))
    print(
        f"3x3 inverse of 2e5 matrices: adjugate {ti * 1e3:.2f} ms, numpy.linalg.inv {tn * 1e3:.2f} ms, ratio inv/adjugate {tn / ti:.2f}"
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument("--degrees", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--iterations", type=int, default=5, help="Lloyd iterations of the meshes")
    ap.add_argument("--reyna", default=None, help="python of a separate venv with reyna installed")
    ap.add_argument("--reyna-max", type=int, default=10000, help="largest mesh solved with reyna")
    ap.add_argument(
        "--compare-library",
        action="store_true",
        help="only time the hand-written kernels against numpy/shapely equivalents",
    )
    args = ap.parse_args(argv)
    if args.compare_library:
        compare_library()
        return 0
    problem = pr.problems.get("sine")
    rows = {p: [] for p in args.degrees}
    print(
        f"{'cells':>8} {'p':>2} {'ndofs':>8} {'asm cpu':>8} {'sol cpu':>8} {'asm s':>7} {'sol s':>7}"
        f" {'l2':>10} {'h1':>10} {'dg':>10}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            mesh = pr.meshes.smoothed_voronoi(n, rng=0, iterations=args.iterations)
            ours = {}
            for p in args.degrees:
                r = _ours(mesh, p, problem)
                ours[p] = r
                rows[p].append((mesh.n_cells, r["assemble_cpu"], r["solve_cpu"]))
                print(
                    f"{mesh.n_cells:8d} {p:2d} {r['ndofs']:8d} {r['assemble_cpu']:8.2f} {r['solve_cpu']:8.2f}"
                    f" {r['assemble']:7.2f} {r['solve']:7.2f} {r['l2']:10.3e} {r['h1']:10.3e} {r['dg']:10.3e}",
                    flush=True,
                )
            if args.reyna and mesh.n_cells <= args.reyna_max:
                try:
                    rey = _reyna(args.reyna, mesh, args.degrees, tmp)
                except (OSError, RuntimeError, ValueError) as exc:
                    print(f"# reyna failed on {mesh.n_cells} cells: {exc}")
                    continue
                for p in args.degrees:
                    a, b = ours[p], rey[p]
                    t_ours = a["assemble"] + a["solve"]
                    t_rey = b["geometry"] + b["assemble"] + b["solve"]
                    print(
                        f"# reyna {mesh.n_cells} cells p={p}: geometry {b['geometry']:.2f} s, assembly "
                        f"{b['assemble']:.2f} s, solve {b['solve']:.2f} s; time ratio reyna/ours {t_rey / t_ours:.1f}"
                        f" (assembly {(b['geometry'] + b['assemble']) / a['assemble']:.1f}, solve "
                        f"{b['solve'] / a['solve']:.1f}); error ratio ours/reyna l2 {a['l2'] / b['l2']:.3f},"
                        f" h1 {a['h1'] / b['h1']:.3f}",
                        flush=True,
                    )
    for p, r in rows.items():
        if len(r) >= 2:
            n, ta, ts = map(np.array, zip(*r))
            sa = np.polyfit(np.log(n), np.log(ta), 1)[0]
            ss = np.polyfit(np.log(n), np.log(ts), 1)[0]
            print(f"# p={p}: scaling exponent assembly {sa:.2f}, solve {ss:.2f} (1 = linear)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
