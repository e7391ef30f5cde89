"""Time polyrefine.quality.metrics on a large Voronoi mesh (default 10^6 cells).

    .venv/bin/python benchmarks/quality.py [--cells 1000000] [--sample 20000]

The mesh is ``polyrefine.meshes.voronoi(n)`` when that generator exists,
else a Voronoi mesh of (0, 1)^2 tiled by translation (the metrics only need
the polygons). Prints the time of the six metrics, of the exact inscribed
circles alone, and compares the exact inscribed-circle method with shapely's
``maximum_inscribed_circle`` (tolerance 1e-7 diam) on a sample of cells:
per-cell time ratio and the largest difference relative to the diameter.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from polyrefine import geometry, quality


def big_polygons(n_cells, rng=0):
    """Ragged ``(xy, offsets)`` of about ``n_cells`` convex Voronoi cells."""
    try:
        from polyrefine import meshes

        t = time.perf_counter()
        mesh = meshes.voronoi(n_cells, rng=rng)
        print(f"mesh: polyrefine.meshes.voronoi({n_cells}) in {time.perf_counter() - t:.1f} s")
        return mesh.points[mesh.connectivity], mesh.offsets
    except (ImportError, AttributeError):
        pass
    from scipy.spatial import Voronoi

    tile = 10_000
    gen = np.random.default_rng(rng)
    seeds = gen.random((tile, 2))
    vor = Voronoi(np.vstack([seeds, seeds * [-1, 1], seeds * [1, -1], [2, 0] + seeds * [-1, 1], [0, 2] + seeds * [1, -1]]))
    polys = []
    for r in vor.point_region[:tile]:
        p = vor.vertices[vor.regions[r]]
        polys.append(p if geometry.signed_area([p])[0] > 0 else p[::-1])
    xy, off = geometry.ragged(polys)
    reps = int(np.ceil(n_cells / tile))
    k = int(np.ceil(np.sqrt(reps)))
    shifts = np.array([[i, j] for i in range(k) for j in range(k)][:reps], float)
    xy = (xy[None] + shifts[:, None]).reshape(-1, 2)
    offsets = np.r_[0, (off[1:][None] + off[-1] * np.arange(reps)[:, None]).ravel()]
    print(f"mesh: {tile}-cell Voronoi mesh tiled {reps} times")
    return xy, offsets


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=1_000_000)
    ap.add_argument("--sample", type=int, default=20_000, help="cells for the shapely comparison")
    args = ap.parse_args(argv)
    xy, offsets = big_polygons(args.cells)
    n = len(offsets) - 1
    sizes = np.diff(offsets)
    print(f"{n} cells, vertices per cell: mean {sizes.mean():.2f}, max {sizes.max()}")

    t = time.perf_counter()
    m = quality.metrics((xy, offsets))
    t_all = time.perf_counter() - t
    t = time.perf_counter()
    r = quality.inscribed_radius(xy, offsets)
    t_ir = time.perf_counter() - t
    print(f"quality.metrics (6 metrics): {t_all:.2f} s  ({1e6 * t_all / n:.2f} us/cell)")
    print(f"  of which exact inscribed circles: {t_ir:.2f} s  ({1e6 * t_ir / n:.2f} us/cell)")
    for k, v in quality.summary(m).items():
        print(f"  {k:<4} min {v['min']:.4f}  mean {v['mean']:.4f}  median {v['median']:.4f}")

    sample = np.random.default_rng(1).choice(n, size=min(args.sample, n), replace=False)
    sample.sort()
    t = time.perf_counter()
    r_shp = quality._inradius_shapely(xy, offsets, sample, 1e-7)
    t_shp = time.perf_counter() - t
    diam = geometry.diameter(xy, offsets)[sample]
    per_exact, per_shp = t_ir / n, t_shp / len(sample)
    print(
        f"shapely maximum_inscribed_circle (tol 1e-7 diam) on {len(sample)} cells: {t_shp:.2f} s "
        f"({1e6 * per_shp:.1f} us/cell) -> {per_shp / per_exact:.1f}x slower than exact; "
        f"est. {per_shp * n:.0f} s for all {n} cells"
    )
    print(f"  max |exact - shapely| / diam = {np.max(np.abs(r[sample] - r_shp) / diam):.2e}")


if __name__ == "__main__":
    main()
