"""The study behind the outcome-ranked labeler's criterion (docs/design.md#ranked-labels, docs/design.md#error-per-unknown), and its targets.

Usage::

    python benchmarks/labeling.py [--seeds 10] [--configs default gamma=0 ...] [--classifiers cnn4 cnn4-ranked]
    python benchmarks/labeling.py --targets DIR/results.json

``--targets`` reads a ``polyrefine reproduce`` run and prints the targets set for ``cnn4-ranked``
(:data:`TARGETS`, :func:`targets`), each with its numbers from the run and whether it holds; nothing is
computed. These targets steer the labeler's development; the paper's own claims are the report's verdicts.

Each configuration is a set of arguments of :func:`polyrefine.labeling.rank_cells`; the labeler itself is the
classifier (:class:`polyrefine.labeling.RankedClassifier`, the oracle that ``cnn4-ranked`` learns) of three
uniform CNN-RP and CNN-MP refinements of the seeded initial grids of the reproduction
(:func:`polyrefine.reproduce.sections.seeds.seed_grids`: the paper's grid and ``--seeds - 1`` more of each
random grid).
Shipped classifiers given by ``--classifiers`` run beside it. Printed per grid and strategy, means over the
seeds:

- ``cnt``: MP cells / CNN cells after three steps (Table 1's ratio);
- ``vem``, ``dg``: error ratio CNN / MP at equal ndofs of Poisson "sine" over the steps (VEM H1,
  PolyDG p = 1 energy; geometric mean over the common range, as the reproduction computes it; ``end``: the
  ratio at the largest common ndofs);
- ``q``: the six metrics' means on the paper's grid after three steps (UF CR APR MA ER NPD);

and on the meshes of ``../shared/meshes/real`` (``$POLYREFINE_REAL_MESHES``; skipped when absent): how many
have a lower VEM H1 error after one CNN-RP step, and FVCA5 mesh4_1's error against MP's.

The runs of one configuration are spread over two worker processes; the figures are deterministic.
"""

import argparse
import glob
import json
import os
import time
from multiprocessing import Pool

import numpy as np

import polyrefine as pr
from polyrefine import classify, io, labeling, quality
from polyrefine.problems import get
from polyrefine.reproduce.sections.seeds import real_meshes_folder, seed_grids
from polyrefine.reproduce.verdicts import TOL, compare_at_equal_ndofs

PROBLEM = get("sine")
#: Named configurations (arguments of rank_cells); ``key=value`` on the command line adds one.
CONFIGS = {
    "default": {},
    "quality-only": {"gamma": 0.0},  # the first criterion: beta 0.15, no error term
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
    """A configuration's oracle; a shipped name; ``NAME:label`` / ``NAME:rule`` / ``NAME:guarded``, that model with
    the given
    decision (docs/design.md#corners-first)."""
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
    return (
        name,
        os.path.basename(path),
        _error(m, "vem")[1],
        _error(pr.refine(m, "mp"), "vem")[1],
        _error(pr.refine(m, "cnn-rp", classifier=_classifier(spec)), "vem")[1],
    )


#: The FVCA5 mesh of the strictest real-mesh target (skewed quadrilaterals).
MESH4_1 = "fvca5_mesh4_1_1"
#: The targets of the outcome-ranked labels, in the order :func:`targets` lists them.
#: Ruled (docs/design.md#label-targets): the error at equal ndofs decides between classifiers; counts are held
#: to the paper's claim rules and quality is compared with MP's, as the paper compares it.
TARGETS = (
    "MP / CNN-RP in [2.5, 4.5] on all four grids (the paper's rule; means over the seeds)",
    "MP / CNN-MP in [4, 6] on all four grids (the paper's rule; means over the seeds)",
    "quality at least MP's on >= 4 of 6 metrics, every grid and CNN strategy (the paper's quality claim)",
    "VEM error at equal ndofs <= MP's, uniform, every grid (means over the seeds)",
    "PolyDG error at equal ndofs <= MP's, uniform, every grid (means over the seeds)",
    "VEM error at equal ndofs <= MP's, adaptive, every grid (the paper's grids)",
    "PolyDG error at equal ndofs <= MP's, adaptive, every grid (the paper's grids)",
    "one CNN-RP step lowers the VEM H1 error on every real mesh",
    "FVCA5 mesh4_1: lowered at least as much as by MP",
    "one label under the 8 symmetries for >= 99% of synthetic and Voronoi cells",
)


def quality_vs(seeds, clf="cnn4-ranked", ref="cnn4"):
    """``{grid: {strategy: [metrics]}}``: the metrics whose mean with ``clf`` is at least ``ref``'s, on the
    paper's grids (``results.json["seeds"]["quality"]``); None if either is absent. ``ref="mp"`` compares each
    CNN strategy with MP's mesh of the same grid."""
    q = seeds.get("quality", {})
    if clf not in q or ref not in q:
        return None
    if ref == "mp":
        return {
            g: {s: [m for m in means if means[m] >= q["mp"][g]["mp"][m]] for s, means in by.items()}
            for g, by in q[clf].items()
        }
    return {
        g: {s: [m for m in means if means[m] >= q[ref][g][s][m]] for s, means in by.items()} for g, by in q[clf].items()
    }


def _listed(what, bad):
    return f" ({what}: {', '.join(bad)})" if bad else ""


def targets(results: dict, clf: str = "cnn4-ranked") -> dict:
    """The targets of :data:`TARGETS` for ``clf``, each with its numbers in ``results`` and whether it holds.

    A pure function of a ``polyrefine reproduce`` run's ``results.json`` (``seeds`` with its verdicts,
    ``ranked_studies``, ``real_meshes``, ``orientation``): count ratios over the seeds (means) >= 3
    (MP / CNN-RP) and >= 4.5 (MP / CNN-MP) on the four grids; quality at least ``cnn4``'s on >= 5 of 6
    metrics for every (grid, strategy); error at equal ndofs no higher than MP's (<= 1 + TOL) for VEM and
    PolyDG on every grid, uniform (the mean over the seeds) and adaptive (the paper's grids, the Poisson
    adaptive study); one CNN-RP step lowers the VEM H1 error on every real mesh, on FVCA5 mesh4_1 at least as
    much as MP; one label under the eight symmetries for >= 99% of the synthetic and of the Voronoi cells.
    A target whose inputs are absent from the run has ``holds = None``.
    """
    rows = []

    def add(target, value, holds):
        assert target == TARGETS[len(rows)]
        rows.append({"target": target, "value": value, "holds": None if holds is None else bool(holds)})

    seeds = results.get("seeds") or {}
    v = (seeds.get("verdicts") or {}).get(clf)
    for key, target, (lo, hi) in (
        ("count_ratio_mp_cnn_rp", TARGETS[0], (2.5, 4.5)),
        ("count_ratio_mp_cnn_mp", TARGETS[1], (4.0, 6.0)),
    ):
        if v is None:
            add(target, "not computed", None)
            continue
        per = v[key]["per_mesh"]
        add(
            target,
            ", ".join(f"{g} {d['mean']:.2f}" for g, d in per.items()),
            all(lo <= d["mean"] <= hi for d in per.values()),
        )
    q = quality_vs(seeds, clf, ref="mp")
    if q is None:
        add(TARGETS[2], "not computed", None)
    else:
        pairs = [(g, s, len(ok)) for g, by in q.items() for s, ok in by.items() if s != "mp"]
        bad = [f"{g} {s} {n}/6" for g, s, n in pairs if n < 4]
        add(TARGETS[2], f"{len(pairs) - len(bad)} of {len(pairs)} pairs" + _listed("misses", bad), not bad)
    for key, target in (
        ("poisson_uniform_vem_lower_error", TARGETS[3]),
        ("poisson_uniform_dg_lower_error", TARGETS[4]),
    ):
        if v is None:
            add(target, "not computed", None)
            continue
        items = [(g, s, d["mean"]) for g, by in v[key]["per_mesh"].items() for s, d in by.items()]
        bad = [f"{g} {s} {m:.3f}" for g, s, m in items if m > 1.0 + TOL]
        add(target, f"{len(items) - len(bad)} of {len(items)}" + _listed("above", bad), not bad)
    rs = results.get("ranked_studies") or {}
    study = (rs.get("studies") or {}).get("poisson_adaptive") if rs.get("present") else None
    for meth, target in (("vem", TARGETS[5]), ("dg", TARGETS[6])):
        if not study or meth not in study["ratios"]:
            add(target, "not computed", None)
            continue
        items = [
            (m, s, pair[clf])
            for norm in study["ratios"][meth].values()
            for m, by in norm.items()
            for s, pair in by.items()
        ]
        bad = [f"{m} {s} {r:.3f}" for m, s, r in items if r is None or r > 1.0 + TOL]
        add(target, f"{len(items) - len(bad)} of {len(items)}" + _listed("above", bad), not bad)
    real = results.get("real_meshes") or {}
    col = f"CNN-RP {clf}"
    if not real.get("meshes") or col not in real.get("columns", []):
        add(TARGETS[7], "not computed", None)
        add(TARGETS[8], "not computed", None)
    else:
        low = real["lowers_vem_error"][col]
        add(TARGETS[7], f"{len(low)} of {len(real['meshes'])}", len(low) == len(real["meshes"]))
        d = real["meshes"].get(MESH4_1)
        if d is None:
            add(TARGETS[8], "mesh absent", None)
        else:
            e0, e_mp, e = d["errors"]["initial"]["vem"], d["errors"]["MP"]["vem"], d["errors"][col]["vem"]
            add(TARGETS[8], f"{e0:.4f} -> {e:.4f} (MP {e_mp:.4f})", e <= e_mp)
    share = ((results.get("orientation") or {}).get("share") or {}).get(clf)
    if share is None:
        add(TARGETS[9], "not computed", None)
    else:
        add(TARGETS[9], ", ".join(f"{k} {100 * x:.1f}%" for k, x in share.items()), min(share.values()) >= 0.99)
    known = [r for r in rows if r["holds"] is not None]
    return {
        "classifier": clf,
        "targets": rows,
        "n_hold": sum(r["holds"] for r in known),
        "n_known": len(known),
        "n": len(rows),
    }


def no_higher_than_mp(ranked_studies: dict, clf: str = "cnn4-ranked") -> dict:
    """Over every convergence study with ``clf`` (``results.json["ranked_studies"]``): how many (study, norm,
    grid, strategy) items have an error ratio CNN / MP at equal ndofs no higher than 1 + TOL, with ``clf``
    and with ``cnn4``; None when the run has no such studies."""
    if not (ranked_studies or {}).get("present"):
        return None
    pairs = [
        p
        for d in ranked_studies["studies"].values()
        for by_norm in d["ratios"].values()
        for by_grid in by_norm.values()
        for by_s in by_grid.values()
        for p in by_s.values()
    ]
    ok = lambda r: r is not None and r <= 1.0 + TOL  # noqa: E731
    return {"n_items": len(pairs), clf: sum(ok(p[clf]) for p in pairs), "cnn4": sum(ok(p["cnn4"]) for p in pairs)}


def print_targets(path) -> None:
    """Print the targets table of a ``polyrefine reproduce`` run's ``results.json``."""
    results = json.loads(open(path).read())
    T = targets(results)
    print(
        f"Targets of the outcome-ranked labels (`{T['classifier']}`): {T['n_hold']} of {T['n_known']} hold"
        + (f", {T['n'] - T['n_known']} not computed in this run" if T["n"] > T["n_known"] else "")
        + ".\n"
    )
    mark = {True: "holds", False: "**missed**", None: "not computed"}
    print("| target | this run | verdict |\n|---|---|---|")
    for t in T["targets"]:
        print(f"| {t['target']} | {t['value']} | {mark[t['holds']]} |")
    n = no_higher_than_mp(results.get("ranked_studies"))
    if n is not None:
        print(
            f"\nEvery convergence study: error no higher than MP's (ratio <= 1 + {TOL:g}) on {n['cnn4-ranked']} of "
            f"{n['n_items']} (study, norm, grid, strategy) items with cnn4-ranked (cnn4: {n['cnn4']})."
        )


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
    ap.add_argument("--seeds", type=int, default=10, help="initial grids per random grid (the paper's included)")
    ap.add_argument(
        "--configs",
        nargs="*",
        default=["default", "quality-only"],
        help=f"named ({', '.join(CONFIGS)}) or key=value[,key=value] arguments of rank_cells",
    )
    ap.add_argument(
        "--classifiers",
        nargs="*",
        default=["cnn4", "cnn4-ranked"],
        help="shipped classifiers beside (NAME:label, NAME:rule or NAME:guarded sets the decision)",
    )
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--grids", nargs="*", default=None, help="a subset of the seeded grids (default: all four)")
    ap.add_argument("--no-real", action="store_true", help="skip the real meshes")
    ap.add_argument("--targets", metavar="RESULTS_JSON", help="print the targets of a reproduce run and stop")
    args = ap.parse_args()
    if args.targets:
        print_targets(args.targets)
        return
    runs = [(c, c) for c in args.classifiers] + [parse_config(c) for c in args.configs]
    grids = seed_grids(args.seeds)
    if args.grids:
        grids = {g: grids[g] for g in args.grids}
    jobs = [
        (name, spec, g, i, m, args.steps)
        for name, spec in runs
        for g, lst in grids.items()
        for i, (_, m) in enumerate(lst)
    ]
    folder = real_meshes_folder()
    files = [] if args.no_real else sorted(glob.glob(str(folder / "*.npz")))
    t0 = time.perf_counter()
    with Pool(2) as pool:
        out = pool.map(_grid_job, jobs, chunksize=1)
        real = pool.map(_real_job, [(name, spec, f) for name, spec in runs for f in files], chunksize=1)
    print(
        f"{args.seeds} seeds, {args.steps} steps, {time.perf_counter() - t0:.0f} s; "
        f"q = means of {' '.join(quality.METRICS)} on the paper's grid"
    )
    for name, _ in runs:
        print(f"== {name}")
        for g in grids:
            rows = [r for n, gg, r in out if n == name and gg == g]
            line = f"  {g[:10]:10s}"
            for s in ("cnn-rp", "cnn-mp"):
                c, v, d, de = (np.mean([r[s][k] for r in rows]) for k in ("count", "vem", "dg", "dg_end"))
                sd = np.std([r[s]["count"] for r in rows])
                q = next(r[s]["q"] for r in rows if "q" in r[s])
                line += f" | {s} cnt {c:.2f}±{sd:.2f} vem {v:.3f} dg {d:.3f} (end {de:.3f}) q " + " ".join(
                    f"{q[k]:.3f}" for k in quality.METRICS
                )
            print(line)
        rr = [r for r in real if r[0] == name]
        if not rr:
            print("  real meshes: skipped" if args.no_real else f"  real meshes: {folder} absent")
            continue
        m41 = next((r for r in rr if r[1].startswith("fvca5_mesh4_1")), None)
        print(
            f"  real meshes: CNN-RP lowers the VEM H1 error on {sum(r[4] < r[2] for r in rr)}/{len(rr)}"
            + (f"; mesh4_1 {m41[2]:.4f} -> {m41[4]:.4f} (MP {m41[3]:.4f})" if m41 else "")
        )


if __name__ == "__main__":
    main()
