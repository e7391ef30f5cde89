"""Report section "Differences from the paper": what differs in the setup, and which claims are not reproduced.

Nothing to compute or draw: the text follows from the other sections' numbers in ``results.json``.
"""

from __future__ import annotations

from ..constants import STRATEGIES
from ..markdown import LABEL, METHOD, ReportInput, mesh
from ..records import SectionRecord

__all__ = ["NAME", "TITLE", "compute", "draw", "render", "differences"]

NAME = "differences"
TITLE = "Differences from the paper"


def compute(study, progress=None, n_jobs=1) -> SectionRecord:
    return SectionRecord()


def draw(record, folder) -> list:
    return []


def differences(results: dict) -> list:
    """The section's items, one sentence or a few each."""
    r = ReportInput.from_results(results)
    R, V = r.results, r.claims
    t1 = R["table1"]
    out = [
        "The initial meshes are polyrefine's `paper_meshes()` (the same cell counts as the paper: 32, 9, 10, 14), "
        "generated with fixed seeds; the paper's exact Voronoi, smoothed-Voronoi and non-convex grids are not "
        "published, so cell shapes and therefore every count beyond the triangles differ.",
        "The CNNs are polyrefine's own (same architecture, our synthetic dataset, PyTorch training exported to "
        "ONNX), not the paper's MATLAB networks; their accuracies are in the confusion-matrix section.",
    ]
    diff = {
        s: {m: t1["ours"][s][m] - t1["paper"][s][m] for m in t1["ours"][s] if m in t1["paper"][s]} for s in STRATEGIES
    }
    exact = [f"{LABEL[s]} on {mesh(m)}" for s in STRATEGIES for m, d in diff[s].items() if d == 0]
    if exact:
        out.append("Table 1 counts equal to the paper's: " + ", ".join(exact) + ".")
    off = [
        f"{LABEL[s]} on {mesh(m)} {t1['ours'][s][m]} vs {t1['paper'][s][m]}"
        for s in STRATEGIES
        for m, d in diff[s].items()
        if d != 0
    ]
    if off:
        out.append(
            "Table 1 counts that differ: " + ", ".join(off) + " (different initial cells and, for MP, the "
            "hanging nodes that sequential refinement inserts depend on the cell order)."
        )
    conf = R.get("confusion", {})
    if "cnn4" in conf:
        acc = {n: c["accuracy"] for n, c in conf.items()}
        out.append(
            f"Our networks' test accuracies: cnn4 {acc['cnn4']:.1%} (paper 93.2%)"
            + (f", cnn6 {acc['cnn6']:.1%}" if "cnn6" in acc else "")
            + (f", cnn4-weak {acc['cnn4-weak']:.1%} (paper about 80%)" if "cnn4-weak" in acc else "")
            + "; measured on our synthetic test split, which differs from the paper's."
        )
    out.append(
        "The error comparison averages log(err_CNN / err_MP) over the common ndofs range; all strategies start "
        "from the same initial mesh, so the ratio is 1 at the left end of the range and the mean understates "
        "the gap at the finest meshes (the ratio at the largest common ndofs is listed beside it)."
    )
    tv = r.timing_claims.get("share_small")
    if tv and tv.numbers.get("share"):
        out.append(
            "Classification share (machine dependent): "
            + ", ".join(f"{METHOD[m]} {x:.0%}" for m, x in tv.numbers["share"].items())
            + " of the solve time against the paper's "
            "about 3%: the paper timed MATLAB solvers, polyrefine's vectorized VEM and PolyDG solve these meshes "
            "in milliseconds, so the same classification cost is a much larger share."
        )
    bad = [k for k, v in V.items() if v.verdict in ("not reproduced", "partly reproduced")]
    if bad:
        out.append(
            "Claims not (fully) reproduced: " + ", ".join(bad) + "; the tables of each section give the "
            "numbers per mesh and strategy."
        )
    if R["config"]["mode"] == "quick":
        out.append(
            "Quick mode: fewer refinement steps and coarse initial meshes for the adaptive studies, so "
            "the curves are shorter than the paper's."
        )
    out.append(
        'VEM is compared in its discrete H1 seminorm error |u - Pi^nabla u_h| (key "h1"), PolyDG in the DG '
        'norm (key "dg"); the paper does not give its PolyDG degree, we use the configuration\'s degree.'
    )
    return out


def render(results: dict) -> list:
    return [f"- {line}" for line in differences(results)] + [""]
