"""Report section "Timing": the CNN classification as a share of the solve time (paper section 6.1).

Machine dependent, so its record lives under ``results.json["timings"]`` only: ``classification_share``
(per step and summed, :func:`classification_shares`), ``solve_includes_assembly`` and ``verdicts``
(the claims ``share_small`` and ``share_falls``).
"""

from __future__ import annotations

from ..constants import CNN_STRATEGIES
from ..markdown import LABEL, METHOD, ReportInput, mesh, solve_total, table
from ..records import SectionRecord
from ..verdicts import classification_share_claims

__all__ = ["NAME", "TITLE", "compute", "draw", "render", "classification_shares"]

NAME = "timing"
TITLE = "Timing: classification as a share of solve time"


def classification_shares(timings: dict) -> dict:
    """classify / (assemble + solve) per refinement step of the uniform Poisson study.

    Parameters
    ----------
    timings : dict
        ``results.json["timings"]`` (its ``"convergence"`` per step).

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
        for m, by_s in by_mesh.items():
            for s, steps in by_s.items():
                if s == "mp":
                    continue
                solve = [solve_total(t) for t in steps[1:]]
                per_step.setdefault(meth, {}).setdefault(m, {})[s] = [
                    t["classify"] / max(x, 1e-12) for t, x in zip(steps[1:], solve, strict=True)
                ]
                tc += sum(t["classify"] for t in steps[1:])
                ts += sum(solve)
                npoly += sum(t["n_classified"] for t in steps[1:])
        total[meth] = {
            "classify": tc,
            "solve": ts,
            "share": tc / max(ts, 1e-12),
            "n_classified": npoly,
            "polygons_per_s": npoly / max(tc, 1e-12),
        }
    return {"per_step": per_step, "total": total}


def compute(study, progress=None, n_jobs=1) -> SectionRecord:
    shares = classification_shares(study.timings)
    claims = classification_share_claims(shares["per_step"], shares["total"])
    return SectionRecord(
        timings={
            "classification_share": shares,
            "solve_includes_assembly": sorted(
                {
                    meth
                    for c in study.convergence.values()
                    for (meth, _, _), cur in c.curves.items()
                    if cur.solve_includes_assembly
                }
            ),
            "verdicts": {key: c.to_json() for key, c in claims.items()},
        }
    )


def draw(record, folder) -> list:
    return []


def render(results: dict) -> list:
    r = ReportInput.from_results(results)
    timings, names = r.timings, r.names
    L = [
        "Uniform Poisson study: wall time of the CNN classification in the refinement that produced each mesh, "
        "against the time of solving (assembly + linear solve) on that mesh. Machine dependent, so these "
        "verdicts are kept apart from the deterministic ones.\n"
    ]
    sh = timings["classification_share"]["per_step"]
    rows = []
    tpu = timings["convergence"]["poisson_uniform"]
    for m in names:
        for s in CNN_STRATEGIES:
            for k in range(1, len(tpu["vem"][m][s])):
                tv, td = tpu["vem"][m][s][k], tpu["dg"][m][s][k]
                rows.append(
                    [
                        mesh(m),
                        LABEL[s],
                        k,
                        tv["n_cells"],
                        f"{1e3 * tv['classify']:.1f}",
                        f"{1e3 * solve_total(tv):.1f}",
                        f"{sh['vem'][m][s][k - 1]:.1%}",
                        f"{1e3 * solve_total(td):.1f}",
                        f"{sh['dg'][m][s][k - 1]:.1%}",
                    ]
                )
    L.append(
        table(
            [
                "mesh",
                "strategy",
                "step",
                "cells",
                "classify ms",
                "VEM solve ms",
                "share VEM",
                "PolyDG solve ms",
                "share PolyDG",
            ],
            rows,
        )
        + "\n"
    )
    tot = timings["classification_share"]["total"]
    L.append(
        "Summed over all CNN runs and refinement steps: "
        + "; ".join(
            f"{METHOD[m]} classification {t['classify']:.2f} s / solve {t['solve']:.2f} s = {t['share']:.1%}"
            for m, t in tot.items()
        )
        + f". The classifier ran at {next(iter(tot.values()))['polygons_per_s']:,.0f} "
        "polygons/s in this run (rasterization + ONNX Runtime; wall times depend on the machine and its load); on the "
        "small meshes of the first steps the fixed cost of a classifier call dominates, so the per-step shares of "
        "those steps are large. The paper's 3% compares with its MATLAB solvers; polyrefine's vectorized VEM and "
        "PolyDG solve these small problems in milliseconds.\n"
    )
    for k, v in r.timing_claims.items():
        extra = (
            (
                " Shares: "
                + ", ".join(f"{METHOD[m]} {x:.1%}" for m, x in v.numbers["share"].items())
                + " (paper: about 3%)."
            )
            if v.kind == "share_small"
            else ""
        )
        L.append(
            f"- **{k}** — *{v.claim}*. Rule: {v.rule}.{extra} **{v.verdict}**"
            + (f" ({v.n_reproduced}/{v.n_items})" if v.counted else "")
            + "."
        )
    L.append("")
    incl = timings.get("solve_includes_assembly")
    if incl:
        L.append(
            f"(Solvers that report no separate assembly time: {', '.join(incl)}; their whole call counts as solve.)\n"
        )
    return L
