"""The study behind the outcome-ranked labeler's criterion (docs/design.md §4.35, §4.50).

Usage::

    python benchmarks/labeling.py [--seeds 10] [--configs default gamma=0 ...] [--classifiers cnn4 cnn4-ranked]

Each configuration is a set of arguments of :func:`polyrefine.labeling.rank_cells`; the labeler itself is the
classifier (:class:`polyrefine.labeling.RankedClassifier`, the oracle that ``cnn4-ranked`` learns) of three
uniform CNN-RP and CNN-MP refinements of the seeded initial grids of the reproduction
(:func:`polyrefine.reproduce.study.seed_grids`: today's grid and ``--seeds - 1`` more of each random grid).
Shipped classifiers given by ``--classifiers`` run beside it. Printed per grid and strategy, means over the
seeds:

- ``cnt``: MP cells / CNN cells after three steps (Table 1's ratio);
- ``vem``, ``dg``: error ratio CNN / MP at equal ndofs of Poisson "sine" over the steps (VEM H1,
  PolyDG p = 1 energy; geometric mean over the common range, as the reproduction computes it; ``end``: the
  ratio at the largest common ndofs);
- ``q``: the six metrics' means on today's grid after three steps (UF CR APR MA ER NPD);

and on the meshes of ``../shared/meshes/real`` (``$POLYREFINE_REAL_MESHES``; skipped when absent): how many
have a lower VEM H1 error after one CNN-RP step, and FVCA5 mesh4_1's error against MP's.

The runs of one configuration are spread over two worker processes; the figures are deterministic.
"""

import argparse
import glob
import os
import time
from multiprocessing import Pool

import numpy as np

import polyrefine as pr
from polyrefine import classify, io, labeling, quality
from polyrefine.problems import get
from polyrefine.reproduce.sections.seeds import real_meshes_folder, seed_grids
from polyrefine.reproduce.verdicts import compare_at_equal_ndofs

PROBLEM = get("sine")
#: Named configurations (arguments of rank_cells); ``key=value`` on the command line adds one.
CONFIGS = {
    "default": {},
    "quality-only": {"gamma": 0.0},  # session 2's criterion: beta 0.15, no error term
    "gamma=0.2": {"gamma": 0.2},
    "gamma=0.5": {"gamma": 0.5},
    "gamma=1": {"gamma": 1.0},
    "beta=0.25": {"beta": 0.25},
}


def _error(mesh, method):
    s = pr.solve(mesh, PROBLEM, method)
    return s.ndofs, s.errors(PROBLEM)["h1" if method == "vem" else "energy"]


def _sequence(mesh, strategy, clf, steps):
    out = [mesh]
    for _ in range(steps):
        out.append(pr.refine(out[-1], strategy, classifier=clf, order="sequential"))
    return out


def _classifier(spec):
    """A configuration's oracle; a shipped name; ``NAME:label`` / ``NAME:rule`` / ``NAME:guarded``, that model with the given
    decision (docs/design.md §4.51)."""
    if isinstance(spec, dict):
        return labeling.RankedClassifier(**spec)
    if ":" in spec:
        name, decision = spec.rsplit(":", 1)
        return classify.load(name, decision=decision)
    return spec


def _grid_job(args):
    name, spec, grid, i, mesh, steps = args
    clf = _classifier(spec)
    mp = _sequence(mesh, "mp", None, steps)
    mp_err = {meth: np.array([_error(m, meth) for m in mp]) for meth in ("vem", "dg")}
    res = {}
    for strategy in ("cnn-rp", "cnn-mp"):
        seq = _sequence(mesh, strategy, clf, steps)
        r = {"count": mp[-1].n_cells / seq[-1].n_cells}
        if i == 0:
            r["q"] = {k: float(v.mean()) for k, v in quality.metrics(seq[-1]).items()}
        for meth in ("vem", "dg"):
            a, b = np.array([_error(m, meth) for m in seq]), mp_err[meth]
            cmp = compare_at_equal_ndofs(a[:, 0], a[:, 1], b[:, 0], b[:, 1])
            r[meth], r[meth + "_end"] = cmp["mean_ratio"], cmp["end_ratio"]
        res[strategy] = r
    return name, grid, res


def _real_job(args):
    name, spec, path = args
    m = io.read(path)
    return (name, os.path.basename(path), _error(m, "vem")[1], _error(pr.refine(m, "mp"), "vem")[1],
            _error(pr.refine(m, "cnn-rp", classifier=_classifier(spec)), "vem")[1])


def parse_config(text):
    if text in CONFIGS:
        return text, CONFIGS[text]
    kw = {}
    for part in text.split(","):
        k, v = part.split("=")
        kw[k.strip()] = v.strip().lower() == "true" if v.strip().lower() in ("true", "false") else float(v)
    return text, kw


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="initial grids per random grid (today's included)")
    ap.add_argument("--configs", nargs="*", default=["default", "quality-only"],
                    help=f"named ({', '.join(CONFIGS)}) or key=value[,key=value] arguments of rank_cells")
    ap.add_argument("--classifiers", nargs="*", default=["cnn4", "cnn4-ranked"],
                    help="shipped classifiers beside (NAME:label, NAME:rule or NAME:guarded sets the decision)")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--grids", nargs="*", default=None, help="a subset of the seeded grids (default: all four)")
    ap.add_argument("--no-real", action="store_true", help="skip the real meshes")
    args = ap.parse_args()
    runs = [(c, c) for c in args.classifiers] + [parse_config(c) for c in args.configs]
    grids = seed_grids(args.seeds)
    if args.grids:
        grids = {g: grids[g] for g in args.grids}
    jobs = [(name, spec, g, i, m, args.steps) for name, spec in runs for g, lst in grids.items()
            for i, (_, m) in enumerate(lst)]
    folder = real_meshes_folder()
    files = [] if args.no_real else sorted(glob.glob(str(folder / "*.npz")))
    t0 = time.perf_counter()
    with Pool(2) as pool:
        out = pool.map(_grid_job, jobs, chunksize=1)
        real = pool.map(_real_job, [(name, spec, f) for name, spec in runs for f in files], chunksize=1)
    print(f"{args.seeds} seeds, {args.steps} steps, {time.perf_counter() - t0:.0f} s; "
          f"q = means of {' '.join(quality.METRICS)} on today's grid")
    for name, _ in runs:
        print(f"== {name}")
        for g in grids:
            rows = [r for n, gg, r in out if n == name and gg == g]
            line = f"  {g[:10]:10s}"
            for s in ("cnn-rp", "cnn-mp"):
                c, v, d, de = (np.mean([r[s][k] for r in rows]) for k in ("count", "vem", "dg", "dg_end"))
                sd = np.std([r[s]["count"] for r in rows])
                q = next(r[s]["q"] for r in rows if "q" in r[s])
                line += (f" | {s} cnt {c:.2f}±{sd:.2f} vem {v:.3f} dg {d:.3f} (end {de:.3f}) q "
                         + " ".join(f"{q[k]:.3f}" for k in quality.METRICS))
            print(line)
        rr = [r for r in real if r[0] == name]
        if not rr:
            print("  real meshes: skipped" if args.no_real else f"  real meshes: {folder} absent")
            continue
        m41 = next((r for r in rr if r[1].startswith("fvca5_mesh4_1")), None)
        print(f"  real meshes: CNN-RP lowers the VEM H1 error on {sum(r[4] < r[2] for r in rr)}/{len(rr)}"
              + (f"; mesh4_1 {m41[2]:.4f} -> {m41[4]:.4f} (MP {m41[3]:.4f})" if m41 else ""))


if __name__ == "__main__":
    main()
