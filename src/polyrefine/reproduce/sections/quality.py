"""Report section "Quality metrics": the six metrics on the meshes of Table 1.

Record: ``results.json["quality"][mesh][strategy][metric]``: mean, median, min, max, quartiles, count and
a histogram on [0, 1] (20 bins). Its claim is ``quality_closer_to_1``.
"""

from __future__ import annotations

import numpy as np

from .. import figures
from ..constants import METRICS, STRATEGIES
from ..jobs import FigureJob, Task
from ..markdown import LABEL, ReportInput, f, img, mesh, table
from ..records import SectionRecord

__all__ = ["NAME", "TITLE", "compute", "draw", "render", "metric_summary"]

NAME = "quality"
TITLE = "Quality metrics"


def metric_summary(values: np.ndarray) -> dict:
    """Mean, median, extremes, quartiles, count and 20-bin histogram on [0, 1] of per-cell values."""
    v = np.asarray(values, dtype=float)
    hist, _ = np.histogram(v, bins=20, range=(0.0, 1.0))
    return {
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "min": float(v.min()),
        "max": float(v.max()),
        "q1": float(np.quantile(v, 0.25)),
        "q3": float(np.quantile(v, 0.75)),
        "n": int(v.size),
        "histogram_bins_0_1_by_0.05": hist.astype(int).tolist(),
    }


def compute(study, progress=None, n_jobs=1) -> SectionRecord:
    values = study.quality_values
    res = {m: {s: {key: metric_summary(values[m][s][key]) for key in METRICS} for s in STRATEGIES} for m in study.names}
    return SectionRecord(results={"quality": res}, data={"values": values})


def draw(record, folder) -> list:
    return [
        Task(f"quality_{m}", 2, FigureJob(figures.quality, (v, m), folder / "figures" / f"quality_{m}.png"))
        for m, v in record.data["values"].items()
    ]


def render(results: dict) -> list:
    r = ReportInput.from_results(results)
    R, names = r.results, r.names
    L = [
        "Distributions of the six metrics (docs/design.md#quality-metrics; all in [0, 1], larger is better) on the meshes "
        "of Table 1.\n"
    ]
    for m in names:
        L.append(img(r.figs, f"quality_{m}", f"quality {m}") + "\n")
    q = r.claims["quality_closer_to_1"]
    rows = []
    for m in names:
        for s in STRATEGIES:
            rows.append([mesh(m), LABEL[s]] + [f(R["quality"][m][s][k]["mean"], 3) for k in METRICS])
    L.append("Means per cell:\n")
    L.append(table(["mesh", "strategy"] + list(METRICS), rows) + "\n")
    L.append(
        f"- *{q.claim}* — rule: {q.rule}. "
        + "; ".join(
            f"{mesh(m)}: "
            + ", ".join(
                f"{LABEL[s]} better on {c['n_better']}/6 ({', '.join(c['better_metrics']) or '-'})"
                for s, c in by_s.items()
            )
            for m, by_s in q.items.items()
        )
        + f". **{q.verdict}**.\n"
    )
    return L
