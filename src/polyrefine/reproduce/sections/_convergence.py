"""What the convergence sections share: their record, figure panels and Markdown.

The curves themselves are the shared runs' (:func:`polyrefine.reproduce.study.prepare`,
``results.json["convergence"][study]``): the uniform studies reuse Table 1's mesh sequences, and the
runs of every study go to one pool of workers.
"""

from __future__ import annotations

from .. import figures
from ..constants import STRATEGIES
from ..jobs import FigureJob, Task
from ..markdown import LABEL, METHOD, ReportInput, f, g, img, mesh, table
from ..records import Claim, SectionRecord

__all__ = ["record", "series", "norm_title", "figure", "render_study", "poisson_figure"]


def record(study, *keys) -> SectionRecord:
    """The record of a convergence section: its studies (ConvergenceStudy records) for the figures."""
    return SectionRecord(data={"names": study.names, "studies": {k: study.convergence[k] for k in keys}})


def series(study_, method, mesh_name, norm, strategies=STRATEGIES, suffix="", dashed=False) -> dict:
    """``{label: (ndofs, errors, style)}`` of one panel: the curves of ``strategies``."""
    res = {}
    for s in strategies:
        style = dict(figures.STRATEGY_STYLE[s])
        if dashed:
            style["linestyle"] = "--"
            style["markerfacecolor"] = "none"
        c = study_.curve(method, mesh_name, s)
        res[LABEL[s] + suffix] = (c.ndofs, c.errors[norm], style)
    return res


def norm_title(norm):
    return figures.NORM_TITLE.get(norm, norm)


def figure(folder, key, cost, panels, columns, title) -> Task:
    """The job drawing one convergence figure (:func:`polyrefine.reproduce.figures.convergence_grid`)."""
    return Task(
        key,
        cost,
        FigureJob(figures.convergence_grid, (panels, columns), folder / "figures" / f"{key}.png", {"title": title}),
    )


def _error_claim_table(claim: Claim):
    rows = []
    for m, by_s in claim.items.items():
        for s, c in by_s.items():
            rng = c.get("ndofs_range")
            rows.append(
                [
                    mesh(m),
                    LABEL[s],
                    f(c["mean_ratio"], 3),
                    f(c["end_ratio"], 3),
                    "n/a" if rng is None else f"{rng[0]:.0f}-{rng[1]:.0f}",
                    c["verdict"],
                ]
            )
    return table(["mesh", "strategy", "err/err_MP (mean)", "at largest common ndofs", "ndofs range", "verdict"], rows)


def _more_for_vem_table(claim: Claim):
    rows = []
    for m, by_s in claim.items.items():
        for s, c in by_s.items():
            rows.append(
                [mesh(m), LABEL[s], f(c["ratio_vem"], 3), f(c["ratio_dg"], 3), f(c["vem_over_dg"], 3), c["verdict"]]
            )
    return table(["mesh", "strategy", "VEM err/err_MP", "PolyDG err/err_MP", "VEM / PolyDG", "verdict"], rows)


#: The table a claim of a convergence section shows, by kind.
CLAIM_TABLE = {"lower_error": _error_claim_table, "more_for_vem": _more_for_vem_table}


def _rates(curves, norm):
    rows = []
    for m, by_s in curves.items():
        rows.append(
            [mesh(m)]
            + [
                f(by_s[s]["rate"].get(norm), 2) if s in by_s and by_s[s]["rate"].get(norm) is not None else "n/a"
                for s in STRATEGIES
            ]
        )
    return rows


def _last_errors(curves, norm):
    rows = []
    for m, by_s in curves.items():
        rows.append(
            [mesh(m)]
            + [f"{by_s[s]['ndofs'][-1]} / {g(by_s[s]['errors'][norm][-1])}" if s in by_s else "n/a" for s in STRATEGIES]
        )
    return rows


def render_study(r: ReportInput, key, figkeys, claims, text) -> list:
    """The text, figures, error tables and claims of one convergence study."""
    c = r.results["convergence"][key]
    L = [
        f'{text} Problem "{c["problem"]}", fraction r = {c["fraction"]}, {c["steps"]} steps, initial meshes: '
        f"{c['initial']}.\n"
    ]
    for fk in figkeys:
        L.append(img(r.figs, fk, fk) + "\n")
    for meth, norms in c["norms"].items():
        for norm in norms:
            L.append(
                f'{METHOD[meth]}, error "{norm}": final ndofs / error, and fitted slope of log(error) against '
                "log(ndofs):\n"
            )
            L.append(table(["mesh"] + [LABEL[s] for s in STRATEGIES], _last_errors(c["curves"][meth], norm)) + "\n")
            L.append(table(["slope"] + [LABEL[s] for s in STRATEGIES], _rates(c["curves"][meth], norm)) + "\n")
    for ck in claims:
        v = r.claims[ck]
        L.append(f"**{ck}** — *{v.claim}*. Rule: {v.rule}.\n")
        L.append(CLAIM_TABLE[v.kind](v) + "\n")
        L.append(f"Verdict: **{v.verdict}** ({v.n_reproduced}/{v.n_items}).\n")
    return L


def poisson_figure(record, folder, key) -> list:
    """The figure of a Poisson study: VEM and PolyDG columns, one row per mesh."""
    c = record.data["studies"][key]
    panels = {
        m: [(norm_title("h1"), series(c, "vem", m, "h1")), (norm_title("dg"), series(c, "dg", m, "dg"))]
        for m in record.data["names"]
    }
    return [figure(folder, f"conv_{key}", 2, panels, ["VEM", "PolyDG"], c.title)]
