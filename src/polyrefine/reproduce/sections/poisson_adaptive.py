"""Report section "Poisson, adaptive refinement" (paper section 6.2).

Its numbers are the shared runs' ``results.json["convergence"]["poisson_adaptive"]``; its claims
``poisson_adaptive_vem_lower_error``, ``poisson_adaptive_dg_lower_error`` and ``poisson_adaptive_more_for_vem``.
"""

from __future__ import annotations

from ..markdown import ReportInput
from . import _convergence as cv

__all__ = ["NAME", "TITLE", "compute", "draw", "render"]

NAME = "poisson_adaptive"
TITLE = "Poisson, adaptive refinement"
TEXT = (
    "Paper section 6.2: fixed-fraction marking of the cells with the largest local error (exact "
    "solution known), boundary layer at x = 0."
)


def compute(study, progress=None, n_jobs=1):
    return cv.record(study, NAME)


def draw(record, folder) -> list:
    return cv.poisson_figure(record, folder, NAME)


def render(results: dict) -> list:
    return cv.render_study(
        ReportInput.from_results(results),
        NAME,
        [f"conv_{NAME}"],
        [f"{NAME}_vem_lower_error", f"{NAME}_dg_lower_error", f"{NAME}_more_for_vem"],
        TEXT,
    )
