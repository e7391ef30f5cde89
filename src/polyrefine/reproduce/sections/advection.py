"""Report section "Advection-diffusion" (paper section 6.3), uniform and adaptive r = 0.3, PolyDG.

Its numbers are the shared runs' ``results.json["convergence"]["advection_uniform"]`` and
``["advection_adaptive"]``; its claims ``advection_uniform_lower_error`` and ``advection_adaptive_lower_error``.
"""

from __future__ import annotations

from ..markdown import ReportInput
from . import _convergence as cv

__all__ = ["NAME", "TITLE", "compute", "draw", "render"]

NAME = "advection"
TITLE = "Advection-diffusion"


def compute(study, progress=None, n_jobs=1):
    return cv.record(study, "advection_uniform", "advection_adaptive")


def draw(record, folder) -> list:
    au, aa = record.data["studies"]["advection_uniform"], record.data["studies"]["advection_adaptive"]
    dg = cv.norm_title("dg")
    panels = {m: [(dg, cv.series(au, "dg", m, "dg")), (dg, cv.series(aa, "dg", m, "dg"))] for m in record.data["names"]}
    return [
        cv.figure(
            folder,
            "conv_advection",
            2,
            panels,
            ["uniform", f"adaptive r = {aa.fraction}"],
            "Advection-diffusion, PolyDG",
        )
    ]


def render(results: dict) -> list:
    r = ReportInput.from_results(results)
    return cv.render_study(
        r,
        "advection_uniform",
        ["conv_advection"],
        ["advection_uniform_lower_error"],
        "Paper section 6.3: -Lap u + d/dx u = f, PolyDG with upwinding, DG-norm error; uniform "
        "refinement (left column of the figure) and adaptive r = 0.3 (right column).",
    ) + cv.render_study(r, "advection_adaptive", [], ["advection_adaptive_lower_error"], "Adaptive part:")
