"""Time the mesh generators and the validity check at 10^5 and 10^6 cells.

Run: ``.venv/bin/python benchmarks/meshes.py [--sizes 100000 1000000] [--lloyd-iterations 3]``

Prints, per size, the time to build a bounded Voronoi mesh, a Lloyd-smoothed
mesh (a few Lloyd updates only at these sizes: each update is one Voronoi
build; the line says how many were done and the last Lloyd error), and
``is_valid``: wall-clock and CPU seconds (the CPU time is the fairer number
on a shared machine) and cells per wall-clock second. Target: 10^6 Voronoi
cells in under a minute.

Measured 2026-12-12 (``--sizes 100000 1000000 --lloyd-iterations 3``, one
core of a 2-core VM whose load average was about 9, so the wall times are
inflated 3-5x; CPU seconds):

=========  ==========  ===================  ====================  ========
cells      voronoi     is_valid (voronoi)   smoothed, 3 Lloyd     is_valid
=========  ==========  ===================  ====================  ========
10^5       2.3         1.3                  9.4                   1.3
10^6       34.8        18.0                 148.6                 17.3
=========  ==========  ===================  ====================  ========

About half of the Voronoi time is qhull's Delaunay triangulation (17 s of
CPU at 10^6); a Lloyd update costs one Voronoi build. Lloyd errors at 10^6
after 0..3 updates: 0.333, 0.125, 0.075, 0.054 (PolyMesher stops at 5e-6).
"""

from __future__ import annotations

import argparse
import time

from polyrefine import meshes


def _timed(f, *args, **kwargs):
    t, c = time.perf_counter(), time.process_time()
    out = f(*args, **kwargs)
    return out, (time.perf_counter() - t, time.process_time() - c)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    p.add_argument("--lloyd-iterations", type=int, default=3, help="Lloyd updates at each size")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    print(f"{'cells':>9} {'step':<34} {'wall s':>9} {'cpu s':>9} {'cells/s':>11}")

    def row(n, what, t):
        print(f"{n:>9} {what:<34} {t[0]:9.2f} {t[1]:9.2f} {n / t[0]:11.0f}", flush=True)

    for n in args.sizes:
        m, t = _timed(meshes.voronoi, n, rng=args.seed)
        row(n, "voronoi", t)
        ok, tv = _timed(m.is_valid, raise_=True)
        row(n, "is_valid (voronoi)", tv)
        (ms, info), ts = _timed(
            meshes.smoothed_voronoi, n, rng=args.seed, iterations=args.lloyd_iterations, return_info=True
        )
        what = f"smoothed_voronoi ({info['iterations']} Lloyd upd.)"
        row(n, what, ts)
        errs = ", ".join(f"{e:.3e}" for e in info["errors"])
        print(f"{'':>9}   Lloyd errors per diagram: {errs}; converged: {info['converged']}")
        ok, tv = _timed(ms.is_valid, raise_=True)
        row(n, "is_valid (smoothed)", tv)
        e = ms.edge_lengths
        print(f"{'':>9}   smoothed: {ms.n_points} points, shortest/mean edge {e.min() / e.mean():.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
