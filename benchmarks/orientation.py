"""Orientation invariance of every shipped classifier (a target of the outcome-ranked labels: benchmarks/labeling.py).

For each model and each set of cells: the fraction of cells whose label is the same for the cell and its
seven images under rotations by 90, 180, 270 degrees and the mirrors (the eight symmetries of the square,
which the rasterizer maps exactly onto the same symmetries of the image: checked here too), and the
classification time of the cells (best of ``--repeat``; interleaved, so that the load is the same).

Cell sets: synthetic perturbed polygons (``polyrefine.shapes.generate``, labels 3-6, 500 each, seed 7:
the distribution of the synthetic models' test sets), the 2,000 cells of ``pr.meshes.voronoi(2000, rng=8)``
and the cells of every mesh of ``../shared/meshes/real`` (or ``$POLYREFINE_REAL_MESHES``) when that folder exists.

    PYTHONPATH=src python benchmarks/orientation.py [--repeat 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import polyrefine as pr
from polyrefine import classify, raster, shapes
from polyrefine.classify.base import d4_transforms
from polyrefine.ragged import Ragged
from polyrefine.ragged import polygons as as_polygons

REAL = Path(
    os.environ.get("POLYREFINE_REAL_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes" / "real")
)


transforms = d4_transforms


def raster_equivariant(xy, offsets):
    """Whether rasterize(T(P)) == T(rasterize(P)) for the eight symmetries T, cell by cell."""
    base = raster.rasterize((xy, offsets))
    ok = np.ones(len(base), dtype=bool)
    for (k, mirror), p in transforms(xy):
        img = raster.rasterize((p, offsets))
        ref = np.rot90(base, k, axes=(1, 2))
        if mirror:
            ref = ref[:, :, ::-1]
        ok &= (img == ref).all(axis=(1, 2))
    return ok


def invariance(clf, xy, offsets):
    """Fraction of cells with one label under the eight symmetries, and the seconds of one classification."""
    labels = []
    t = np.inf
    for _, p in transforms(xy):
        t0 = time.perf_counter()
        labels.append(np.asarray(clf.predict((p, offsets))))
        t = min(t, time.perf_counter() - t0)
    L = np.stack(labels)
    return float(np.mean((L == L[0]).all(axis=0))), t


def cell_sets():
    sets = {}
    d = shapes.generate((3, 4, 5, 6), 500, rng=7)
    sets["synthetic (2000)"] = (d.xy, d.offsets)
    xy, rag = as_polygons(pr.meshes.voronoi(2000, rng=8))
    sets["voronoi(2000, rng=8)"] = (xy, rag.offsets)
    if REAL.is_dir():
        parts = []
        for f in sorted(REAL.glob("*.npz")):
            xy, rag = as_polygons(pr.io.read(f))
            parts.append((xy, rag.sizes))
        if parts:
            xy = np.concatenate([a for a, _ in parts])
            sizes = np.concatenate([s for _, s in parts])
            sets[f"real meshes ({sizes.size})"] = (xy, Ragged.from_sizes(sizes).offsets)
    else:
        print(f"{REAL} is absent: no real-mesh cells")
    return sets


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--models", default=None, help="comma-separated (default: every shipped CNN)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    models = args.models.split(",") if args.models else [m for m in classify.available() if m.startswith("cnn")]
    sets = cell_sets()
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    out = {"uptime": os.getloadavg(), "raster_equivariant": {}, "invariance": {}, "seconds": {}}
    for name, (xy, off) in sets.items():
        out["raster_equivariant"][name] = float(raster_equivariant(xy, off).mean())
        print(f"raster(T(P)) == T(raster(P)) on {name}: {100 * out['raster_equivariant'][name]:.2f}% of cells")
    clfs = {m: classify.resolve(m) for m in models}
    for m in models:
        out["invariance"][m], out["seconds"][m] = {}, {}
    for _ in range(max(1, args.repeat)):
        for name, (xy, off) in sets.items():
            for m in models:  # interleaved: every model sees the same load
                frac, t = invariance(clfs[m], xy, off)
                out["invariance"][m][name] = frac
                out["seconds"][m][name] = min(t, out["seconds"][m].get(name, np.inf))
    names = list(sets)
    print(f"load average {out['uptime']}")
    print("| model | " + " | ".join(names) + " | time on voronoi cells (s) |")
    print("|---|" + "---|" * (len(names) + 1))
    for m in models:
        print(
            f"| {m} | "
            + " | ".join(f"{100 * out['invariance'][m][n]:.1f}%" for n in names)
            + f" | {out['seconds'][m][names[1]]:.3f} |"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
