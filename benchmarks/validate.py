"""Validation benchmark: is_valid against one refinement step, and its scaling.

Usage::

    python benchmarks/validate.py [--cells 100000] [--sizes 10000 100000 1000000] [--repeat 3]

Prints, on ``meshes.voronoi(--cells, rng=0)``:

- ``is_valid / MP step``: ``mesh.is_valid(allow_holes=True)`` (the check
  ``pr.refine`` runs on its input) against one
  ``pr.refine(mesh, "mp", order="simultaneous", validate=False)``;
- ``refine validated / unvalidated``: ``pr.refine(mesh, "mp",
  order="simultaneous")`` (validation on, the default) against the same
  call with ``validate=False``;

each timed on a fresh copy of the mesh (no cached topology or geometry
carries over between runs), the three calls interleaved, best of
``--repeat`` rounds, in CPU seconds (``time.process_time``, steadier on a
shared machine; wall seconds in brackets). Then ``is_valid`` seconds on
Voronoi meshes of each of ``--sizes`` cells and the scaling exponent (slope
of log time against log cells; 1 is linear). The design asks for the
first ratio at most 0.3 and the second at most 1.3.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import polyrefine as pr
from polyrefine import meshes
from polyrefine.mesh import PolyMesh


def _fresh(mesh):
    return PolyMesh(mesh.points, (mesh.connectivity, mesh.offsets))


def _timed(fn):
    c0, w0 = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - c0, time.perf_counter() - w0


def ratios(n_cells, repeat):
    mesh = meshes.voronoi(n_cells, rng=0)
    runs = {
        "is_valid": lambda m: m.is_valid(allow_holes=True, raise_=True),
        "refine": lambda m: pr.refine(m, "mp", order="simultaneous", validate=False),
        "refine+validate": lambda m: pr.refine(m, "mp", order="simultaneous"),
    }
    best = {k: (np.inf, np.inf) for k in runs}
    for _ in range(repeat):
        for name, fn in runs.items():
            m = _fresh(mesh)
            c, w = _timed(lambda: fn(m))
            best[name] = (min(best[name][0], c), min(best[name][1], w))
    print(f"# meshes.voronoi({n_cells}, rng=0): {mesh.n_cells} cells; CPU s, best of {repeat} interleaved (wall s)")
    for name, (c, w) in best.items():
        print(f"{name:18s} {c:8.3f} s  ({w:.3f} s)")
    r1 = best["is_valid"][0] / best["refine"][0]
    r2 = best["refine+validate"][0] / best["refine"][0]
    print(
        f"is_valid / MP step               {r1:.3f}   (target <= 0.3; wall {best['is_valid'][1] / best['refine'][1]:.3f})"
    )
    print(
        f"refine validated / unvalidated   {r2:.3f}   (target <= 1.3; wall {best['refine+validate'][1] / best['refine'][1]:.3f})"
    )


def scaling(sizes, repeat):
    print(f"# is_valid(allow_holes=True) on meshes.voronoi(n, rng=0); CPU s, best of {repeat} (wall s)")
    cells, secs = [], []
    for n in sizes:
        mesh = meshes.voronoi(n, rng=0)
        best_c, best_w = np.inf, np.inf
        for _ in range(repeat):
            m = _fresh(mesh)
            c, w = _timed(lambda: m.is_valid(allow_holes=True, raise_=True))
            best_c, best_w = min(best_c, c), min(best_w, w)
        print(f"{mesh.n_cells:9d} cells  {best_c:8.3f} s  ({best_w:.3f} s)")
        cells.append(mesh.n_cells)
        secs.append(best_c)
    if len(cells) > 1:
        slope = np.polyfit(np.log(cells), np.log(secs), 1)[0]
        print(f"scaling exponent {slope:.2f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cells", type=int, default=100000)
    ap.add_argument("--sizes", type=int, nargs="*", default=[10000, 100000, 1000000])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"# load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    ratios(args.cells, args.repeat)
    if args.sizes:
        scaling(args.sizes, args.repeat)


if __name__ == "__main__":
    main()
