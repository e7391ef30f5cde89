"""Time polyrefine.quality.metrics on a large Voronoi mesh (default 10^6 cells).

    .venv/bin/python benchmarks/quality.py [--cells 1000000] [--sample 20000] [--direct]

The polygons are a 10^4-cell Voronoi mesh of (0, 1)^2 copied by unit
translations (the metrics only need the polygons), or with ``--direct`` one
``polyrefine.meshes.voronoi(n)``. Prints wall and CPU time (the CPU time is
the robust number on a shared machine) of the six metrics, of the exact
inscribed circles alone, and compares the exact inscribed-circle method with shapely's
``maximum_inscribed_circle`` (tolerance 1e-7 diam) on a sample of cells:
per-cell time ratio and the largest difference relative to the diameter.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from polyrefine import geometry, quality


def big_polygons(n_cells, tile=10_000, direct=False, rng=0):
    """Ragged ``(xy, offsets)`` of about ``n_cells`` convex Voronoi cells.

    A ``tile``-cell Voronoi mesh of (0, 1)^2 (``polyrefine.meshes.voronoi``
    if available, else scipy with seeds reflected across the sides), copied
    by unit translations; with ``direct`` one ``meshes.voronoi(n_cells)``.
    """
    t = time.perf_counter()
    try:
        from polyrefine import meshes

        mesh = meshes.voronoi(n_cells if direct else min(tile, n_cells), rng=rng)
        xy, off = mesh.points[mesh.connectivity], mesh.offsets
        source = "polyrefine.meshes.voronoi"
    except (ImportError, AttributeError):
        from scipy.spatial import Voronoi

        seeds = np.random.default_rng(rng).random((tile, 2))
        mirrored = [seeds, seeds * [-1, 1], seeds * [1, -1], [2, 0] + seeds * [-1, 1], [0, 2] + seeds * [1, -1]]
        vor = Voronoi(np.vstack(mirrored))
        polys = []
        for r in vor.point_region[:tile]:
            p = vor.vertices[vor.regions[r]]
            polys.append(p if geometry.signed_area([p])[0] > 0 else p[::-1])
        xy, off = geometry.ragged(polys)
        source = "scipy Voronoi"
    n0 = len(off) - 1
    reps = int(np.ceil(n_cells / n0))
    if reps > 1:
        k = int(np.ceil(np.sqrt(reps)))
        shifts = np.array([[i, j] for i in range(k) for j in range(k)][:reps], float)
        xy = (xy[None] + shifts[:, None]).reshape(-1, 2)
        off = np.r_[0, (off[1:][None] + off[-1] * np.arange(reps)[:, None]).ravel()]
    print(f"mesh: {source} with {n0} cells, {reps} translated copies, built in {time.perf_counter() - t:.1f} s")
    return xy, off


def timed(f, *args):
    """Run ``f(*args)``; return (result, wall seconds, CPU seconds of this process)."""
    w, c = time.perf_counter(), time.process_time()
    out = f(*args)
    return out, time.perf_counter() - w, time.process_time() - c


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=1_000_000)
    ap.add_argument("--sample", type=int, default=20_000, help="cells for the shapely comparison")
    ap.add_argument("--direct", action="store_true", help="one meshes.voronoi(cells) instead of translated tiles")
    args = ap.parse_args(argv)
    xy, offsets = big_polygons(args.cells, direct=args.direct)
    n = len(offsets) - 1
    sizes = np.diff(offsets)
    print(f"{n} cells, vertices per cell: mean {sizes.mean():.2f}, max {sizes.max()}")

    m, t_all, c_all = timed(quality.metrics, (xy, offsets))
    r, t_ir, c_ir = timed(quality.inscribed_radius, xy, offsets)
    print(f"quality.metrics (6 metrics): wall {t_all:.2f} s, CPU {c_all:.2f} s ({1e6 * c_all / n:.2f} us/cell CPU)")
    print(f"  exact inscribed circles alone: wall {t_ir:.2f} s, CPU {c_ir:.2f} s ({1e6 * c_ir / n:.2f} us/cell CPU)")
    for k, v in quality.summary(m).items():
        print(f"  {k:<4} min {v['min']:.4f}  mean {v['mean']:.4f}  median {v['median']:.4f}")

    sample = np.random.default_rng(1).choice(n, size=min(args.sample, n), replace=False)
    sample.sort()
    r_shp, t_shp, c_shp = timed(quality._inradius_shapely, xy, offsets, sample, 1e-7)
    diam = geometry.diameter(xy, offsets)[sample]
    per_exact, per_shp = c_ir / n, c_shp / len(sample)
    print(
        f"shapely maximum_inscribed_circle (tol 1e-7 diam) on {len(sample)} cells: wall {t_shp:.2f} s, CPU {c_shp:.2f} s "
        f"({1e6 * per_shp:.1f} us/cell CPU) -> {per_shp / per_exact:.1f}x the exact method's CPU time per cell; "
        f"est. {per_shp * n:.0f} s for all {n} cells"
    )
    print(f"  max |exact - shapely| / diam = {np.max(np.abs(r[sample] - r_shp) / diam):.2e}")


if __name__ == "__main__":
    main()
