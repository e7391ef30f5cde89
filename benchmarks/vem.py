"""Benchmark: lowest-order VEM assembly and solve on 10^4, 10^5, 10^6 Voronoi cells.

Prints, per mesh size, the assembly time (stiffness + load with sub-triangle
quadrature), the linear solve time and the time per cell, and the scaling
exponent between consecutive sizes (1 = linear). The mesh is a bounded
Voronoi tessellation of jittered-grid seeds in (0, 1)^2, built here with one
scipy Voronoi call (polyrefine.meshes.voronoi also clips and checks, which is
too slow to build 10^6 cells for a benchmark).

If a separate virtual environment with fealpy exists (``--fealpy-python``,
default /tmp/fealpy-venv/bin/python; create it with
``python -m venv /tmp/fealpy-venv && /tmp/fealpy-venv/bin/pip install fealpy``),
fealpy's lowest-order conforming VEM stiffness assembly is timed on the very
same mesh in a subprocess and the ratio is printed. fealpy is never a
dependency of polyrefine.

Run::

    .venv/bin/python benchmarks/vem.py                 # 1e4, 1e5, 1e6 cells
    .venv/bin/python benchmarks/vem.py --sizes 10000 100000 --solver amg-cg
"""

from __future__ import annotations

import os

# single-threaded BLAS: the timings are per core, and threaded BLAS on shared, busy
# cores makes AMG-CG up to 10x slower (its many small BLAS calls wait for their threads)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import subprocess
import sys
import tempfile
import textwrap
import time

import numpy as np
from scipy.spatial import Voronoi

from polyrefine import problems, vem
from polyrefine.mesh import PolyMesh


def voronoi_mesh(n_cells, rng=0):
    """Bounded Voronoi mesh of (0,1)^2 with about ``n_cells`` cells (jittered-grid seeds).

    Seeds within two grid spacings of a side are mirrored across it, so the
    cells of the original seeds are bounded and end exactly on the sides.
    """
    rng = np.random.default_rng(rng)
    m = int(round(np.sqrt(n_cells)))
    g = (np.arange(m) + 0.5) / m
    s = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    s = s + rng.uniform(-0.35, 0.35, s.shape) / m
    band = 2.0 / m
    mirrors = [s]
    for axis, side in ((0, 0.0), (0, 1.0), (1, 0.0), (1, 1.0)):
        near = np.abs(s[:, axis] - side) < band
        r = s[near].copy()
        r[:, axis] = 2 * side - r[:, axis]
        mirrors.append(r)
    vor = Voronoi(np.concatenate(mirrors))
    regions = [vor.regions[k] for k in vor.point_region[: len(s)]]
    sizes = np.fromiter((len(r) for r in regions), dtype=np.int64, count=len(regions))
    conn = np.fromiter((v for r in regions for v in r), dtype=np.int64, count=int(sizes.sum()))
    offsets = np.zeros(len(s) + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    # order each cell counter-clockwise by angle about its seed, batched by vertex count
    V = vor.vertices
    for k in np.unique(sizes):
        ids = np.flatnonzero(sizes == k)
        idx = offsets[ids][:, None] + np.arange(k)
        d = V[conn[idx]] - s[ids][:, None, :]
        order = np.argsort(np.arctan2(d[..., 1], d[..., 0]), axis=1)
        conn[idx] = np.take_along_axis(conn[idx], order, axis=1)
    used, inverse = np.unique(conn, return_inverse=True)
    pts = np.clip(V[used], 0.0, 1.0)  # boundary vertices land on the sides up to round-off
    return PolyMesh(pts, (inverse.astype(np.int64), offsets))


FEALPY_SCRIPT = textwrap.dedent(
    """
    import json, sys, time
    import numpy as np
    from importlib.metadata import version
    data = np.load(sys.argv[1])
    from fealpy.backend import backend_manager as bm
    bm.set_backend("numpy")
    from fealpy.mesh import PolygonMesh
    from fealpy.functionspace import ConformingScalarVESpace2d
    from fealpy.vem import BilinearForm, LinearForm, ScalarDiffusionIntegrator, ScalarSourceIntegrator
    node = data["points"]
    cell = (data["connectivity"], data["offsets"])
    mesh = PolygonMesh(node, cell)
    def source(p, index=None):
        x, y = p[..., 0], p[..., 1]
        return 2 * np.pi**2 * np.sin(np.pi * x) * np.sin(np.pi * y)
    result = {"version": version("fealpy")}
    t0 = time.perf_counter()
    space = ConformingScalarVESpace2d(mesh, p=1)  # builds the projectors and the stabilization
    bform = BilinearForm(space)
    bform.add_integrator(ScalarDiffusionIntegrator(coef=1, q=3))
    A = bform.assembly()
    t1 = time.perf_counter()
    lform = LinearForm(space)
    lform.add_integrator(ScalarSourceIntegrator(source, q=3))
    F = lform.assembly()
    t2 = time.perf_counter()
    A = A.to_scipy() if hasattr(A, "to_scipy") else A
    result.update(stiffness=t1 - t0, load=t2 - t1, assemble=t2 - t0, ndofs=int(A.shape[0]))
    print(json.dumps(result))
    """
)


def run_fealpy(python, mesh, timeout=900):
    """Time fealpy's k = 1 VEM assembly on ``mesh`` in a subprocess; dict (with "error" on failure)."""
    if not os.path.exists(python):
        return {"error": f"{python} not found (create a venv with fealpy there)"}
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "mesh.npz")
        np.savez(path, points=mesh.points, connectivity=mesh.connectivity, offsets=mesh.offsets)
        script = os.path.join(tmp, "run.py")
        with open(script, "w") as fh:
            fh.write(FEALPY_SCRIPT)
        try:
            proc = subprocess.run([python, script, path], capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            return {"error": f"fealpy did not finish within {timeout} s"}
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        return {"error": f"fealpy run failed: {tail[0]}"}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5, 1e6])
    ap.add_argument("--solver", default="auto", choices=vem.SOLVERS)
    ap.add_argument("--repeat", type=int, default=1, help="assembly repetitions (best time reported)")
    ap.add_argument("--fealpy-python", default="/tmp/fealpy-venv/bin/python")
    ap.add_argument("--no-fealpy", action="store_true")
    ap.add_argument(
        "--fealpy-max-cells",
        type=float,
        default=2e5,
        help="time fealpy only on meshes up to this size (it loops over cells in Python)",
    )
    ap.add_argument("--fealpy-timeout", type=float, default=900, help="seconds before giving up on fealpy")
    args = ap.parse_args(argv)
    prob = problems.get("sine")
    rows = []
    print(
        f"{'cells':>9} {'ndofs':>9} {'mesh s':>8} {'assemble s':>11} {'us/cell':>8} {'solve s':>8} {'solver':>7} {'its':>4} "
        f"{'h1 error':>10} {'l2 error':>10}"
    )
    for n in args.sizes:
        t0 = time.perf_counter()
        mesh = voronoi_mesh(int(n))
        t_mesh = time.perf_counter() - t0
        best = np.inf
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            vem.assemble(mesh, prob.f)
            best = min(best, time.perf_counter() - t0)
        sol = vem.solve_poisson(mesh, prob.f, 0.0, solver=args.solver)
        err = sol.errors(prob)
        rows.append((mesh.n_cells, best, sol.timings["solve"], mesh))
        print(
            f"{mesh.n_cells:>9d} {sol.ndofs:>9d} {t_mesh:>8.2f} {best:>11.3f} {1e6 * best / mesh.n_cells:>8.2f} "
            f"{sol.timings['solve']:>8.3f} {sol.solver:>7} {sol.iterations or '-':>4} {err['h1']:>10.3e} {err['l2']:>10.3e}",
            flush=True,
        )
    for (n0, a0, s0, _), (n1, a1, s1, _) in zip(rows, rows[1:]):
        ea = np.log(a1 / a0) / np.log(n1 / n0)
        es = np.log(s1 / s0) / np.log(n1 / n0)
        print(f"scaling {n0} -> {n1} cells: assembly time ~ n^{ea:.2f}, solve time ~ n^{es:.2f}")
    if args.no_fealpy:
        return 0
    for n_cells, ours, _, mesh in rows:
        if n_cells > args.fealpy_max_cells:
            print(f"fealpy ({n_cells} cells): skipped (above --fealpy-max-cells)")
            continue
        res = run_fealpy(args.fealpy_python, mesh, timeout=args.fealpy_timeout)
        if "error" in res:
            print(f"fealpy ({n_cells} cells): not timed: {res['error']}")
            continue
        print(
            f"fealpy {res['version']} ({n_cells} cells, ndofs {res['ndofs']}): k=1 VEM stiffness "
            f"{res['stiffness']:.3f} s + load {res['load']:.3f} s = {res['assemble']:.3f} s; polyrefine "
            f"stiffness + load {ours:.3f} s: ratio fealpy / polyrefine = {res['assemble'] / ours:.1f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
