"""Benchmark: estimator-driven adaptivity on the L-shape, and the cost of the estimators.

Part 1 (the issue's "Done when" table): for VEM and PolyDG p = 1 and each of
MP, CNN-MP and CNN-RP (classifier cnn4 by default), the residual estimator
with bulk marking (theta = 0.5) on the L-shape corner singularity
``u = r^(2/3) sin(2 theta / 3)`` (:func:`polyrefine.studies.lshape_study`),
beside uniform refinement; and the same loop on a smooth problem on the
L-shape (``sine`` data, g = u). Prints per combination the H1 (VEM) / DG
(PolyDG) error rate in ndofs over every step and over the second half of the
steps, the estimator's rate, the effectivity range on both problems and
its band (max / min).

Part 2: the estimator's time against the solve's (assemble + linear solve)
on one Voronoi mesh, VEM and PolyDG p = 1, 2, best of ``--repeat``,
interleaved in one process.

Run::

    PYTHONPATH=src python benchmarks/adapt.py                    # both parts, max 6000 dofs
    PYTHONPATH=src python benchmarks/adapt.py --max-ndofs 20000 --json out.json
    PYTHONPATH=src python benchmarks/adapt.py --skip-study --cells 20000
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import time

import numpy as np


def _fmt(v, nd=3):
    if v is None:
        return "-"
    if isinstance(v, list):
        return "-".join(f"{x:.2f}" for x in v)
    return f"{v:.{nd}f}"


def study(args):
    from polyrefine import studies

    t0 = time.perf_counter()
    res = studies.lshape_study(
        max_ndofs=args.max_ndofs,
        theta=args.theta,
        classifier=args.model,
        mesh=studies.lshape_mesh(args.n, args.initial),
    )
    took = time.perf_counter() - t0
    print(
        f"L-shape, residual estimator + bulk (theta {args.theta}), up to {args.max_ndofs} dofs, "
        f"{res['settings']['initial_cells']} initial {args.initial}, classifier {args.model}: {took:.1f} s"
    )
    head = (
        "method",
        "strategy",
        "steps",
        "ndofs",
        "uniform",
        "rate",
        "rate 2nd half",
        "est. rate",
        "eff L",
        "band L",
        "eff smooth",
        "band smooth",
        "valid",
    )
    print(" | ".join(head))
    for r in res["table"]:
        print(
            " | ".join(
                [
                    r["method"],
                    r["strategy"],
                    str(r["steps"]),
                    str(r["ndofs"]),
                    _fmt(r["rate_uniform"]),
                    _fmt(r["rate"]),
                    _fmt(r["rate_asymptotic"]),
                    _fmt(r["estimator_rate_asymptotic"]),
                    _fmt(r["effectivity_lshape"]),
                    _fmt(r["band_lshape"], 2),
                    _fmt(r["effectivity_smooth"]),
                    _fmt(r["band_smooth"], 2),
                    str(r["final_valid"]),
                ]
            )
        )
    res.pop("meshes")
    return res


def cost(args):
    import polyrefine as pr

    mesh = pr.meshes.voronoi(args.cells, rng=0)
    prob = pr.problems.get("sine")
    out = {}
    for label, method, degree in (("vem", "vem", None), ("dg p=1", "dg", 1), ("dg p=2", "dg", 2)):
        best_solve = best_est = np.inf
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            sol = pr.solve(mesh, prob, method, degree)
            t1 = time.perf_counter()
            pr.estimators.residual(sol, prob)
            t2 = time.perf_counter()
            best_solve, best_est = min(best_solve, t1 - t0), min(best_est, t2 - t1)
        out[label] = {"solve_s": best_solve, "estimate_s": best_est, "ratio": best_est / best_solve}
        print(
            f"{label:7s} {mesh.n_cells} cells: solve (assemble + solve) {best_solve:.3f} s, "
            f"estimate {best_est:.3f} s, ratio {best_est / best_solve:.2f}"
        )
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-ndofs", type=int, default=6000)
    ap.add_argument("--theta", type=float, default=0.5)
    ap.add_argument("--n", type=int, default=2, help="initial L-shape mesh: 3 n^2 squares")
    ap.add_argument(
        "--initial",
        default="squares",
        choices=["squares", "triangles"],
        help="initial L-shape mesh: squares or the squares split into triangles",
    )
    ap.add_argument("--model", default="cnn4")
    ap.add_argument("--cells", type=int, default=20000, help="Voronoi cells of the cost part")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-study", action="store_true")
    ap.add_argument("--skip-cost", action="store_true")
    ap.add_argument("--json", help="write the numbers here")
    args = ap.parse_args()
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")
    out = {}
    if not args.skip_study:
        out["study"] = study(args)
    if not args.skip_cost:
        out["cost"] = cost(args)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
