"""Report section "Table 1": cells after three uniform refinements, ours beside the paper's.

Record: ``results.json["table1"]`` (counts per strategy and mesh, per step, the count ratios and the
validity of every refined mesh). Its claims are ``count_ratio_mp_cnn_mp`` and ``count_ratio_mp_cnn_rp``.
"""

from __future__ import annotations

from ..constants import STRATEGIES
from ..markdown import LABEL, ReportInput, mesh, table
from ..records import SectionRecord

__all__ = ["NAME", "TITLE", "PAPER_TABLE1", "compute", "draw", "render"]

NAME = "table1"
TITLE = "Table 1: cells after three uniform refinements"

#: The paper's Table 1: cells after three uniform refinements (initial grid first).
PAPER_TABLE1 = {
    "initial": {"triangles": 32, "voronoi": 9, "smoothed_voronoi": 10, "nonconvex": 14},
    "mp": {"triangles": 6371, "voronoi": 2719, "smoothed_voronoi": 3328, "nonconvex": 4502},
    "cnn-rp": {"triangles": 2048, "voronoi": 685, "smoothed_voronoi": 784, "nonconvex": 1574},
    "cnn-mp": {"triangles": 1201, "voronoi": 536, "smoothed_voronoi": 667, "nonconvex": 849},
}


def compute(study, progress=None, n_jobs=1) -> SectionRecord:
    names, k = study.names, study.config.table_steps
    final = study.table_meshes
    counts = {s: {m: final[m][s].n_cells for m in names} for s in STRATEGIES}
    return SectionRecord(
        results={
            "table1": {
                "steps": k,
                "initial": {m: study.coarse[m].n_cells for m in names},
                "ours": counts,
                "per_step": {
                    s: {m: [x.n_cells for x in study.uniform[("cnn4", m, s)][: k + 1]] for m in names}
                    for s in STRATEGIES
                },
                "paper": PAPER_TABLE1,
                "ratios": {
                    "mp/cnn-mp": {m: counts["mp"][m] / counts["cnn-mp"][m] for m in names},
                    "mp/cnn-rp": {m: counts["mp"][m] / counts["cnn-rp"][m] for m in names},
                },
                "paper_ratios": {
                    "mp/cnn-mp": {m: PAPER_TABLE1["mp"][m] / PAPER_TABLE1["cnn-mp"][m] for m in PAPER_TABLE1["mp"]},
                    "mp/cnn-rp": {m: PAPER_TABLE1["mp"][m] / PAPER_TABLE1["cnn-rp"][m] for m in PAPER_TABLE1["mp"]},
                },
                "valid": {s: {m: bool(final[m][s].is_valid()) for m in names} for s in STRATEGIES},
            }
        }
    )


def draw(record, folder) -> list:
    return []


def render(results: dict) -> list:
    r = ReportInput.from_results(results)
    t1, V, names = r.results["table1"], r.claims, r.names
    L = []
    add = L.append
    if t1["steps"] != 3:
        add(f"(This run used {t1['steps']} steps.)\n")
    rows = [["initial grid"] + [f"{t1['initial'][m]} ({t1['paper']['initial'].get(m, 'n/a')})" for m in names]]
    for s in STRATEGIES:
        rows.append([LABEL[s]] + [f"{t1['ours'][s][m]} ({t1['paper'][s].get(m, 'n/a')})" for m in names])
    for key in ("mp/cnn-mp", "mp/cnn-rp"):
        rows.append(
            [key.upper()]
            + [f"{t1['ratios'][key][m]:.2f} ({t1['paper_ratios'][key].get(m, float('nan')):.2f})" for m in names]
        )
    add("Ours (paper in parentheses):\n")
    add(table(["# cells"] + [mesh(m) for m in names], rows) + "\n")
    for key in ("count_ratio_mp_cnn_mp", "count_ratio_mp_cnn_rp"):
        v = V[key]
        add(
            f"- *{v.claim}* — rule: {v.rule}. Mean ratio {v.numbers['mean_ratio']:.2f} "
            f"({v.numbers['mean_verdict']}); per mesh: "
            + ", ".join(f"{mesh(m)} {c['ratio']:.2f} ({c['verdict']})" for m, c in v.items.items())
            + f". **{v.verdict}**."
        )
    add("")
    per_step = t1["per_step"]
    add(
        "Cells after each step: "
        + "; ".join(
            f"{LABEL[s]} " + ", ".join(f"{mesh(m)} {'→'.join(map(str, per_step[s][m]))}" for m in names)
            for s in STRATEGIES
        )
        + ".\n"
    )
    if not all(all(v.values()) for v in t1["valid"].values()):
        add("**Warning:** some refined meshes failed `is_valid`: " + str(t1["valid"]) + "\n")
    else:
        add("All twelve refined meshes pass `PolyMesh.is_valid`.\n")
    return L
