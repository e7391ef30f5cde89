"""Report section "Beyond the paper: estimator-driven adaptivity on the L-shape" (docs/design.md#estimators).

The paper marks cells by the exact error of a manufactured solution; a user
has neither an exact solution nor a square. This section runs
:func:`polyrefine.studies.lshape_study` on the L-shaped domain: for VEM and
PolyDG p = 1 and each of MP, CNN-MP and CNN-RP, uniform refinement against
the residual estimator with bulk marking (theta = 0.5), on the corner
singularity ``u = r^(2/3) sin(2 theta / 3)`` and on a smooth problem (its
effectivity band), and records every curve, rate and effectivity index.

- :func:`compute`: ``results.json["lshape_adaptivity"]`` (and ``["lshape_mesh_files"]``), the final
  meshes for the figures, and the run's wall time (``timings["lshape_adaptivity_seconds"]``);
- :func:`draw` writes the final meshes as VTU files and plans the three figures;
- :func:`render` gives the Markdown of the section from ``results.json``.
"""

from __future__ import annotations

import time
from pathlib import Path

from ... import io, studies
from ..constants import METHOD_LABEL, STRATEGY_LABEL
from ..jobs import FigureJob, Task
from ..records import SectionRecord

__all__ = ["NAME", "compute", "draw", "render", "KEY", "TITLE", "FIGURES", "MAX_NDOFS", "RATE_GOAL", "BAND_GOAL"]

NAME = "lshape"

#: Key of the section's numbers in results.json.
KEY = "lshape_adaptivity"
#: Heading of the report section.
TITLE = "Beyond the paper: estimator-driven adaptivity on the L-shape"
#: Figure keys (file ``figures/<key>.png``).
FIGURES = ("lshape_convergence", "lshape_effectivity", "lshape_meshes")
#: The adaptive runs stop after the first step with this many dofs: (quick, full).
MAX_NDOFS = (2000, 12000)
#: What an optimal adaptive loop gives: a rate in ndofs near 1/2 (at least this) and an effectivity band
#: (max / min of estimator / error over the steps) bounded by this.
RATE_GOAL, BAND_GOAL = 0.45, 5.0


def compute(study, progress=None, n_jobs=1, classifier="cnn4") -> SectionRecord:
    """Run the study (in this process; smaller with ``study.config.mode == "quick"``)."""
    t0 = time.perf_counter()
    quick = study.config.mode == "quick"
    res = studies.lshape_study(max_ndofs=MAX_NDOFS[0] if quick else MAX_NDOFS[1], classifier=classifier)
    meshes = res.pop("meshes")
    files = {f"{m}/{s}": f"meshes/lshape_adaptive_{m}_{s}.vtu" for m, by_s in meshes.items() for s in by_s}
    return SectionRecord(
        results={KEY: res, "lshape_mesh_files": files},
        timings={"lshape_adaptivity_seconds": time.perf_counter() - t0},
        data={"meshes": meshes},
    )


def draw(record, folder: Path) -> list:
    """Write the final adaptive meshes; the convergence, effectivity and final-mesh figures as jobs."""
    meshes = record.data["meshes"]
    (folder / "meshes").mkdir(exist_ok=True)
    for key, rel in record.results["lshape_mesh_files"].items():
        m, s = key.split("/")
        io.write(folder / rel, meshes[m][s])
    full = {**record.results[KEY], "meshes": meshes}
    return [
        Task(key, 3, FigureJob(fn, (full,), folder / "figures" / f"{key}.png"))
        for key, fn in zip(
            FIGURES, (studies.figure_convergence, studies.figure_effectivity, studies.figure_meshes), strict=True
        )
    ]


def _f(x, nd=2):
    return "-" if x is None else f"{x:.{nd}f}"


def _range(r):
    return "-" if not r else f"{r[0]:.2f}-{r[1]:.2f}"


def render(results: dict) -> list:
    """Markdown lines of the section (empty-run note when the study is absent from ``results``)."""
    res = results.get(KEY)
    if not res:
        return ["(not computed in this run)\n"]
    s = res["settings"]
    L = [
        f"Residual a posteriori estimators (docs/design.md#estimators) drive the loop: solve, estimate, mark by bulk "
        f"(Dörfler) marking with theta = {s['theta']}, refine; problem `{s['problem']}` "
        f"(u = r^(2/3) sin(2θ/3), f = 0) on (-1,1)² minus [0,1]×[-1,0] from {s['initial_cells']} squares, "
        f"adaptive runs up to {s['max_ndofs']} dofs, PolyDG at degree {s['dg_degree']}. Rates are slopes of "
        "-log(error) against log(ndofs) (H1 seminorm of the projection for VEM, DG norm for PolyDG); optimal is "
        f"1/2, uniform refinement gives about 1/3. Expected of an optimal loop: adaptive rate ≥ {RATE_GOAL} and an "
        f"effectivity band (max / min of estimator / error over the steps) ≤ {BAND_GOAL:g}, on the L-shape and on "
        f"the smooth problem `{s['smooth']}`.\n",
    ]
    rows = []
    for t in res["table"]:
        ok = (
            t["rate_asymptotic"] is not None
            and t["rate_asymptotic"] >= RATE_GOAL
            and (t["band_lshape"] or 0) <= BAND_GOAL
            and (t["band_smooth"] or 0) <= BAND_GOAL
        )
        rows.append(
            [
                METHOD_LABEL.get(t["method"], t["method"]),
                STRATEGY_LABEL.get(t["strategy"], t["strategy"]),
                _f(t["rate_uniform"]),
                _f(t["rate"]),
                _f(t["rate_asymptotic"]),
                _f(t["estimator_rate_asymptotic"]),
                str(t["ndofs"]),
                f"{_range(t['effectivity_lshape'])} ({_f(t['band_lshape'])})",
                f"{_range(t['effectivity_smooth'])} ({_f(t['band_smooth'])})",
                "met" if ok else "missed",
            ]
        )
    header = [
        "method",
        "strategy",
        "uniform rate",
        "adaptive rate",
        "2nd half",
        "estimator rate",
        "final ndofs",
        "effectivity L-shape (band)",
        "effectivity smooth (band)",
        "expected",
    ]
    L.append("| " + " | ".join(header) + " |")
    L.append("|" + "---|" * len(header))
    L += ["| " + " | ".join(r) + " |" for r in rows]
    L.append("")
    figs = results.get("figures", {})
    for key, alt in zip(
        FIGURES,
        ("Error and estimator against ndofs", "Effectivity index per step", "Final adaptive meshes"),
        strict=True,
    ):
        if key in figs:
            L.append(f"![{alt}]({figs[key]})\n")
    return L
