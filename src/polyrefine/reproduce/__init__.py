"""The paper's whole study end to end: ``polyrefine reproduce --out DIR [--quick]``.

:func:`run` computes every table and figure of the paper's sections 5-6
(:mod:`.study`), decides each claim (:mod:`.verdicts`), draws the figures
(:mod:`.figures`) and writes into ``DIR``:

- ``report.md``: a verdict summary, then one section per table / figure with
  a short text and the numbers that decide each claim;
- ``figures/*.png``: every figure as its own PNG;
- ``meshes/*.vtu``: the refined meshes of the mesh figures (the uniform ones
  with their six quality metrics as cell data);
- ``results.json``: every number behind every table, figure and verdict.
  All of it is deterministic except the key ``timings`` (wall times and the
  classification-share verdicts that depend on them).

The folder is built in a temporary sibling directory and swapped into place
at the end (:func:`publish`), so a failed, interrupted or terminated run
leaves no half-written report and the previous one intact. Only a folder
that ``run`` wrote (it holds the marker file :data:`MARKER`) or an empty one
is ever replaced; concurrent runs into one folder all succeed, the last to
finish wins, and the folder is complete at every instant.

The numbers travel as typed records (:mod:`.records`: curves, convergence
studies, claims) and are written to JSON through them; the runs are jobs
(:mod:`.jobs`); :mod:`.report` has one render function per section.

Examples
--------
>>> from polyrefine import reproduce
>>> results = reproduce.run("results", quick=True)         # doctest: +SKIP
>>> results["verdicts"]["count_ratio_mp_cnn_mp"]["verdict"]  # doctest: +SKIP
'reproduced'
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from ..errors import InputError
from . import figures, jobs, lshape, records, report, study, verdicts
from .constants import CNN_STRATEGIES, STRATEGIES, STRATEGY_LABEL
from .jobs import FigureJob, Task, on_cluster
from .progress import NullProgress
from .study import FULL, QUICK, Config, compute

__all__ = ["run", "publish", "MARKER", "default_jobs", "classification_shares", "Config", "FULL", "QUICK", "compute", "study",
           "verdicts", "figures", "report", "records", "jobs"]

log = logging.getLogger(__name__)

#: The marker file ``run`` writes into every report folder; only a folder holding it is ever replaced.
MARKER = ".polyrefine-reproduce"
#: The marker's first line (the signature); its second line names the polyrefine version.
SIGNATURE = "polyrefine reproduce output folder, format 1"


def publish(out, build):
    """Write the report folder ``out`` through ``build(tmp)``: :func:`polyrefine.io.publish_folder` for "reproduce".

    ``out`` is refused (InputError, before any work) unless it is missing, empty, or holds :data:`MARKER`.
    """
    from .. import io

    return io.publish_folder(out, build, kind="reproduce", option="--out")


def _json_default(x):
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serializable: {type(x).__name__}")


def classification_shares(timings: dict) -> dict:
    """classify / (assemble + solve) per refinement step of the uniform Poisson study.

    Returns
    -------
    dict
        ``"per_step"[method][mesh][strategy]``: list over steps 1.. (step 0,
        the initial mesh, has no refinement); ``"total"[method]``: summed
        classification and solve seconds over all CNN runs and steps, and
        their ratio.
    """
    per_step, total = {}, {}
    for meth, by_mesh in timings["convergence"]["poisson_uniform"].items():
        tc = ts = 0.0
        npoly = 0
        for mesh, by_s in by_mesh.items():
            for s, steps in by_s.items():
                if s == "mp":
                    continue
                solve = [(t.get("assemble") or 0.0) + t["solve"] for t in steps[1:]]
                per_step.setdefault(meth, {}).setdefault(mesh, {})[s] = [
                    t["classify"] / max(x, 1e-12) for t, x in zip(steps[1:], solve)]
                tc += sum(t["classify"] for t in steps[1:])
                ts += sum(solve)
                npoly += sum(t["n_classified"] for t in steps[1:])
        total[meth] = {"classify": tc, "solve": ts, "share": tc / max(ts, 1e-12), "n_classified": npoly,
                       "polygons_per_s": npoly / max(tc, 1e-12)}
    return {"per_step": per_step, "total": total}


def _write_meshes(st, folder: Path) -> dict:
    """The meshes of the mesh figures as VTU files (quality metrics of the Table 1 meshes as cell data)."""
    from .. import io

    folder.mkdir()
    files = {}
    k = st.results["table1"]["steps"]
    for m in st.coarse:
        for s in STRATEGIES:
            name = f"uniform_{m}_{s}.vtu"
            io.write(folder / name, st.uniform[("cnn4", m, s)][k], cell_data=st.quality_values[m][s])
            files[f"uniform/{m}/{s}"] = f"meshes/{name}"
            key = ("poisson_adaptive", "dg", m, s)
            if key in st.adaptive:
                name = f"adaptive_{m}_{s}.vtu"
                io.write(folder / name, st.adaptive[key][-1])
                files[f"adaptive/{m}/{s}"] = f"meshes/{name}"
    return files


def _write_lshape_meshes(meshes: dict, folder: Path) -> dict:
    """The final adaptive meshes of the L-shape study as VTU files, ``{"method/strategy": path}``."""
    from .. import io

    files = {}
    for m, by_strategy in meshes.items():
        for s, mesh in by_strategy.items():
            name = f"lshape_adaptive_{m}_{s}.vtu"
            io.write(folder / name, mesh)
            files[f"{m}/{s}"] = f"meshes/{name}"
    return files


def _draw(st, R, fig_dir: Path, prog, n_jobs: int = 1) -> dict:
    """All figures (drawn in worker processes when ``n_jobs > 1``); key -> path relative to the report."""
    names = list(st.coarse)
    k = R["table1"]["steps"]
    S = STRATEGIES
    tasks = []

    def add(key, cost, draw, *args, **kwargs):
        tasks.append(Task(key, cost, FigureJob(draw, args, fig_dir / f"{key}.png", kwargs)))

    cols = ["initial grid"] + [STRATEGY_LABEL[s] for s in S]
    add("refined_uniform", 8, figures.mesh_grid,
        {m: [st.coarse[m]] + [st.uniform[("cnn4", m, s)][k] for s in S] for m in names}, cols,
        title=f"{k} uniform refinements")
    ad = st.convergence["poisson_adaptive"]
    add("refined_adaptive", 6, figures.mesh_grid,
        {m: [st.fine[m]] + [st.adaptive[("poisson_adaptive", "dg", m, s)][-1] for s in S] for m in names}, cols,
        title=f"{ad.steps} adaptive steps, r = {ad.fraction}, PolyDG, \"boundary_layer\"")
    add("sample_cells", 1, figures.sample_cells, st.samples)
    for m in names:
        add(f"quality_{m}", 2, figures.quality, st.quality_values[m], m)
    for n, c in R["confusion"].items():
        add(f"confusion_{n}", 0.5, figures.confusion, c, n)

    conv = st.convergence

    def series(study_, method, mesh, norm, strategies=S, suffix="", dashed=False):
        res = {}
        for s in strategies:
            style = dict(figures.STRATEGY_STYLE[s])
            if dashed:
                style["linestyle"] = "--"
                style["markerfacecolor"] = "none"
            c = study_.curve(method, mesh, s)
            res[STRATEGY_LABEL[s] + suffix] = (c.ndofs, c.errors[norm], style)
        return res

    def nt(norm):
        return figures.NORM_TITLE.get(norm, norm)

    for key, fk in (("poisson_uniform", "conv_poisson_uniform"), ("poisson_adaptive", "conv_poisson_adaptive")):
        c = conv[key]
        panels = {m: [(nt("h1"), series(c, "vem", m, "h1")), (nt("dg"), series(c, "dg", m, "dg"))] for m in names}
        add(fk, 2, figures.convergence_grid, panels, ["VEM", "PolyDG"], title=c.title)
    strong, weak = conv["poisson_uniform"], conv["weak_network"]
    panels = {}
    for m in names:
        row = []
        for meth, norm in (("vem", "h1"), ("dg", "dg")):
            sr = series(strong, meth, m, norm, CNN_STRATEGIES, " (cnn4)")
            sr.update(series(weak, meth, m, norm, CNN_STRATEGIES, " (cnn4-weak)", dashed=True))
            row.append((nt(norm), sr))
        panels[m] = row
    add("conv_weak_network", 2, figures.convergence_grid, panels, ["VEM", "PolyDG"], title=weak.title)
    au, aa = conv["advection_uniform"], conv["advection_adaptive"]
    panels = {m: [(nt("dg"), series(au, "dg", m, "dg")), (nt("dg"), series(aa, "dg", m, "dg"))] for m in names}
    add("conv_advection", 2, figures.convergence_grid, panels, ["uniform", f"adaptive r = {aa.fraction}"],
        title="Advection-diffusion, PolyDG")
    su, sa = conv["stokes_uniform"], conv["stokes_adaptive"]
    panels = {m: [(nt("velocity_h1"), series(su, "dg", m, "velocity_h1")),
                  (nt("pressure_l2"), series(su, "dg", m, "pressure_l2")),
                  (nt("velocity_h1"), series(sa, "dg", m, "velocity_h1")),
                  (nt("pressure_l2"), series(sa, "dg", m, "pressure_l2"))]
              for m in names}
    fr = sa.fraction
    add("conv_stokes", 4, figures.convergence_grid, panels,
        ["uniform: velocity", "uniform: pressure", f"adaptive r = {fr}: velocity", f"adaptive r = {fr}: pressure"],
        title="Stokes, PolyDG")

    bar = prog.add("figures", len(tasks))
    # figures are files of this machine: drawn here even when the study runs on a cluster
    jobs.execute(tasks, n_jobs, lambda key: prog.advance(bar), local=True)
    return {t.key: f"figures/{t.key}.png" for t in tasks}


def default_jobs() -> int:
    """Worker processes by default: the usable cores, at most 4."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        n = os.cpu_count() or 1
    return max(1, min(n, 4))


def run(out, quick: bool = False, progress: bool = True, config: Config | None = None,
        jobs: int | None = None, scheduler: str | None = None) -> dict:
    """Run the study and write ``out/report.md``, ``out/figures/*.png``, ``out/results.json``.

    Parameters
    ----------
    out : str or Path
        Report folder; created, or replaced if it is empty or holds a
        previous report (the marker :data:`MARKER`); anything else is
        refused with :class:`~polyrefine.errors.InputError` before any work.
    quick : bool
        The smaller configuration :data:`QUICK` (every section present).
    progress : bool
        Show rich progress bars on stderr.
    config : Config, optional
        Overrides ``quick``.
    jobs : int, optional
        Worker processes for the convergence runs (default :func:`default_jobs`;
        1 runs everything in this process). The numbers do not depend on it.
    scheduler : str, optional
        Run the study's independent jobs on a Dask cluster (extra ``distributed``): ``"local"`` starts a
        ``LocalCluster`` of ``jobs`` worker processes (default :func:`default_jobs`), any other value is the
        address of a running scheduler (``"tcp://host:8786"``). Figures are drawn in this process. The
        numbers are those of ``jobs=1``.

    Returns
    -------
    dict
        The contents of ``results.json``.
    """
    config = config or (QUICK if quick else FULL)
    n_jobs = default_jobs() if jobs is None else int(jobs)
    if n_jobs < 1:
        raise InputError(f"jobs must be >= 1, not {n_jobs}")
    t0 = time.perf_counter()

    def build(tmp: Path) -> dict:
        ctx = _progress_context(progress)
        with _cluster(scheduler, n_jobs) as client, on_cluster(client), ctx as prog:
            st = compute(config, prog, n_jobs=n_jobs)
            R, T = st.results, st.timings
            R["verdicts"] = {key: c.to_json() for key, c in verdicts.decide_all(R).items()}
            R["ranked_targets"] = verdicts.ranked_targets(R)
            T["classification_share"] = classification_shares(T)
            T["solve_includes_assembly"] = sorted({
                meth for c in st.convergence.values() for (meth, _, _), cur in c.curves.items()
                if cur.solve_includes_assembly})
            timing_verdicts = verdicts.classification_share_claims(T["classification_share"]["per_step"],
                                                                   T["classification_share"]["total"])
            R["mesh_files"] = _write_meshes(st, tmp / "meshes")
            fig_dir = tmp / "figures"
            fig_dir.mkdir()
            R["figures"] = _draw(st, R, fig_dir, prog, n_jobs)
            # beyond the paper: the estimator-driven loop on the L-shape (docs/design.md §4.31)
            t1 = time.perf_counter()
            R[lshape.KEY], lmeshes = lshape.compute(config.mode == "quick")
            R["figures"].update(lshape.draw(R[lshape.KEY], lmeshes, fig_dir))
            R["lshape_mesh_files"] = _write_lshape_meshes(lmeshes, tmp / "meshes")
            T["lshape_adaptivity_seconds"] = time.perf_counter() - t1
        T["total_seconds"] = time.perf_counter() - t0
        T["jobs"] = n_jobs
        # the machine-dependent part lives under "timings" only
        R_out = {**R, "timings": {**T, "verdicts": {key: c.to_json() for key, c in timing_verdicts.items()}}}
        (tmp / "results.json").write_text(json.dumps(R_out, indent=1, default=_json_default, allow_nan=False) + "\n")
        (tmp / "report.md").write_text(report.render(R_out))
        return R_out

    R_out = publish(out, build)
    elapsed = time.perf_counter() - t0
    log.info("reproduce: wrote %s in %.1f s", out, elapsed)
    return R_out


@contextlib.contextmanager
def _cluster(scheduler, n_jobs: int):
    """The Dask client for ``scheduler`` (None: no cluster), closed at the end."""
    if scheduler is None:
        yield None
        return
    try:
        from .. import distributed
        from distributed import Client
    except ImportError as exc:
        raise InputError(f"--scheduler needs Dask: pip install 'polyrefine[distributed]' ({exc})") from None
    client = (distributed.local_cluster(n_workers=max(1, n_jobs)) if scheduler == "local"
              else Client(scheduler, timeout="30s"))
    try:
        yield client
    finally:
        cluster = client.cluster if scheduler == "local" else None
        client.close()
        if cluster is not None:
            cluster.close()


def _progress_context(progress: bool):
    if progress:
        from .progress import RichProgress

        return RichProgress()
    return NullProgress()
