"""Report section "Summary of verdicts": every claim of the paper, its rule's numbers and its verdict.

Nothing to compute or draw: the claims are decided from the other sections' numbers
(:func:`polyrefine.reproduce.verdicts.decide_all`, ``results.json["verdicts"]``).
"""

from __future__ import annotations

from ..markdown import MARK, METHOD, SHORT, SHORT_MESH, ReportInput, f, table, verdict_cell
from ..records import Claim, SectionRecord
from ..verdicts import TOL

__all__ = ["NAME", "TITLE", "compute", "draw", "render"]

NAME = "summary"
TITLE = "Summary of verdicts"


def compute(study, progress=None, n_jobs=1) -> SectionRecord:
    return SectionRecord()


def draw(record, folder) -> list:
    return []


def _item_numbers(number):
    """A summary of per-mesh, per-strategy items: ``number(item)`` for each, with its verdict mark."""

    def compact(v: Claim):
        if not v.items:
            return ""
        parts = []
        for m, by_s in v.items.items():
            cells = [f"{SHORT.get(s, s)} {number(c)}{MARK.get(c['verdict'], '')}" for s, c in by_s.items()]
            parts.append(f"{SHORT_MESH.get(m, m)}: " + " ".join(cells))
        return "; ".join(parts)

    return compact


def _compact_count_ratio(v: Claim):
    return (
        ", ".join(f"{SHORT_MESH.get(m, m)} {c['ratio']:.2f}{MARK[c['verdict']]}" for m, c in v.items.items())
        + f"; mean {v.numbers['mean_ratio']:.2f}"
    )


#: The summary table's "per mesh" cell of a claim, by kind.
COMPACT = {
    "count_ratio": _compact_count_ratio,
    "quality": _item_numbers(lambda c: f"{c['n_better']}/6"),
    "accuracy": lambda v: f"{v.numbers['accuracy']:.1%}",
    "accuracy_order": lambda v: f"cnn4 {v.numbers['cnn4']:.1%}, cnn6 {v.numbers['cnn6']:.1%}",
    "lower_error": _item_numbers(lambda c: f(c["mean_ratio"], 2)),
    "more_for_vem": _item_numbers(lambda c: f(c["vem_over_dg"], 2)),
    "weak_insensitive": _item_numbers(lambda c: f(c["weak_over_strong"], 2)),
    "weak_more_sensitive": _item_numbers(
        lambda c: f"{f(c['weak_over_strong_vem'], 2)}/{f(c['weak_over_strong_dg'], 2)}"
    ),
    "share_small": lambda v: ", ".join(f"{METHOD[m]} {x:.1%}" for m, x in v.numbers["share"].items()),
    "share_falls": lambda v: f"falls in {v.n_reproduced} of {v.n_items} runs",
}


def render(results: dict) -> list:
    r = ReportInput.from_results(results)
    L = [
        "Each claim of the paper, the rule that decides it (stated in its section) and the verdict over the "
        'meshes and strategies it covers (reproduced items / items). "Inconclusive" means the two curves are '
        f"within {TOL:.0%} of each other.\n",
        "Marks per item: ✓ reproduced, ✗ not reproduced, ~ inconclusive; the numbers are the ones the rule "
        "compares (error ratios CNN / MP at equal ndofs, count ratios, metrics better than MP, accuracies).\n",
    ]
    rows = [[k, v.claim, verdict_cell(v), COMPACT[v.kind](v)] for k, v in r.claims.items()]
    rows += [
        [k, v.claim + " *(machine dependent)*", verdict_cell(v), COMPACT[v.kind](v)] for k, v in r.timing_claims.items()
    ]
    L.append(table(["key", "claim", "verdict", "per mesh (RP = CNN-RP, MP' = CNN-MP)"], rows) + "\n")
    return L
