"""Report section "93% vs 80% network" (paper section 6.1, its comparison of networks).

CNN-RP and CNN-MP with ``cnn4`` and with ``cnn4-weak``, uniform refinement, Poisson "sine": the shared runs'
``results.json["convergence"]["weak_network"]`` beside ``["poisson_uniform"]``; its claims
``weak_network_dg_insensitive`` (with every weak / strong ratio) and ``weak_network_vem_more_sensitive``.
"""

from __future__ import annotations

from ..constants import CNN_STRATEGIES
from ..markdown import LABEL, ReportInput, f, img, mesh, table
from . import _convergence as cv

__all__ = ["NAME", "TITLE", "compute", "draw", "render"]

NAME = "weak_network"
TITLE = "93% vs 80% network"


def compute(study, progress=None, n_jobs=1):
    return cv.record(study, "poisson_uniform", NAME)


def draw(record, folder) -> list:
    strong, weak = record.data["studies"]["poisson_uniform"], record.data["studies"][NAME]
    panels = {}
    for m in record.data["names"]:
        row = []
        for meth, norm in (("vem", "h1"), ("dg", "dg")):
            sr = cv.series(strong, meth, m, norm, CNN_STRATEGIES, " (cnn4)")
            sr.update(cv.series(weak, meth, m, norm, CNN_STRATEGIES, " (cnn4-weak)", dashed=True))
            row.append((cv.norm_title(norm), sr))
        panels[m] = row
    return [cv.figure(folder, "conv_weak_network", 2, panels, ["VEM", "PolyDG"], weak.title)]


def render(results: dict) -> list:
    r = ReportInput.from_results(results)
    L = [
        "Paper section 6.1, its comparison of networks: CNN-RP and CNN-MP with `cnn4` and with `cnn4-weak`, "
        'uniform refinement, Poisson "sine". Ratios are err(weak) / err(strong) at equal ndofs.\n',
        img(r.figs, "conv_weak_network", "weak network") + "\n",
    ]
    wr = r.claims["weak_network_dg_insensitive"].detail
    rows = []
    for m in wr["dg"]:
        for s in CNN_STRATEGIES:
            rows.append([mesh(m), LABEL[s], f(wr["vem"][m][s]["mean_ratio"], 3), f(wr["dg"][m][s]["mean_ratio"], 3)])
    L.append(table(["mesh", "strategy", "VEM weak/strong", "PolyDG weak/strong"], rows) + "\n")
    for ck in ("weak_network_dg_insensitive", "weak_network_vem_more_sensitive"):
        v = r.claims[ck]
        L.append(f"- **{ck}** — *{v.claim}*. Rule: {v.rule}. **{v.verdict}** ({v.n_reproduced}/{v.n_items}).")
    L.append("")
    return L
