"""Report section "Poisson, uniform refinement" (paper section 6.1).

Its numbers are the shared runs' ``results.json["convergence"]["poisson_uniform"]``; its claims
``poisson_uniform_vem_lower_error``, ``poisson_uniform_dg_lower_error`` and ``poisson_uniform_more_for_vem``.
"""

from __future__ import annotations

from ..markdown import ReportInput
from . import _convergence as cv

__all__ = ["NAME", "TITLE", "compute", "draw", "render"]

NAME = "poisson_uniform"
TITLE = "Poisson, uniform refinement"
TEXT = (
    "Paper section 6.1: errors against ndofs for VEM (discrete H1 error) and PolyDG (DG norm) on the "
    "uniformly refined meshes of Table 1."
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
