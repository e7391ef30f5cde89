"""The computations of the paper's study (sections 5-6), without any output.

:func:`compute` runs every experiment of the configuration and returns a
:class:`Study`: the JSON-ready numbers (``results``), the convergence
studies as :class:`~polyrefine.reproduce.records.ConvergenceStudy` records
(``convergence``; ``results["convergence"]`` is their JSON form), the
machine-dependent timings apart (``timings``), and the meshes the figures
draw. The independent runs are :mod:`.jobs`, spread over worker processes.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field

import numpy as np

from ..errors import ModelError
from ..mesh import PolyMesh
from .constants import (CNN_STRATEGIES, CONFUSION_MODELS, MESH_TITLES, METRIC_TITLES, METRICS,  # noqa: F401
                        SAMPLE_STRATEGIES, STRATEGIES)
from .jobs import AdaptiveRunJob, SequenceJob, Task, UniformRunJob, execute
from .progress import NullProgress
from .records import ConvergenceStudy

log = logging.getLogger(__name__)

__all__ = ["Config", "FULL", "QUICK", "Study", "StudySpec", "compute", "STRATEGIES", "CNN_STRATEGIES",
           "PAPER_TABLE1", "MESH_TITLES", "METRICS", "STUDIES", "execute", "SEED_GRIDS", "N_SEEDS",
           "seed_grids", "jittered_nonconvex"]

#: The paper's Table 1: cells after three uniform refinements (initial grid first).
PAPER_TABLE1 = {
    "initial": {"triangles": 32, "voronoi": 9, "smoothed_voronoi": 10, "nonconvex": 14},
    "mp": {"triangles": 6371, "voronoi": 2719, "smoothed_voronoi": 3328, "nonconvex": 4502},
    "cnn-rp": {"triangles": 2048, "voronoi": 685, "smoothed_voronoi": 784, "nonconvex": 1574},
    "cnn-mp": {"triangles": 1201, "voronoi": 536, "smoothed_voronoi": 667, "nonconvex": 849},
}


@dataclass(frozen=True)
class StudySpec:
    """One convergence study of the paper."""

    key: str
    title: str
    problem: str
    methods: tuple
    fraction: float
    initial: str                      # "coarse" or "fine"
    norms: dict                       # method -> list of error keys plotted
    strategies: tuple = STRATEGIES
    classifier: str = "cnn4"
    section: str = ""


#: The convergence studies, in report order.
STUDIES = (
    StudySpec("poisson_uniform", "Poisson, uniform refinement (\"sine\")", "sine", ("vem", "dg"), 1.0, "coarse",
              {"vem": ["h1"], "dg": ["dg"]}, section="6.1"),
    StudySpec("poisson_adaptive", "Poisson, adaptive refinement r = 0.3 (\"boundary_layer\")", "boundary_layer",
              ("vem", "dg"), 0.3, "fine", {"vem": ["h1"], "dg": ["dg"]}, section="6.2"),
    StudySpec("weak_network", "93% vs 80% network, uniform refinement (\"sine\")", "sine", ("vem", "dg"), 1.0,
              "coarse", {"vem": ["h1"], "dg": ["dg"]}, strategies=CNN_STRATEGIES, classifier="cnn4-weak",
              section="6.1"),
    StudySpec("advection_uniform", "Advection-diffusion, uniform refinement", "advection", ("dg",), 1.0, "coarse",
              {"dg": ["dg"]}, section="6.3"),
    StudySpec("advection_adaptive", "Advection-diffusion, adaptive refinement r = 0.3", "advection", ("dg",), 0.3,
              "fine", {"dg": ["dg"]}, section="6.3"),
    StudySpec("stokes_uniform", "Stokes, uniform refinement", "stokes", ("dg",), 1.0, "coarse",
              {"dg": ["velocity_h1", "pressure_l2"]}, section="6.4"),
    StudySpec("stokes_adaptive", "Stokes, adaptive refinement r = 0.4", "stokes", ("dg",), 0.4, "fine",
              {"dg": ["velocity_h1", "pressure_l2"]}, section="6.4"),
)


@dataclass(frozen=True)
class Config:
    """What a reproduction run computes.

    Attributes
    ----------
    mode : {"full", "quick"}
    table_steps : int
        Uniform refinements for Table 1, the refined-mesh figure and the
        quality metrics (the paper: 3).
    uniform_steps, adaptive_steps : int
        Refinements of the convergence studies (the paper: 3 each).
    adaptive_meshes : {"fine", "coarse"}
        Initial meshes of the adaptive studies: ``paper_adaptive_meshes()``
        (the paper's finer grids) or the coarse ``paper_meshes()``.
    dg_degree, stokes_degree : int
        PolyDG degree for the scalar problems and for Stokes.
    order : str
        Refinement order (the paper's behaviour: "sequential").
    """

    mode: str = "full"
    table_steps: int = 3
    uniform_steps: int = 3
    adaptive_steps: int = 3
    adaptive_meshes: str = "fine"
    dg_degree: int = 1
    stokes_degree: int = 2
    order: str = "sequential"

    def to_dict(self) -> dict:
        return asdict(self)


FULL = Config()
QUICK = Config(mode="quick", table_steps=3, uniform_steps=2, adaptive_steps=2, adaptive_meshes="coarse")


#: Initial grids drawn from several seeds (issue 12): today's grid (the one compared with the paper's
#: figures) first, then ``SEED_BASE + 1, ...``; the triangles grid has no randomness and is drawn once.
SEED_GRIDS = ("triangles", "voronoi", "smoothed_voronoi", "nonconvex")
#: Number of seeds of the random grids per mode.
N_SEEDS = {"full": 10, "quick": 3}
SEED_BASE = 1000
#: Classifiers of the CNN strategies in the seeds study (those shipped).
SEED_CLASSIFIERS = ("cnn4", "cnn4-ranked")
#: Relative amplitude of the interior-node jitter of the seeded non-convex grids (of the shortest edge).
NONCONVEX_JITTER = 0.25


def jittered_nonconvex(rng, n=3, amplitude=NONCONVEX_JITTER):
    """``meshes.nonconvex(n)`` with its interior nodes moved at random by up to ``amplitude`` times the
    shortest edge (same cells, same cell count); halved until the mesh is valid."""
    from .. import meshes

    base = meshes.nonconvex(n)
    rng = np.random.default_rng(rng)
    interior = np.setdiff1d(np.arange(base.n_points), base.boundary_points)
    hmin = float(base.edge_lengths.min())
    a = amplitude
    for _ in range(8):  # a few tries, not a loop over cells
        pts = base.points.copy()
        pts[interior] += rng.uniform(-a, a, (len(interior), 2)) * hmin
        m = PolyMesh(pts, (base.connectivity.copy(), base.offsets.copy()))
        if m.is_valid():
            return m
        a *= 0.5
    return base


def seed_grids(n_seeds):
    """``{grid: [(seed, PolyMesh), ...]}``: today's grid first (seed None for the deterministic ones)."""
    from .. import meshes

    paper = meshes.paper_meshes()
    seeds = [SEED_BASE + i for i in range(1, n_seeds)]
    return {
        "triangles": [(None, paper["triangles"])],
        "voronoi": [(meshes.PAPER_SEEDS["voronoi"], paper["voronoi"])] + [(s, meshes.voronoi(9, rng=s)) for s in seeds],
        "smoothed_voronoi": [(meshes.PAPER_SEEDS["smoothed_voronoi"], paper["smoothed_voronoi"])]
        + [(s, meshes.smoothed_voronoi(10, rng=s)) for s in seeds],
        "nonconvex": [(None, paper["nonconvex"])] + [(s, jittered_nonconvex(s)) for s in seeds],
    }


def distinct_grids(meshes, decimals=4) -> int:
    """How many of the meshes differ, compared by the sorted cell areas relative to the total (rounded to
    ``decimals``): Lloyd's iterations on few cells converge to a few configurations, so seeds of the
    smoothed Voronoi grid repeat grids up to a symmetry (docs/design.md §4.51)."""
    keys = set()
    for m in meshes:
        a = np.abs(np.asarray(m.areas, dtype=float))
        keys.add(tuple(np.round(np.sort(a) / a.sum(), decimals)))
    return len(keys)


def _seed_study(config, prog, n_jobs):
    """Table 1, quality and Poisson-uniform error ratios over seeded initial grids, per classifier."""
    from .. import classify, quality
    from .verdicts import compare_at_equal_ndofs

    n_seeds = N_SEEDS.get(config.mode, N_SEEDS["full"])
    grids = seed_grids(n_seeds)
    clfs = [c for c in SEED_CLASSIFIERS if c in classify.available()]
    steps = max(config.table_steps, config.uniform_steps)
    combos = [("mp", "mp")] + [(c, s) for c in clfs for s in CNN_STRATEGIES]
    keys = [(g, i, c, s) for g, lst in grids.items() for i in range(len(lst)) for c, s in combos]
    task = prog.add("seeded grids: refinement", len(keys))
    done = execute([Task(k, (4.0 if k[3] == "mp" else 1.0) * grids[k[0]][k[1]][1].n_cells,
                         SequenceJob(grids[k[0]][k[1]][1], k[3], steps, None if k[3] == "mp" else k[2], config.order))
                    for k in keys], n_jobs, lambda key: prog.advance(task))
    methods = (("vem", "h1", 1), ("dg", "dg", config.dg_degree))
    runs = [(k, meth) for k in keys for meth in methods]
    task = prog.add("seeded grids: Poisson uniform", len(runs))
    solved = execute([Task((k, meth[0]), done[k][0][config.uniform_steps].n_cells,
                           UniformRunJob(done[k][0][:config.uniform_steps + 1], done[k][1][:config.uniform_steps + 1],
                                         "sine", meth[0], meth[2], k[3], None if k[3] == "mp" else k[2], config.order))
                      for k, meth in runs], n_jobs, lambda key: prog.advance(task))
    out = {"n_seeds": n_seeds, "seeds": {g: [sd for sd, _ in lst] for g, lst in grids.items()},
           "initial_cells": {g: [m.n_cells for _, m in lst] for g, lst in grids.items()},
           "distinct_grids": {g: distinct_grids([m for _, m in lst]) for g, lst in grids.items()},
           "classifiers": clfs, "steps": config.table_steps, "uniform_steps": config.uniform_steps,
           "problem": "sine", "nonconvex_jitter": NONCONVEX_JITTER, "counts": {}, "error_ratio": {}, "quality": {}}
    k = config.table_steps
    for c in ["mp"] + clfs:
        strategies = ("mp",) if c == "mp" else CNN_STRATEGIES
        cc = "mp" if c == "mp" else c
        out["counts"][c] = {g: {s: [done[(g, i, cc, s)][0][k].n_cells for i in range(len(lst))] for s in strategies}
                            for g, lst in grids.items()}
        # quality of today's grid (seed index 0), as Table 1's meshes
        out["quality"][c] = {g: {s: {key: float(np.mean(v)) for key, v in
                                     quality.metrics(done[(g, 0, cc, s)][0][k]).items()} for s in strategies}
                             for g in grids}
    for c in clfs:
        out["error_ratio"][c] = {}
        for meth, norm, _ in methods:
            out["error_ratio"][c][meth] = {}
            for g, lst in grids.items():
                out["error_ratio"][c][meth][g] = {}
                for s in CNN_STRATEGIES:
                    vals = []
                    for i in range(len(lst)):
                        a, b = solved[((g, i, c, s), meth)].curve, solved[((g, i, "mp", "mp"), meth)].curve
                        vals.append(compare_at_equal_ndofs(a.ndofs, a.errors[norm], b.ndofs, b.errors[norm])["mean_ratio"])
                    out["error_ratio"][c][meth][g][s] = vals
    return out


def _convergence_task(spec, meth, degree, steps, mesh_name, strategy, classifier, uniform, initial, order):
    """The :class:`Task` of one convergence run of ``spec``: a uniform run on the first ``steps + 1`` meshes of
    ``uniform = (meshes, costs)``, or an adaptive run from ``initial``; its cost orders the pool (Stokes systems
    are ~15x larger per cell and their direct solves dominate)."""
    weight = 15.0 if spec.problem == "stokes" else 1.0
    if spec.fraction == 1.0:
        seq, cst = uniform[0][:steps + 1], uniform[1][:steps + 1]
        job = UniformRunJob(seq, cst, spec.problem, meth, degree, strategy, classifier, order)
        cost = weight * seq[-1].n_cells
    else:
        job = AdaptiveRunJob(initial, spec.problem, meth, strategy, steps, spec.fraction, classifier, degree, order)
        cost = weight * initial.n_cells * 3.0 ** steps
    return Task((spec.key, meth, mesh_name, strategy), cost, job)


def _ranked_studies(config, st, prog, n_jobs):
    """Every convergence study of ``cnn4`` (Poisson, advection-diffusion, Stokes; uniform and adaptive) with the
    CNN strategies' classifier ``cnn4-ranked``: error ratio CNN / MP at equal ndofs on today's grids, beside
    ``cnn4``'s ratio from the main study (issue 12: "the error at equal ndofs ... for MP, cnn4 and cnn4-ranked
    side by side")."""
    from .. import classify
    from .verdicts import TOL, compare_at_equal_ndofs

    clf = "cnn4-ranked"
    if clf not in classify.available():
        return {"present": False, "note": f"`{clf}` is not shipped in this installation: not computed."}
    names = list(st.coarse)
    specs = [spec for spec in STUDIES if spec.classifier == "cnn4"]
    n_uniform = max(st.convergence[spec.key].steps for spec in specs if spec.fraction == 1.0)
    keys = [(m, s) for m in names for s in CNN_STRATEGIES]
    task = prog.add(f"{clf}: uniform refinement", len(keys))
    seqs = execute([Task(k, st.coarse[k[0]].n_cells, SequenceJob(st.coarse[k[0]], k[1], n_uniform, clf, config.order))
                    for k in keys], n_jobs, lambda key: prog.advance(task))
    tasks = []
    for spec in specs:
        study = st.convergence[spec.key]
        initial = st.coarse if spec.initial == "coarse" else st.fine
        for meth in spec.methods:
            for m in names:
                for s in CNN_STRATEGIES:
                    uniform = seqs[(m, s)] if spec.fraction == 1.0 else None
                    tasks.append(_convergence_task(spec, meth, study.degree[meth], study.steps, m, s, clf, uniform,
                                                   initial[m], config.order))
    task = prog.add(f"{clf}: convergence studies", len(tasks))
    runs = execute(tasks, n_jobs, lambda key: prog.advance(task))
    out = {"present": True, "classifier": clf, "compared_with": "cnn4", "tol": TOL, "grids": names, "studies": {}}
    n_ok = n_all = n_cnn4 = 0
    for spec in specs:
        study = st.convergence[spec.key]
        d = {"title": study.title, "problem": spec.problem, "fraction": spec.fraction, "steps": study.steps,
             "ratios": {}}
        for meth in spec.methods:
            for norm in spec.norms[meth]:
                rows = {}
                for m in names:
                    mp = study.curves[(meth, m, "mp")]
                    for s in CNN_STRATEGIES:
                        pair = {}
                        for who, curve in (("cnn4", study.curves[(meth, m, s)]), (clf, runs[(spec.key, meth, m, s)].curve)):
                            pair[who] = compare_at_equal_ndofs(curve.ndofs, curve.errors[norm], mp.ndofs,
                                                               mp.errors[norm])["mean_ratio"]
                        r = pair[clf]
                        pair["no_higher_than_mp"] = None if r is None else bool(r <= 1.0 + TOL)
                        n_all += 1
                        n_ok += bool(pair["no_higher_than_mp"])
                        n_cnn4 += pair["cnn4"] is not None and pair["cnn4"] <= 1.0 + TOL
                        rows.setdefault(m, {})[s] = pair
                d["ratios"].setdefault(meth, {})[norm] = rows
        out["studies"][spec.key] = d
    out["n_no_higher"], out["n_items"], out["n_no_higher_cnn4"] = n_ok, n_all, int(n_cnn4)
    out["verdict"] = "holds" if n_ok == n_all else f"missed on {n_all - n_ok} of {n_all}"
    return out


def real_meshes_folder():
    """``$POLYREFINE_REAL_MESHES`` if set; else ``../shared/meshes/real`` beside the source checkout (the CI
    layout) or beside the current folder (a user running the README's command in a clone with ``pip install .``),
    the first that exists; else the first of those (the report says it is absent)."""
    import os
    from pathlib import Path

    env = os.environ.get("POLYREFINE_REAL_MESHES")
    if env:
        return Path(env)
    tail = Path("shared") / "meshes" / "real"
    candidates = [Path(__file__).resolve().parents[3].parent / tail, Path.cwd().resolve().parent / tail]
    return next((c for c in candidates if c.is_dir()), candidates[0])


def _real_meshes(config, prog, n_jobs):
    """VEM H1 and PolyDG errors of Poisson "sine" on each real mesh and after one MP / CNN-RP step."""
    from .. import classify, io

    folder = real_meshes_folder()
    files = sorted(folder.glob("*.npz")) if folder.is_dir() else []
    out = {"folder": str(folder), "present": bool(files), "problem": "sine", "meshes": {}}
    if not files:
        out["note"] = f"the folder {folder} is absent or empty: no real-mesh results in this run."
        out["columns"] = []
        return out
    clfs = [c for c in SEED_CLASSIFIERS if c in classify.available()]
    combos = [("MP", "mp", None)] + [(f"CNN-RP {c}", "cnn-rp", c) for c in clfs]
    out["columns"] = ["initial"] + [c for c, _, _ in combos]
    out["note"] = (f"{len(files)} meshes read from {folder} at run time (third-party data, not in the repository); "
                   'Poisson "sine" on (0, 1)^2.')
    meshes = {f.stem: io.read(f) for f in files}
    keys = [(name, col) for name in meshes for col, _, _ in combos]
    table = {c: (s, k) for c, s, k in combos}
    task = prog.add("real meshes: one refinement step", len(keys))
    done = execute([Task(k, meshes[k[0]].n_cells, SequenceJob(meshes[k[0]], table[k[1]][0], 1, table[k[1]][1],
                                                              config.order)) for k in keys],
                   n_jobs, lambda key: prog.advance(task))
    # quick mode: VEM only (PolyDG on the ~20 refined real meshes is the slow part)
    methods = (("vem", "h1", 1),) if config.mode == "quick" else (("vem", "h1", 1), ("dg", "dg", config.dg_degree))
    out["methods"] = [m for m, _, _ in methods]
    task = prog.add("real meshes: Poisson", len(keys) * len(methods))
    solved = execute([Task((k, meth), done[k][0][1].n_cells,
                           UniformRunJob(done[k][0], done[k][1], "sine", meth, deg, table[k[1]][0], table[k[1]][1],
                                         config.order)) for k in keys for meth, _, deg in methods],
                     n_jobs, lambda key: prog.advance(task))
    for name, m in meshes.items():
        d = {"n_cells": m.n_cells, "cells_after": {}, "errors": {}}
        for col, _, _ in combos:
            cur = {meth: solved[((name, col), meth)].curve for meth, _, _ in methods}
            d["errors"]["initial"] = {meth: float(cur[meth].errors[norm][0]) for meth, norm, _ in methods}
            d["errors"][col] = {meth: float(cur[meth].errors[norm][1]) for meth, norm, _ in methods}
            d["cells_after"][col] = int(cur["vem"].n_cells[1])
        out["meshes"][name] = d
    out["lowers_vem_error"] = {col: [n for n, d in out["meshes"].items()
                                     if d["errors"][col]["vem"] < d["errors"]["initial"]["vem"]]
                               for col, _, _ in combos}
    return out


#: Cell sets of the orientation measure (the same as ``benchmarks/orientation.py``): synthetic perturbed
#: polygons, 500 per label 3-6 (the synthetic models' test distribution), and the cells of a Voronoi mesh.
ORIENTATION_SETS = {"synthetic": "shapes.generate((3, 4, 5, 6), 500, rng=7)", "voronoi": "meshes.voronoi(2000, rng=8)"}


def _orientation():
    """Share of cells to which each shipped classifier of the seeds study gives one label under the eight
    symmetries of the square (issue 12: at least 99% with cnn4-ranked)."""
    from .. import classify, meshes, shapes
    from ..classify.base import orientation_invariant

    d = shapes.generate((3, 4, 5, 6), 500, rng=7)
    sets = {"synthetic": (d.xy, d.offsets), "voronoi": meshes.voronoi(2000, rng=8)}
    clfs = [c for c in SEED_CLASSIFIERS if c in classify.available()]
    share = {c: {k: float(np.mean(orientation_invariant(classify.resolve(c), cells))) for k, cells in sets.items()}
             for c in clfs}
    return {"sets": dict(ORIENTATION_SETS), "n_cells": {"synthetic": len(d), "voronoi": sets["voronoi"].n_cells},
            "share": share}


@dataclass
class Study:
    """What :func:`compute` returns."""

    config: Config
    results: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    coarse: dict = field(default_factory=dict)        # name -> PolyMesh
    fine: dict = field(default_factory=dict)
    uniform: dict = field(default_factory=dict)       # (classifier, mesh, strategy) -> list of PolyMesh
    adaptive: dict = field(default_factory=dict)      # (study, method, mesh, strategy) -> list of PolyMesh
    samples: dict = field(default_factory=dict)       # label -> {"polygon": (n,2), strategy: PolyMesh}
    quality_values: dict = field(default_factory=dict)  # mesh -> strategy -> metric -> (n_cells,)
    convergence: dict = field(default_factory=dict)   # study key -> ConvergenceStudy


def _metric_summary(values: np.ndarray) -> dict:
    v = np.asarray(values, dtype=float)
    hist, _ = np.histogram(v, bins=20, range=(0.0, 1.0))
    return {
        "mean": float(v.mean()), "median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()),
        "q1": float(np.quantile(v, 0.25)), "q3": float(np.quantile(v, 0.75)), "n": int(v.size),
        "histogram_bins_0_1_by_0.05": hist.astype(int).tolist(),
    }


def _confusion(name: str) -> dict:
    """Confusion matrix, labels and accuracy of a shipped model, from its metadata."""
    from .. import classify

    clf = classify.load(name)
    meta = getattr(clf, "metadata", None)
    if meta is None:
        raise ModelError(f"classifier {name!r} carries no metadata with a confusion matrix")
    cm = meta.get("confusion_matrix", meta.get("confusion"))
    if cm is None:
        raise ModelError(f"the metadata of {name!r} has no confusion matrix")
    cm = np.asarray(cm, dtype=float)
    labels = [int(x) for x in meta.get("labels", getattr(clf, "labels", range(3, 3 + len(cm))))]
    acc = meta.get("test_accuracy", meta.get("accuracy"))
    if acc is None:
        acc = float(np.trace(cm) / cm.sum())
    acc = float(acc)
    if acc > 1.0:  # given in percent
        acc /= 100.0
    return {"labels": labels, "matrix": cm.tolist(), "accuracy": acc,
            "accuracy_from_matrix": float(np.trace(cm) / cm.sum()), "n_test": int(cm.sum())}


def _single_cell(polygon) -> PolyMesh:
    poly = np.asarray(polygon, dtype=float)
    return PolyMesh(poly, [list(range(len(poly)))])


def _regular_with_extra(label: int) -> np.ndarray:
    """A regular ``label``-gon with one aligned extra vertex on its first edge (a hanging node)."""
    t = 2 * np.pi * np.arange(label) / label + np.pi / 2
    p = np.c_[0.5 + 0.4 * np.cos(t), 0.5 + 0.4 * np.sin(t)]
    return np.insert(p, 1, 0.5 * (p[0] + p[1]), axis=0)


def _pick_samples(pool: list, clf, labels=(3, 4, 5, 6)) -> dict:
    """For each label, the pooled cell the CNN gives that label most confidently.

    Cells with more vertices than their label (aligned vertices, the case the
    paper's figure illustrates) are preferred. Falls back to a regular
    polygon with one hanging node when no cell of the pool has the label.
    """
    polygons = [p for _, p in pool]
    proba = np.asarray(clf.predict_proba(polygons))
    pred = np.asarray(clf.labels)[np.argmax(proba, axis=1)]
    nverts = np.array([len(p) for p in polygons])
    out = {}
    for L in labels:
        idx = np.flatnonzero(pred == L)
        if idx.size:
            col = list(clf.labels).index(L)
            key = np.lexsort((np.arange(idx.size), -proba[idx, col], -(nverts[idx] > L).astype(int)))
            i = int(idx[key[0]])
            out[L] = {"source": pool[i][0], "polygon": polygons[i], "probability": float(proba[i, col])}
        else:
            out[L] = {"source": f"regular {L}-gon with one hanging node (no pooled cell was classified {L})",
                      "polygon": _regular_with_extra(L), "probability": None}
    return out


def compute(config: Config = FULL, progress=None, n_jobs: int = 1) -> Study:
    """Run every experiment of ``config``.

    Parameters
    ----------
    config : Config
    n_jobs : int
        Worker processes for the convergence runs (1: all in this process).
    progress : object, optional
        With ``add(description, total) -> task``, ``advance(task, n=1)`` and
        ``describe(task, description)`` (see :mod:`polyrefine.reproduce.progress`).
    """
    from .. import classify, meshes, quality
    from .. import refine as refine_mesh

    prog = progress or NullProgress()
    st = Study(config=config)
    R, T = st.results, st.timings
    R["config"] = config.to_dict()

    st.coarse = dict(meshes.paper_meshes())
    st.fine = dict(meshes.paper_adaptive_meshes()) if config.adaptive_meshes == "fine" else dict(st.coarse)
    names = list(st.coarse)
    R["meshes"] = {
        "coarse": {k: {"n_cells": m.n_cells, "n_points": m.n_points} for k, m in st.coarse.items()},
        "fine": {k: {"n_cells": m.n_cells, "n_points": m.n_points} for k, m in st.fine.items()},
        "adaptive_initial": config.adaptive_meshes,
    }

    # ---- uniform mesh sequences (shared by Table 1, quality and the uniform studies)
    n_uniform = max(config.table_steps, config.uniform_steps)
    keys = [("cnn4", m, s) for m in names for s in STRATEGIES] + \
           [("cnn4-weak", m, s) for m in names for s in CNN_STRATEGIES]
    task = prog.add("uniform refinement", len(keys))
    # MP's sequential refinement of the growing meshes is the slow part: weight it first
    done = execute([Task((c, m, s), (4.0 if s == "mp" else 1.0) * st.coarse[m].n_cells,
                         SequenceJob(st.coarse[m], s, n_uniform, None if s == "mp" else c, config.order))
                    for c, m, s in keys], n_jobs, lambda key: prog.advance(task))
    costs = {}
    for key in keys:
        st.uniform[key], costs[key] = done[key]
    T["uniform_refinement"] = {f"{c}/{m}/{s}": v for (c, m, s), v in costs.items()}

    # ---- Table 1
    k = config.table_steps
    counts = {s: {m: st.uniform[("cnn4", m, s)][k].n_cells for m in names} for s in STRATEGIES}
    R["table1"] = {
        "steps": k,
        "initial": {m: st.coarse[m].n_cells for m in names},
        "ours": counts,
        "per_step": {s: {m: [x.n_cells for x in st.uniform[("cnn4", m, s)][:k + 1]] for m in names}
                     for s in STRATEGIES},
        "paper": PAPER_TABLE1,
        "ratios": {
            "mp/cnn-mp": {m: counts["mp"][m] / counts["cnn-mp"][m] for m in names},
            "mp/cnn-rp": {m: counts["mp"][m] / counts["cnn-rp"][m] for m in names},
        },
        "paper_ratios": {
            "mp/cnn-mp": {m: PAPER_TABLE1["mp"][m] / PAPER_TABLE1["cnn-mp"][m] for m in PAPER_TABLE1["mp"]},
            "mp/cnn-rp": {m: PAPER_TABLE1["mp"][m] / PAPER_TABLE1["cnn-rp"][m] for m in PAPER_TABLE1["mp"]},
        },
        "valid": {s: {m: bool(st.uniform[("cnn4", m, s)][k].is_valid()) for m in names} for s in STRATEGIES},
    }

    # ---- quality metrics of the Table 1 meshes
    task = prog.add("quality metrics", len(names) * len(STRATEGIES))
    R["quality"] = {}
    for m in names:
        R["quality"][m] = {}
        for s in STRATEGIES:
            vals = quality.metrics(st.uniform[("cnn4", m, s)][k])
            st.quality_values.setdefault(m, {})[s] = {key: np.asarray(vals[key]) for key in METRICS}
            R["quality"][m][s] = {key: _metric_summary(vals[key]) for key in METRICS}
            prog.advance(task)

    # ---- convergence studies: independent runs, spread over worker processes
    T["convergence"] = {}
    tasks, bars = [], {}
    for spec in STUDIES:
        steps = config.uniform_steps if spec.fraction == 1.0 else config.adaptive_steps
        initial = st.coarse if spec.initial == "coarse" else st.fine
        bars[spec.key] = prog.add(spec.title, len(spec.methods) * len(names) * len(spec.strategies))
        study = st.convergence[spec.key] = ConvergenceStudy(
            key=spec.key, title=spec.title, problem=spec.problem, fraction=spec.fraction, steps=steps,
            initial=spec.initial if spec.fraction < 1.0 else "coarse", classifier=spec.classifier,
            norms=spec.norms, paper_section=spec.section,
            degree={meth: (1 if meth == "vem" else (config.stokes_degree if spec.problem == "stokes"
                                                    else config.dg_degree)) for meth in spec.methods})
        T["convergence"][spec.key] = {}
        for meth in spec.methods:
            degree = study.degree[meth]
            for m in names:
                for s in spec.strategies:
                    clf_name = None if s == "mp" else spec.classifier
                    src = spec.classifier if s != "mp" else "cnn4"
                    uniform = (st.uniform[(src, m, s)], costs[(src, m, s)]) if spec.fraction == 1.0 else None
                    tasks.append(_convergence_task(spec, meth, degree, steps, m, s, clf_name, uniform, initial[m],
                                                   config.order))
    done = execute(tasks, n_jobs, lambda key: prog.advance(bars[key[0]]))
    for task_ in tasks:
        key, meth, m, s = task_.key
        run = done[task_.key]
        st.convergence[key].curves[(meth, m, s)] = run.curve
        T["convergence"][key].setdefault(meth, {}).setdefault(m, {})[s] = run.times
        if run.meshes is not None:
            st.adaptive[task_.key] = run.meshes
    R["convergence"] = {key: study.to_json() for key, study in st.convergence.items()}
    # ---- beyond the paper: Table 1, quality and error ratios over seeded initial grids, per classifier
    from .verdicts import seed_verdicts

    R["seeds"] = _seed_study(config, prog, n_jobs)
    R["seeds"]["verdicts"] = seed_verdicts(R["seeds"])
    R["real_meshes"] = _real_meshes(config, prog, n_jobs)
    R["ranked_studies"] = _ranked_studies(config, st, prog, n_jobs)

    # ---- sample cells refined by each strategy (labels 3..6); ONNX Runtime is used in this process only
    # after the worker pools have forked
    cnn4 = classify.load("cnn4")
    task = prog.add("sample cells", 1)
    pool = []
    for m in names:
        pool += [(f"{m} initial cell {i}", p) for i, p in enumerate(st.coarse[m].polygons())]
        once = st.uniform[("cnn4", m, "mp")][1]
        pool += [(f"{m} after one MP step, cell {i}", p) for i, p in enumerate(once.polygons())]
    picked = _pick_samples(pool, cnn4)
    R["orientation"] = _orientation()
    R["sample_cells"] = {}
    for L, info in picked.items():
        cell = _single_cell(info["polygon"])
        refined = {s: refine_mesh(cell, strategy=s, classifier=None if s == "mp" else cnn4)
                   for s in SAMPLE_STRATEGIES}
        st.samples[L] = {"polygon": info["polygon"], **refined}
        R["sample_cells"][str(L)] = {
            "source": info["source"], "n_vertices": int(len(info["polygon"])), "cnn4_probability": info["probability"],
            "predicted": int(np.asarray(cnn4.predict([info["polygon"]]))[0]),
            "children": {s: int(r.n_cells) for s, r in refined.items()},
        }
    prog.advance(task)

    # ---- confusion matrices
    task = prog.add("confusion matrices", 3)
    R["confusion"] = {}
    for name in CONFUSION_MODELS:
        R["confusion"][name] = _confusion(name)
        prog.advance(task)

    return st
