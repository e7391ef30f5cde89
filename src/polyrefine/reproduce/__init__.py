"""The paper's whole study end to end: ``polyrefine reproduce --out DIR [--quick]``.

:func:`run` computes every table and figure of the paper's sections 5-6
(:func:`compute`: the shared runs of :mod:`.study`, then each report section
of :mod:`.sections`), decides each claim (:mod:`.verdicts`), draws the
figures (:mod:`.figures`) and writes into ``DIR``:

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

Each section of the report is one module of :mod:`.sections` (``compute``,
``draw``, ``render``; their list is :data:`.sections.SECTIONS`). The numbers
travel as typed records (:mod:`.records`: curves, convergence studies,
claims, section records) and are written to JSON through them; the runs are
jobs (:mod:`.jobs`); :mod:`.report` puts the sections' Markdown together.

Every CNN run names its classifier: the paper's claims rest on the paper's
classifier ``cnn4`` (``cnn4-weak`` for the weak-network comparison;
``cnn4-ranked`` beside them where the report says so), never on the library's
default :data:`polyrefine.classify.DEFAULT` (``cnn4-ranked``), so that a
change of the default leaves every claim's numbers as they are.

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

from .. import distributed, io
from ..errors import InputError
from . import figures, jobs, records, report, sections, study, verdicts
from .jobs import execute, on_cluster
from .progress import NullProgress, RichProgress
from .sections.timing import classification_shares
from .study import FULL, QUICK, Config, Study

__all__ = [
    "run",
    "publish",
    "MARKER",
    "default_jobs",
    "classification_shares",
    "Config",
    "FULL",
    "QUICK",
    "Study",
    "compute",
    "study",
    "sections",
    "verdicts",
    "figures",
    "report",
    "records",
    "jobs",
]

log = logging.getLogger(__name__)

#: The marker file ``run`` writes into every report folder; only a folder holding it is ever replaced.
MARKER = ".polyrefine-reproduce"
#: The marker's first line (the signature); its second line names the polyrefine version.
SIGNATURE = "polyrefine reproduce output folder, format 1"


def publish(out, build):
    """Write the report folder ``out`` through ``build(tmp)``: :func:`polyrefine.io.publish_folder` for "reproduce".

    ``out`` is refused (InputError, before any work) unless it is missing, empty, or holds :data:`MARKER`.
    """
    return io.publish_folder(out, build, kind="reproduce", option="--out")


def _json_default(x):
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serializable: {type(x).__name__}")


def compute(config: Config = FULL, progress=None, n_jobs: int = 1) -> Study:
    """Every number of a run: the shared runs (:func:`.study.prepare`), each section's record, the claims.

    Parameters
    ----------
    config : Config
    progress : object, optional
        The progress protocol of :mod:`.progress`.
    n_jobs : int
        Worker processes for the runs (1: all in this process).

    Returns
    -------
    Study
        Its ``results`` (every key of ``results.json`` but ``figures`` and ``timings``), ``timings``
        (the machine-dependent numbers) and ``records`` (each section's
        :class:`~.records.SectionRecord`, by name, for :func:`run` to draw).
    """
    st = study.prepare(config, progress, n_jobs)
    for section in sections.compute_order():
        st.records[section.NAME] = section.compute(st, progress, n_jobs)
    for section in sections.SECTIONS:
        rec = st.records[section.NAME]
        st.results.update(rec.results)
        st.timings.update(rec.timings)
    st.results["verdicts"] = {key: c.to_json() for key, c in verdicts.decide_all(st.results).items()}
    return st


def default_jobs() -> int:
    """Worker processes by default: the usable cores, at most 4."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        n = os.cpu_count() or 1
    return max(1, min(n, 4))


def run(
    out,
    quick: bool = False,
    progress: bool = True,
    config: Config | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
) -> dict:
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
            (tmp / "figures").mkdir()
            tasks = [t for section in sections.SECTIONS for t in section.draw(st.records[section.NAME], tmp)]
            bar = prog.add("figures", len(tasks))
            # figures are files of this machine: drawn here even when the study runs on a cluster
            execute(tasks, n_jobs, lambda key: prog.advance(bar), local=True)
            R["figures"] = {t.key: f"figures/{t.key}.png" for t in tasks}
        T["total_seconds"] = time.perf_counter() - t0
        T["jobs"] = n_jobs
        # the machine-dependent part lives under "timings" only
        R_out = {**R, "timings": T}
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
    try:  # Dask is an optional dependency (extra "distributed"): imported for --scheduler only
        # optional dependency (extra 'distributed')
        from distributed import Client
    except ImportError as exc:
        raise InputError(f"--scheduler needs Dask: pip install 'polyrefine[distributed]' ({exc})") from None
    client = (
        distributed.local_cluster(n_workers=max(1, n_jobs))
        if scheduler == "local"
        else Client(scheduler, timeout="30s")
    )
    try:
        yield client
    finally:
        cluster = client.cluster if scheduler == "local" else None
        client.close()
        if cluster is not None:
            cluster.close()


def _progress_context(progress: bool):
    if progress:
        return RichProgress()
    return NullProgress()
