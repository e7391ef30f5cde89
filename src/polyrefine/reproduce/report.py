"""The Markdown report of a reproduction run.

:func:`render` turns the contents of ``results.json`` into ``report.md``: a
verdict summary, then one section per table / figure of the paper with a
short text. Each section is one function of a :class:`ReportInput` (the
numbers, the claims as :class:`~polyrefine.reproduce.records.Claim` records
and the figure paths); :data:`SECTIONS` lists their headings in order.
"""

from __future__ import annotations

from dataclasses import dataclass

from .constants import CNN_STRATEGIES, MESH_TITLES, METHOD_LABEL, METRICS, SAMPLE_STRATEGIES, STRATEGIES
from .constants import STRATEGY_LABEL as LABEL
from . import lshape
from .records import Claim
from .verdicts import TIMING_CLAIMS, TOL, claims_from_json

__all__ = ["render", "SECTIONS", "ReportInput"]

METHOD = METHOD_LABEL
MARK = {"reproduced": "✓", "not reproduced": "✗", "inconclusive": "~", "partly reproduced": "½"}
SHORT = {"cnn-rp": "RP", "cnn-mp": "MP'"}
SHORT_MESH = {"triangles": "tri", "voronoi": "vor", "smoothed_voronoi": "svor", "nonconvex": "ncvx"}


@dataclass(frozen=True)
class ReportInput:
    """What the sections of the report read.

    Attributes
    ----------
    results : dict
        The contents of ``results.json`` (timings under ``"timings"``).
    claims, timing_claims : dict of str to Claim
        The deterministic and the machine-dependent verdicts.
    figs : dict
        Figure key -> path relative to the report.
    names : list of str
        The meshes, in table order.
    """

    results: dict
    claims: dict
    timing_claims: dict
    figs: dict
    names: list

    @classmethod
    def from_results(cls, results: dict) -> ReportInput:
        return cls(results=results, claims=claims_from_json(results["verdicts"]),
                   timing_claims=claims_from_json(results["timings"]["verdicts"], TIMING_CLAIMS),
                   figs=results.get("figures", {}), names=list(results["table1"]["initial"]))

    @property
    def timings(self) -> dict:
        return self.results["timings"]


def _mesh(m):
    return MESH_TITLES.get(m, m)


def _f(x, nd=2):
    if x is None:
        return "n/a"
    return f"{x:.{nd}f}"


def _g(x):
    return "n/a" if x is None else f"{x:.3g}"


def _table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _img(figs, key, alt):
    return f"![{alt}]({figs[key]})" if key in figs else f"*(figure {key} missing)*"


def _verdict_cell(v: Claim):
    return f"**{v.verdict}**" + (f" ({v.n_reproduced}/{v.n_items})" if v.counted else "")


def _error_claim_table(claim: Claim):
    rows = []
    for mesh, by_s in claim.items.items():
        for s, c in by_s.items():
            rng = c.get("ndofs_range")
            rows.append([_mesh(mesh), LABEL[s], _f(c["mean_ratio"], 3), _f(c["end_ratio"], 3),
                         "n/a" if rng is None else f"{rng[0]:.0f}-{rng[1]:.0f}", c["verdict"]])
    return _table(["mesh", "strategy", "err/err_MP (mean)", "at largest common ndofs", "ndofs range", "verdict"],
                  rows)


def _more_for_vem_table(claim: Claim):
    rows = []
    for mesh, by_s in claim.items.items():
        for s, c in by_s.items():
            rows.append([_mesh(mesh), LABEL[s], _f(c["ratio_vem"], 3), _f(c["ratio_dg"], 3),
                         _f(c["vem_over_dg"], 3), c["verdict"]])
    return _table(["mesh", "strategy", "VEM err/err_MP", "PolyDG err/err_MP", "VEM / PolyDG", "verdict"], rows)


#: The table a claim of a convergence section shows, by kind.
_CLAIM_TABLE = {"lower_error": _error_claim_table, "more_for_vem": _more_for_vem_table}


def _rates(curves, norm):
    rows = []
    for mesh, by_s in curves.items():
        rows.append([_mesh(mesh)] + [_f(by_s[s]["rate"].get(norm), 2) if s in by_s and by_s[s]["rate"].get(norm)
                                     is not None else "n/a" for s in STRATEGIES])
    return rows


def _last_errors(curves, norm):
    rows = []
    for mesh, by_s in curves.items():
        rows.append([_mesh(mesh)] + [f"{by_s[s]['ndofs'][-1]} / {_g(by_s[s]['errors'][norm][-1])}" if s in by_s
                                     else "n/a" for s in STRATEGIES])
    return rows


def _solve_total(t):
    return (t.get("assemble") or 0.0) + t["solve"]


# ---------------------------------------------------------------- one-cell summaries of the claims, by kind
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
    return ", ".join(f"{SHORT_MESH.get(m, m)} {c['ratio']:.2f}{MARK[c['verdict']]}" for m, c in v.items.items()) + \
        f"; mean {v.numbers['mean_ratio']:.2f}"


#: The summary table's "per mesh" cell of a claim, by kind.
_COMPACT = {
    "count_ratio": _compact_count_ratio,
    "quality": _item_numbers(lambda c: f"{c['n_better']}/6"),
    "accuracy": lambda v: f"{v.numbers['accuracy']:.1%}",
    "accuracy_order": lambda v: f"cnn4 {v.numbers['cnn4']:.1%}, cnn6 {v.numbers['cnn6']:.1%}",
    "lower_error": _item_numbers(lambda c: _f(c["mean_ratio"], 2)),
    "more_for_vem": _item_numbers(lambda c: _f(c["vem_over_dg"], 2)),
    "weak_insensitive": _item_numbers(lambda c: _f(c["weak_over_strong"], 2)),
    "weak_more_sensitive": _item_numbers(
        lambda c: f"{_f(c['weak_over_strong_vem'], 2)}/{_f(c['weak_over_strong_dg'], 2)}"),
    "share_small": lambda v: ", ".join(f"{METHOD[m]} {x:.1%}" for m, x in v.numbers["share"].items()),
    "share_falls": lambda v: f"falls in {v.n_reproduced} of {v.n_items} runs",
}


# ---------------------------------------------------------------- sections
def _preamble(r: ReportInput) -> list:
    cfg = r.results["config"]
    L = ["# Reproduction of Antonietti & Manuzzi (J. Comput. Phys. 2022) with polyrefine\n",
         f"Mode **{cfg['mode']}** (`polyrefine reproduce --out DIR{' --quick' if cfg['mode'] == 'quick' else ''}`): "
         f"{cfg['table_steps']} uniform refinements for Table 1, the refined meshes and the quality metrics; "
         f"{cfg['uniform_steps']} uniform and {cfg['adaptive_steps']} adaptive refinement steps in the convergence "
         f"studies, adaptive studies from the {'finer' if cfg['adaptive_meshes'] == 'fine' else 'coarse'} initial "
         f"meshes; PolyDG degree {cfg['dg_degree']} (Stokes: {cfg['stokes_degree']}); refinement order "
         f"\"{cfg['order']}\"; classifier `cnn4` unless stated. Every number below is in `results.json` "
         "(timings under its key `timings`, the only machine-dependent part).\n"]
    if cfg["mode"] == "quick":
        L.append("> This is the **quick** run (fewer steps, coarse initial meshes for the adaptive studies): the "
                 "verdicts rest on fewer points than the full run's and are indicative only.\n")
    elapsed = r.timings.get("total_seconds")
    if elapsed is not None:
        L.append(f"Wall time of this run: {elapsed:.0f} s.\n")
    return L


def _summary(r: ReportInput) -> list:
    L = ["Each claim of the paper, the rule that decides it (stated in its section) and the verdict over the "
         "meshes and strategies it covers (reproduced items / items). \"Inconclusive\" means the two curves are "
         f"within {TOL:.0%} of each other.\n",
         "Marks per item: ✓ reproduced, ✗ not reproduced, ~ inconclusive; the numbers are the ones the rule "
         "compares (error ratios CNN / MP at equal ndofs, count ratios, metrics better than MP, accuracies).\n"]
    rows = [[k, v.claim, _verdict_cell(v), _COMPACT[v.kind](v)] for k, v in r.claims.items()]
    rows += [[k, v.claim + " *(machine dependent)*", _verdict_cell(v), _COMPACT[v.kind](v)]
             for k, v in r.timing_claims.items()]
    L.append(_table(["key", "claim", "verdict", "per mesh (RP = CNN-RP, MP' = CNN-MP)"], rows) + "\n")
    return L


def _table1(r: ReportInput) -> list:
    t1, V, names = r.results["table1"], r.claims, r.names
    L = []
    add = L.append
    if t1["steps"] != 3:
        add(f"(This run used {t1['steps']} steps.)\n")
    rows = [["initial grid"] + [f"{t1['initial'][m]} ({t1['paper']['initial'].get(m, 'n/a')})" for m in names]]
    for s in STRATEGIES:
        rows.append([LABEL[s]] + [f"{t1['ours'][s][m]} ({t1['paper'][s].get(m, 'n/a')})" for m in names])
    for key in ("mp/cnn-mp", "mp/cnn-rp"):
        rows.append([key.upper()] + [f"{t1['ratios'][key][m]:.2f} ({t1['paper_ratios'][key].get(m, float('nan')):.2f})"
                                     for m in names])
    add("Ours (paper in parentheses):\n")
    add(_table(["# cells"] + [_mesh(m) for m in names], rows) + "\n")
    for key in ("count_ratio_mp_cnn_mp", "count_ratio_mp_cnn_rp"):
        v = V[key]
        add(f"- *{v.claim}* — rule: {v.rule}. Mean ratio {v.numbers['mean_ratio']:.2f} "
            f"({v.numbers['mean_verdict']}); per mesh: "
            + ", ".join(f"{_mesh(m)} {c['ratio']:.2f} ({c['verdict']})" for m, c in v.items.items())
            + f". **{v.verdict}**.")
    add("")
    per_step = t1["per_step"]
    add("Cells after each step: " + "; ".join(
        f"{LABEL[s]} " + ", ".join(f"{_mesh(m)} {'→'.join(map(str, per_step[s][m]))}" for m in names)
        for s in STRATEGIES) + ".\n")
    if not all(all(v.values()) for v in t1["valid"].values()):
        add("**Warning:** some refined meshes failed `is_valid`: " + str(t1["valid"]) + "\n")
    else:
        add("All twelve refined meshes pass `PolyMesh.is_valid`.\n")
    return L


def _refined_meshes(r: ReportInput) -> list:
    figs, R = r.figs, r.results
    L = ["The four coarse meshes and the meshes after three uniform refinements with MP, CNN-RP and CNN-MP "
         "(the paper's figure of refined grids):\n",
         _img(figs, "refined_uniform", "uniformly refined meshes") + "\n",
         "Meshes after the adaptive Poisson study (\"boundary_layer\", r = 0.3, PolyDG), the paper's figure of "
         "adaptively refined grids:\n",
         _img(figs, "refined_adaptive", "adaptively refined meshes") + "\n"]
    if R.get("mesh_files"):
        first = next(iter(R["mesh_files"].values()))
        L.append("The refined meshes are in `meshes/` as VTU files (the uniform ones with their quality metrics as "
                 f"cell data), e.g. [{first}]({first}).\n")
    return L


def _sample_cells(r: ReportInput) -> list:
    rows = [[L_, c["source"], c["n_vertices"], c["predicted"]] + [c["children"][s] for s in SAMPLE_STRATEGIES]
            for L_, c in r.results["sample_cells"].items()]
    return ["For each label L = 3..6, the cell of the coarse meshes (or of their first MP refinement, which adds "
            "aligned vertices) that `cnn4` gives label L most confidently, preferring cells with more vertices "
            "than L; black dots are the cell's vertices. Rows: "
            + ", ".join(LABEL[s] for s in SAMPLE_STRATEGIES) + ".\n",
            _img(r.figs, "sample_cells", "sample cells") + "\n",
            _table(["label", "cell", "vertices", "cnn4 label"] + [f"{LABEL[s]} children" for s in SAMPLE_STRATEGIES],
                   rows) + "\n"]


def _quality(r: ReportInput) -> list:
    R, names = r.results, r.names
    L = ["Distributions of the six metrics (docs/design.md §4.8; all in [0, 1], larger is better) on the meshes "
         "of Table 1.\n"]
    for m in names:
        L.append(_img(r.figs, f"quality_{m}", f"quality {m}") + "\n")
    q = r.claims["quality_closer_to_1"]
    rows = []
    for m in names:
        for s in STRATEGIES:
            rows.append([_mesh(m), LABEL[s]] + [_f(R["quality"][m][s][k]["mean"], 3) for k in METRICS])
    L.append("Means per cell:\n")
    L.append(_table(["mesh", "strategy"] + list(METRICS), rows) + "\n")
    L.append(f"- *{q.claim}* — rule: {q.rule}. " + "; ".join(
        f"{_mesh(m)}: " + ", ".join(f"{LABEL[s]} better on {c['n_better']}/6 ({', '.join(c['better_metrics']) or '-'})"
                                    for s, c in by_s.items())
        for m, by_s in q.items.items()) + f". **{q.verdict}**.\n")
    return L


def _confusion(r: ReportInput) -> list:
    conf = r.results["confusion"]
    L = ["From the shipped models' metadata (their test splits: 20% of the synthetic dataset).\n"]
    for name in conf:
        L.append(_img(r.figs, f"confusion_{name}", f"confusion {name}") + "\n")
    L.append(_table(["model", "labels", "test accuracy", "test images"],
                    [[n, f"{c['labels'][0]}..{c['labels'][-1]}", f"{c['accuracy']:.1%}", c["n_test"]]
                     for n, c in conf.items()]) + "\n")
    for key in ("cnn4_accuracy", "more_classes_less_accurate", "weak_accuracy"):
        if key in r.claims:
            v = r.claims[key]
            L.append(f"- *{v.claim}* — rule: {v.rule}: **{v.verdict}**.")
    L.append("")
    return L


def _study(r: ReportInput, key, figkeys, claims, text) -> list:
    """The text, figures, error tables and claims of one convergence study."""
    c = r.results["convergence"][key]
    L = [f"{text} Problem \"{c['problem']}\", fraction r = {c['fraction']}, {c['steps']} steps, initial meshes: "
         f"{c['initial']}.\n"]
    for fk in figkeys:
        L.append(_img(r.figs, fk, fk) + "\n")
    for meth, norms in c["norms"].items():
        for norm in norms:
            L.append(f"{METHOD[meth]}, error \"{norm}\": final ndofs / error, and fitted slope of log(error) against "
                     "log(ndofs):\n")
            L.append(_table(["mesh"] + [LABEL[s] for s in STRATEGIES], _last_errors(c["curves"][meth], norm)) + "\n")
            L.append(_table(["slope"] + [LABEL[s] for s in STRATEGIES], _rates(c["curves"][meth], norm)) + "\n")
    for ck in claims:
        v = r.claims[ck]
        L.append(f"**{ck}** — *{v.claim}*. Rule: {v.rule}.\n")
        L.append(_CLAIM_TABLE[v.kind](v) + "\n")
        L.append(f"Verdict: **{v.verdict}** ({v.n_reproduced}/{v.n_items}).\n")
    return L


def _poisson_uniform(r: ReportInput) -> list:
    return _study(r, "poisson_uniform", ["conv_poisson_uniform"],
                  ["poisson_uniform_vem_lower_error", "poisson_uniform_dg_lower_error", "poisson_uniform_more_for_vem"],
                  "Paper section 6.1: errors against ndofs for VEM (discrete H1 error) and PolyDG (DG norm) on the "
                  "uniformly refined meshes of Table 1.")


def _poisson_adaptive(r: ReportInput) -> list:
    return _study(r, "poisson_adaptive", ["conv_poisson_adaptive"],
                  ["poisson_adaptive_vem_lower_error", "poisson_adaptive_dg_lower_error",
                   "poisson_adaptive_more_for_vem"],
                  "Paper section 6.2: fixed-fraction marking of the cells with the largest local error (exact "
                  "solution known), boundary layer at x = 0.")


def _weak_network(r: ReportInput) -> list:
    L = ["Paper section 6.1, its comparison of networks: CNN-RP and CNN-MP with `cnn4` and with `cnn4-weak`, "
         "uniform refinement, Poisson \"sine\". Ratios are err(weak) / err(strong) at equal ndofs.\n",
         _img(r.figs, "conv_weak_network", "weak network") + "\n"]
    wr = r.claims["weak_network_dg_insensitive"].detail
    rows = []
    for mesh in wr["dg"]:
        for s in CNN_STRATEGIES:
            rows.append([_mesh(mesh), LABEL[s], _f(wr["vem"][mesh][s]["mean_ratio"], 3),
                         _f(wr["dg"][mesh][s]["mean_ratio"], 3)])
    L.append(_table(["mesh", "strategy", "VEM weak/strong", "PolyDG weak/strong"], rows) + "\n")
    for ck in ("weak_network_dg_insensitive", "weak_network_vem_more_sensitive"):
        v = r.claims[ck]
        L.append(f"- **{ck}** — *{v.claim}*. Rule: {v.rule}. **{v.verdict}** ({v.n_reproduced}/{v.n_items}).")
    L.append("")
    return L


def _advection(r: ReportInput) -> list:
    return (_study(r, "advection_uniform", ["conv_advection"], ["advection_uniform_lower_error"],
                   "Paper section 6.3: -Lap u + d/dx u = f, PolyDG with upwinding, DG-norm error; uniform refinement "
                   "(left column of the figure) and adaptive r = 0.3 (right column).")
            + _study(r, "advection_adaptive", [], ["advection_adaptive_lower_error"], "Adaptive part:"))


def _stokes(r: ReportInput) -> list:
    return (_study(r, "stokes_uniform", ["conv_stokes"],
                   ["stokes_uniform_velocity_lower_error", "stokes_uniform_pressure_lower_error"],
                   "Paper section 6.4: steady Stokes, PolyDG, velocity broken H1 error and pressure L2 error; "
                   "uniform refinement and adaptive r = 0.4.")
            + _study(r, "stokes_adaptive", [], ["stokes_adaptive_velocity_lower_error",
                                                "stokes_adaptive_pressure_lower_error"], "Adaptive part:"))


def _timing(r: ReportInput) -> list:
    timings, names = r.timings, r.names
    L = ["Uniform Poisson study: wall time of the CNN classification in the refinement that produced each mesh, "
         "against the time of solving (assembly + linear solve) on that mesh. Machine dependent, so these "
         "verdicts are kept apart from the deterministic ones.\n"]
    sh = timings["classification_share"]["per_step"]
    rows = []
    tpu = timings["convergence"]["poisson_uniform"]
    for mesh in names:
        for s in CNN_STRATEGIES:
            for k in range(1, len(tpu["vem"][mesh][s])):
                tv, td = tpu["vem"][mesh][s][k], tpu["dg"][mesh][s][k]
                rows.append([_mesh(mesh), LABEL[s], k, tv["n_cells"], f"{1e3 * tv['classify']:.1f}",
                             f"{1e3 * _solve_total(tv):.1f}", f"{sh['vem'][mesh][s][k - 1]:.1%}",
                             f"{1e3 * _solve_total(td):.1f}", f"{sh['dg'][mesh][s][k - 1]:.1%}"])
    L.append(_table(["mesh", "strategy", "step", "cells", "classify ms", "VEM solve ms", "share VEM",
                     "PolyDG solve ms", "share PolyDG"], rows) + "\n")
    tot = timings["classification_share"]["total"]
    L.append("Summed over all CNN runs and refinement steps: " + "; ".join(
        f"{METHOD[m]} classification {t['classify']:.2f} s / solve {t['solve']:.2f} s = {t['share']:.1%}"
        for m, t in tot.items()) + f". The classifier ran at {next(iter(tot.values()))['polygons_per_s']:,.0f} "
        "polygons/s in this run (rasterization + ONNX Runtime, on a machine shared with other work); on the "
        "small meshes of the first steps the fixed cost of a classifier call dominates, so the per-step shares of "
        "those steps are large. The paper's 3% compares with its MATLAB solvers; polyrefine's vectorized VEM and "
        "PolyDG solve these small problems in milliseconds.\n")
    for k, v in r.timing_claims.items():
        extra = (" Shares: " + ", ".join(f"{METHOD[m]} {x:.1%}" for m, x in v.numbers["share"].items())
                 + " (paper: about 3%).") if v.kind == "share_small" else ""
        L.append(f"- **{k}** — *{v.claim}*. Rule: {v.rule}.{extra} **{v.verdict}**"
                 + (f" ({v.n_reproduced}/{v.n_items})" if v.counted else "") + ".")
    L.append("")
    incl = timings.get("solve_includes_assembly")
    if incl:
        L.append(f"(Solvers that report no separate assembly time: {', '.join(incl)}; their whole call counts as "
                 "solve.)\n")
    return L


def _lshape(r: ReportInput) -> list:
    return lshape.render(r.results)


def _pm(sp, nd=2):
    """mean +- std [min, max] of a spread record."""
    return f"{sp['mean']:.{nd}f} ± {sp['std']:.{nd}f} [{sp['min']:.{nd}f}, {sp['max']:.{nd}f}]"


def _ranked_studies(R) -> list:
    """Every convergence study with `cnn4-ranked` beside `cnn4` (results.json "ranked_studies")."""
    if not R:
        return []
    if not R.get("present"):
        return [f"**Every problem with `cnn4-ranked`**: {R.get('note', 'not computed.')}", ""]
    L = [f"**Every problem with `cnn4-ranked`** (the paper's convergence studies on today's grids, the CNN "
         f"strategies' classifier `cnn4-ranked` beside `cnn4`): geometric-mean error ratio CNN / MP at equal ndofs, "
         f"`cnn4` → `cnn4-ranked`; \u2713 where `cnn4-ranked` is no higher than MP (ratio <= 1 + {R['tol']:g}). "
         f"Holds on {R['n_no_higher']} of {R['n_items']} (study, norm, grid, strategy) items "
         f"(`cnn4`: {R['n_no_higher_cnn4']}).\n"]
    rows = []
    for key, d in R["studies"].items():
        for meth, by_norm in d["ratios"].items():
            for norm, by_grid in by_norm.items():
                for s in CNN_STRATEGIES:
                    cells = []
                    for g in R["grids"]:
                        p = by_grid[g][s]
                        if p["cnn4-ranked"] is None:
                            cells.append("-")
                            continue
                        c4 = "-" if p["cnn4"] is None else f"{p['cnn4']:.3f}"
                        cells.append(f"{c4} → {p['cnn4-ranked']:.3f}" + (" \u2713" if p["no_higher_than_mp"] else ""))
                    rows.append([d["title"], f"{METHOD.get(meth, meth)} {norm}", LABEL.get(s, s)] + cells)
    L.append(_table(["study", "norm", "strategy"] + [_mesh(g) for g in R["grids"]], rows))
    L.append("")
    return L


def _ranked_targets(T, orientation) -> list:
    """Issue 12's targets for `cnn4-ranked`, each with its numbers (results.json "ranked_targets")."""
    if not T:
        return []
    L = []
    if orientation:
        L.append("**Orientation**: cells given one label under the eight symmetries of the square (turns by "
                 "multiples of 90 degrees, mirrors): " + "; ".join(
                     f"`{c}` " + ", ".join(f"{k} {100 * x:.1f}%" for k, x in sh.items())
                     for c, sh in orientation["share"].items())
                 + " (" + "; ".join(f"{k}: `{v}`" for k, v in orientation["sets"].items()) + ").")
        L.append("")
    L.append(f"**Targets of the outcome-ranked labels** (`{T['classifier']}`; issue 12): {T['n_hold']} of "
             f"{T['n_known']} hold" + (f", {T['n'] - T['n_known']} not computed in this run" if T["n"] > T["n_known"]
                                         else "") + ".\n")
    mark = {True: "holds", False: "**missed**", None: "not computed"}
    L.append(_table(["target", "this run", "verdict"], [[t["target"], t["value"], mark[t["holds"]]] for t in T["targets"]]))
    L.append("")
    return L


def _beyond(r: ReportInput) -> list:
    S = r.results.get("seeds")
    if not S:
        return ["Not computed in this run.", ""]
    V = S.get("verdicts", {})
    clfs = S["classifiers"]
    L = [f"Initial grids drawn from {S['n_seeds']} seeds (same cell counts; today's grid, the one compared "
         "with the paper above, is the first seed; the triangles grid has no randomness, the non-convex grid's "
         f"interior nodes are jittered by up to {S['nonconvex_jitter']:g} of its shortest edge"
         + ("; distinct grids among the seeds: " + ", ".join(f"{g} {n}" for g, n in S["distinct_grids"].items())
            + " (Lloyd's iterations on few cells converge to a few configurations)" if "distinct_grids" in S else "")
         + "). Classifiers of "
         "the CNN strategies: " + ", ".join(f"`{c}`" for c in clfs)
         + (" (`cnn4-ranked`: outcome-ranked labels on real cells, `polyrefine.labeling`)." if "cnn4-ranked" in clfs
            else " (`cnn4-ranked` is not shipped in this installation)."), ""]
    L.append(f"**Table 1 over the seeds** (cells after {S['steps']} uniform refinements; ratio mean ± std "
             "[min, max] over the seeds; the rule of the one-seed verdict applied to the mean):\n")
    rows = []
    for c in clfs:
        for key, name in (("count_ratio_mp_cnn_rp", "MP / CNN-RP"), ("count_ratio_mp_cnn_mp", "MP / CNN-MP")):
            v = V[c][key]
            rows.append([f"`{c}`", name] + [f"{_pm(v['per_mesh'][g])} ({v['per_mesh'][g]['verdict']})"
                                            for g in S["counts"]["mp"]] + [v["verdict"]])
    L.append(_table(["classifier", "ratio"] + [_mesh(g) for g in S["counts"]["mp"]] + ["verdict"], rows))
    L.append("")
    rows = []
    for c in ["mp"] + clfs:
        for s in (("mp",) if c == "mp" else CNN_STRATEGIES):
            rows.append([f"`{c}`" if c != "mp" else "-", LABEL.get(s, s)]
                        + [str(S["counts"][c][g][s][0]) for g in S["counts"]["mp"]])
    L.append("Cells on today's grids:\n")
    L.append(_table(["classifier", "strategy"] + [_mesh(g) for g in S["counts"]["mp"]], rows))
    L.append("")
    L.append(f"**Poisson \"sine\", uniform refinement ({S['uniform_steps']} steps)**: geometric-mean error ratio "
             "CNN / MP at equal ndofs, mean ± std [min, max] over the seeds:\n")
    rows = []
    for c in clfs:
        for meth, key in (("vem", "poisson_uniform_vem_lower_error"), ("dg", "poisson_uniform_dg_lower_error")):
            v = V[c][key]
            for s in CNN_STRATEGIES:
                rows.append([f"`{c}`", METHOD.get(meth, meth), LABEL.get(s, s)]
                            + [f"{_pm(v['per_mesh'][g][s], 3)} ({v['per_mesh'][g][s]['verdict']})"
                               for g in v["per_mesh"]])
    L.append(_table(["classifier", "method", "strategy"] + [_mesh(g) for g in S["counts"]["mp"]], rows))
    L.append("")
    q = V.get("cnn4-ranked", {}).get("quality_vs_cnn4")
    if q:
        L.append("**Quality, `cnn4-ranked` against `cnn4`** (today's grids; metrics whose mean is at least as "
                 "close to 1):\n")
        rows = [[_mesh(g), LABEL.get(s, s), f"{d['n']} / 6", ", ".join(d["at_least_as_close"]), d["verdict"]]
                for g, by in q["per_mesh"].items() for s, d in by.items()]
        L.append(_table(["mesh", "strategy", "metrics", "which", "at least 5"], rows))
        L.append("")
    L += _ranked_studies(r.results.get("ranked_studies"))
    L += _ranked_targets(r.results.get("ranked_targets"), r.results.get("orientation"))
    real = r.results.get("real_meshes")
    if real is not None:
        L.append("**Real meshes** (`../shared/meshes/real`, read at run time): " + real.get("note", ""))
        if real.get("meshes"):
            rows = []
            meths = real.get("methods", ["vem", "dg"])
            for name, d in real["meshes"].items():
                rows.append([name, str(d["n_cells"])] + [
                    " / ".join(f"{d['errors'][k][m]:.3g}" for m in meths) if d["errors"].get(k) else "n/a"
                    for k in real["columns"]])
            L.append("\n" + " / ".join(("VEM H1" if m == "vem" else "PolyDG") for m in meths)
                     + " error of Poisson \"sine\" on the mesh and after one refinement step:\n")
            L.append(_table(["mesh", "cells"] + real["columns"], rows))
        low = real.get("lowers_vem_error")
        if low:
            L.append("Meshes where one step lowers the VEM H1 error: " + "; ".join(
                f"{col} {len(v)} of {len(real['meshes'])}" for col, v in low.items()) + ".")
        L.append("")
    return L


def _differences_section(r: ReportInput) -> list:
    return [f"- {line}" for line in _differences(r)] + [""]


#: The report's sections: heading and render function, in order.
_SECTIONS = (
    ("Summary of verdicts", _summary),
    ("Table 1: cells after three uniform refinements", _table1),
    ("Refined meshes", _refined_meshes),
    ("Sample cells refined by each strategy", _sample_cells),
    ("Quality metrics", _quality),
    ("Confusion matrices", _confusion),
    ("Poisson, uniform refinement", _poisson_uniform),
    ("Poisson, adaptive refinement", _poisson_adaptive),
    ("93% vs 80% network", _weak_network),
    ("Advection-diffusion", _advection),
    ("Stokes", _stokes),
    ("Timing: classification as a share of solve time", _timing),
    ("Beyond the paper: seeds and outcome-ranked labels", _beyond),
    (lshape.TITLE, _lshape),
    ("Differences from the paper", _differences_section),
)

#: Section headings of the report, in order (tests check them).
SECTIONS = tuple(title for title, _ in _SECTIONS)


def render(results: dict) -> str:
    """The report as a Markdown string, from the contents of ``results.json``.

    Parameters
    ----------
    results : dict
        Every number of the run, with the machine-dependent ones under
        ``"timings"`` (its ``"total_seconds"``, when present, is printed as the
        wall time) and the figure paths under ``"figures"``.
    """
    r = ReportInput.from_results(results)
    lines = _preamble(r)
    for title, section in _SECTIONS:
        lines.append(f"## {title}\n")
        lines += section(r)
    return "\n".join(lines)


def _differences(r: ReportInput):
    R, V = r.results, r.claims
    t1 = R["table1"]
    out = [
        "The initial meshes are polyrefine's `paper_meshes()` (the same cell counts as the paper: 32, 9, 10, 14), "
        "generated with fixed seeds; the paper's exact Voronoi, smoothed-Voronoi and non-convex grids are not "
        "published, so cell shapes and therefore every count beyond the triangles differ.",
        "The CNNs are polyrefine's own (same architecture, our synthetic dataset, PyTorch training exported to "
        "ONNX), not the paper's MATLAB networks; their accuracies are in the confusion-matrix section.",
    ]
    diff = {s: {m: t1["ours"][s][m] - t1["paper"][s][m] for m in t1["ours"][s] if m in t1["paper"][s]}
            for s in STRATEGIES}
    exact = [f"{LABEL[s]} on {_mesh(m)}" for s in STRATEGIES for m, d in diff[s].items() if d == 0]
    if exact:
        out.append("Table 1 counts equal to the paper's: " + ", ".join(exact) + ".")
    off = [f"{LABEL[s]} on {_mesh(m)} {t1['ours'][s][m]} vs {t1['paper'][s][m]}"
           for s in STRATEGIES for m, d in diff[s].items() if d != 0]
    if off:
        out.append("Table 1 counts that differ: " + ", ".join(off) + " (different initial cells and, for MP, the "
                   "hanging nodes that sequential refinement inserts depend on the cell order).")
    conf = R.get("confusion", {})
    if "cnn4" in conf:
        acc = {n: c["accuracy"] for n, c in conf.items()}
        out.append(f"Our networks' test accuracies: cnn4 {acc['cnn4']:.1%} (paper 93.2%)"
                   + (f", cnn6 {acc['cnn6']:.1%}" if "cnn6" in acc else "")
                   + (f", cnn4-weak {acc['cnn4-weak']:.1%} (paper about 80%)" if "cnn4-weak" in acc else "")
                   + "; measured on our synthetic test split, which differs from the paper's.")
    out.append("The error comparison averages log(err_CNN / err_MP) over the common ndofs range; all strategies start "
               "from the same initial mesh, so the ratio is 1 at the left end of the range and the mean understates "
               "the gap at the finest meshes (the ratio at the largest common ndofs is listed beside it).")
    tv = r.timing_claims.get("share_small")
    if tv and tv.numbers.get("share"):
        out.append("Classification share (machine dependent): " + ", ".join(
            f"{METHOD[m]} {x:.0%}" for m, x in tv.numbers["share"].items()) + " of the solve time against the paper's "
            "about 3%: the paper timed MATLAB solvers, polyrefine's vectorized VEM and PolyDG solve these meshes "
            "in milliseconds, so the same classification cost is a much larger share.")
    bad = [k for k, v in V.items() if v.verdict in ("not reproduced", "partly reproduced")]
    if bad:
        out.append("Claims not (fully) reproduced: " + ", ".join(bad) + "; the tables of each section give the "
                   "numbers per mesh and strategy.")
    if R["config"]["mode"] == "quick":
        out.append("Quick mode: fewer refinement steps and coarse initial meshes for the adaptive studies, so "
                   "the curves are shorter than the paper's.")
    out.append("VEM is compared in its discrete H1 seminorm error |u - Pi^nabla u_h| (key \"h1\"), PolyDG in the DG "
               "norm (key \"dg\"); the paper does not give its PolyDG degree, we use the configuration's degree.")
    return out
