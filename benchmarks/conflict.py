"""The label study's count and quality targets (``benchmarks/labeling.py`` TARGETS) exclude each other on the paper's
triangle grid (docs/design.md#label-targets).

Usage::

    python benchmarks/conflict.py [--strategy cnn-mp] [--steps 3]
    python benchmarks/conflict.py --search-voronoi

``--search-voronoi`` is the contrast: on the paper's Voronoi grid (CNN-RP, sequential order, as the
reproduction) it looks for a labelling that meets both targets (MP / CNN-RP >= 3 and 5 of 6 metrics at
least ``cnn4``'s). Every cell there has its own shape, so any per-cell labelling is a classifier's. Greedy
coordinate search: the labels of the first two steps, cell by cell, start from the labeler's and change
where the target tuple (count met, metrics at least ``cnn4``'s, summed shortfall) improves; the third step
takes ``cnn4``'s labels. Two sweeps.

Enumerates every labelling of the paper's triangle grid that gives one label to each class of cells at
each step, a class being the cells equal up to translation, scaling and the eight symmetries of the square
(hanging nodes included), and tries every distinct rule for it (labels 3 to the cell's vertex count:
``L' = min(L, n)``, so larger labels
repeat a rule). A choice exists only for cells with more than three vertices, so the first step (triangles)
has none. Each labelling is refined by the engine (:func:`polyrefine.refine`, the strategy given, with a
classifier that answers the class's label) and scored as ``benchmarks/labeling.py --targets`` scores ``cnn4-ranked``:

- the count target, MP cells / CNN cells after the steps >= 4.5 (CNN-MP; 3 for CNN-RP);
- the quality target, the mean of each of the six metrics at least as close to 1 as with ``cnn4`` on at
  least 5 of 6.

Printed: how many labellings meet each target, and the largest number of metrics at least ``cnn4``'s among
the labellings that meet the count target. The enumeration is exhaustive over class-level labellings, so it
covers every classifier whose label is a function of the cell's shape up to those transformations:
``cnn4-ranked`` is one (its image is scaled to the cell's bounding box and put in a canonical pose of the
eight symmetries, and it does not see hanging nodes, so its classes are coarser still).
"""

import argparse
import collections
import itertools
import time

import numpy as np

import polyrefine as pr
from polyrefine import quality
from polyrefine.refinement.points import straight_vertices
from polyrefine.reproduce.sections.seeds import seed_grids

TARGET = {"cnn-mp": 4.5, "cnn-rp": 3.0}


def signature(p, decimals=6):
    """The polygon up to translation, scaling and the eight symmetries of the square, the transformations
    that leave ``cnn4-ranked``'s label unchanged (raster normalization and the canonical-pose layer): the
    least, over the eight, of its vertices (hanging nodes included) scaled into the unit square, read
    counter-clockwise from the lowest-leftmost one. Returns (vertex count, corner count, that tuple)."""
    p = np.asarray(p, dtype=float)
    n_corners = int((~straight_vertices(p[None])[0]).sum())
    best = None
    for t in range(8):
        q = p[:, ::-1] if t >= 4 else p  # a mirror (x <-> y) ...
        for _ in range(t % 4):  # ... then quarter turns
            q = np.c_[-q[:, 1], q[:, 0]]
        if t >= 4:
            q = q[::-1]  # the mirror reversed the orientation
        q = q - q.min(axis=0)
        q = np.round(q / q.max(), decimals) + 0.0
        k = np.lexsort((q[:, 1], q[:, 0]))[0]
        key = tuple(np.roll(q, -k, axis=0).ravel())
        best = key if best is None or key < best else best
    return len(p), n_corners, best


class ByClass:
    """A classifier answering ``table[signature]``, else the cell's corner count."""

    def __init__(self, table):
        self.table = table

    def predict(self, polygons):
        out = []
        for p in polygons:
            s = signature(p)
            out.append(self.table.get(s, s[1]))
        return np.array(out, dtype=np.int64)


def classes(mesh):
    """The classes of ``mesh``'s cells with a choice (more than three vertices), with their cell counts."""
    return collections.Counter(s for s in map(signature, mesh.polygons()) if s[0] > 3)


def enumerate_labellings(m0, strategy, steps):
    """``[(labels per step, n_cells, metric means)]`` for every class-level labelling of ``steps`` steps."""
    out = []

    def walk(mesh, step, chosen):
        if step == steps:
            out.append((chosen, mesh.n_cells, {k: float(np.mean(v)) for k, v in quality.metrics(mesh).items()}))
            return
        cls = sorted(classes(mesh))
        for labels in itertools.product(*[range(3, c[0] + 1) for c in cls]):
            walk(
                pr.refine(mesh, strategy, classifier=ByClass(dict(zip(cls, labels, strict=True)))),
                step + 1,
                chosen + (tuple(zip(cls, labels, strict=True)),),
            )

    walk(m0, 0, ())
    return out


class ByCentroid:
    """A classifier answering ``table[key]`` for a polygon (key: its vertex mean, rounded), else ``default``'s."""

    def __init__(self, table, default):
        self.table, self.default = table, default

    @staticmethod
    def key(p):
        return tuple(np.round(np.asarray(p, dtype=float).mean(axis=0), 9))

    def predict(self, polygons):
        polys = list(polygons)
        out = np.asarray(self.default.predict(polys), dtype=np.int64)
        for i, p in enumerate(polys):
            out[i] = self.table.get(self.key(p), out[i])
        return out


def search_voronoi(sweeps=2, order="sequential"):
    """The greedy search of ``--search-voronoi``; prints each improvement and the result."""
    from polyrefine import classify, labeling

    strategy = "cnn-rp"
    m0 = seed_grids(1)["voronoi"][0][1]
    mp = m0
    for _ in range(3):
        mp = pr.refine(mp, "mp")
    budget = mp.n_cells / TARGET[strategy]
    cnn4 = classify.load("cnn4")
    ref = m0
    for _ in range(3):
        ref = pr.refine(ref, strategy, classifier=cnn4, order=order)
    ref_q = {k: float(np.mean(v)) for k, v in quality.metrics(ref).items()}
    oracle = labeling.RankedClassifier()
    tables = [{}, {}]

    def run():
        m = m0
        meshes = [m0]
        for step in range(3):
            clf = ByCentroid(tables[step], oracle) if step < 2 else cnn4
            m = pr.refine(m, strategy, classifier=clf, order=order)
            meshes.append(m)
        q = {k: float(np.mean(v)) for k, v in quality.metrics(m).items()}
        return (
            meshes,
            (m.n_cells <= budget, sum(q[k] >= ref_q[k] for k in q), sum(min(0.0, q[k] - ref_q[k]) for k in q)),
            q,
        )

    meshes, best, q = run()
    print(
        f"Voronoi, CNN-RP {order}: MP {mp.n_cells} cells, budget {budget:.0f} (MP / CNN-RP >= 3); cnn4 "
        f"{ref.n_cells} cells; start (labeler, labeler, cnn4): {meshes[-1].n_cells} cells, {best[1]} of 6"
    )
    t0 = time.perf_counter()
    for sweep in range(sweeps):
        for step in (0, 1):
            for p in meshes[step].polygons():
                key = ByCentroid.key(p)
                for L in range(3, len(p) + 1):
                    old = tables[step].get(key)
                    tables[step][key] = L
                    new_meshes, score, new_q = run()
                    if score > best:
                        best, meshes, q = score, new_meshes, new_q
                        print(
                            f"  sweep {sweep} step {step + 1}: a cell -> {L}: {meshes[-1].n_cells} cells, "
                            f"{score[1]} of 6 ({time.perf_counter() - t0:.0f} s)",
                            flush=True,
                        )
                    elif old is None:
                        del tables[step][key]
                    else:
                        tables[step][key] = old
    n = meshes[-1].n_cells
    print(
        f"found: {n} cells (MP / CNN-RP {mp.n_cells / n:.2f}), {best[1]} of 6 metrics at least cnn4's; "
        "differences: " + " ".join(f"{k} {q[k] - ref_q[k]:+.4f}" for k in q)
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strategy", default="cnn-mp", choices=sorted(TARGET))
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--search-voronoi", action="store_true", help="the contrast on the Voronoi grid (CNN-RP)")
    args = ap.parse_args(argv)
    if args.search_voronoi:
        search_voronoi()
        return
    m0 = seed_grids(1)["triangles"][0][1]
    mp = m0
    for _ in range(args.steps):
        mp = pr.refine(mp, "mp")
    ref = m0
    for _ in range(args.steps):
        ref = pr.refine(ref, args.strategy, classifier="cnn4")
    ref_q = {k: float(np.mean(v)) for k, v in quality.metrics(ref).items()}
    t0 = time.perf_counter()
    rows = enumerate_labellings(m0, args.strategy, args.steps)
    dt = time.perf_counter() - t0
    target = TARGET[args.strategy]

    def n_better(q):
        return sum(abs(1 - q[k]) <= abs(1 - ref_q[k]) + 1e-12 for k in q)

    print(
        f"triangles, {args.strategy}, {args.steps} steps: MP {mp.n_cells} cells, cnn4 {ref.n_cells} "
        f"(MP / cnn4 {mp.n_cells / ref.n_cells:.2f}); {len(rows)} class-level labellings in {dt:.0f} s"
    )
    print("cnn4's means: " + " ".join(f"{k} {v:.4f}" for k, v in ref_q.items()))
    count_ok = [r for r in rows if mp.n_cells / r[1] >= target]
    quality_ok = [r for r in rows if n_better(r[2]) >= 5]
    both = [r for r in count_ok if n_better(r[2]) >= 5]
    print(f"count >= {target}: {len(count_ok)}; quality on >= 5 of 6: {len(quality_ok)}; both: {len(both)}")
    if count_ok:
        hist = collections.Counter(n_better(r[2]) for r in count_ok)
        print(
            "metrics at least cnn4's, among the count-meeting labellings: "
            + ", ".join(f"{k} of 6: {hist[k]}" for k in sorted(hist))
        )
        print(
            "labellings among them with the metric below cnn4's: "
            + " ".join(f"{k} {sum(r[2][k] < ref_q[k] - 1e-12 for r in count_ok)}" for k in ref_q)
        )
        best = max(count_ok, key=lambda r: (n_better(r[2]), -r[1]))
        print(
            f"best of them: {best[1]} cells (MP / CNN {mp.n_cells / best[1]:.2f}), differences from cnn4: "
            + " ".join(f"{k} {best[2][k] - ref_q[k]:+.4f}" for k in ref_q)
        )
    for r in quality_ok:
        print(f"quality-meeting labelling: {r[1]} cells (MP / CNN {mp.n_cells / r[1]:.2f}), {n_better(r[2])} of 6")


if __name__ == "__main__":
    main()
