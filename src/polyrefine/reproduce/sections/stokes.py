"""Report section "Stokes" (paper section 6.4): steady Stokes, PolyDG, uniform and adaptive r = 0.4.

Its numbers are the shared runs' ``results.json["convergence"]["stokes_uniform"]`` and ``["stokes_adaptive"]``;
its claims the velocity and pressure ``*_lower_error`` of both.
"""

from __future__ import annotations

from ..markdown import ReportInput
from . import _convergence as cv

__all__ = ["NAME", "TITLE", "compute", "draw", "render"]

NAME = "stokes"
TITLE = "Stokes"


def compute(study, progress=None, n_jobs=1):
    return cv.record(study, "stokes_uniform", "stokes_adaptive")


def draw(record, folder) -> list:
    su, sa = record.data["studies"]["stokes_uniform"], record.data["studies"]["stokes_adaptive"]
    nt, series = cv.norm_title, cv.series
    panels = {
        m: [
            (nt("velocity_h1"), series(su, "dg", m, "velocity_h1")),
            (nt("pressure_l2"), series(su, "dg", m, "pressure_l2")),
            (nt("velocity_h1"), series(sa, "dg", m, "velocity_h1")),
            (nt("pressure_l2"), series(sa, "dg", m, "pressure_l2")),
        ]
        for m in record.data["names"]
    }
    fr = sa.fraction
    return [
        cv.figure(
            folder,
            "conv_stokes",
            4,
            panels,
            ["uniform: velocity", "uniform: pressure", f"adaptive r = {fr}: velocity", f"adaptive r = {fr}: pressure"],
            "Stokes, PolyDG",
        )
    ]


def render(results: dict) -> list:
    r = ReportInput.from_results(results)
    return cv.render_study(
        r,
        "stokes_uniform",
        ["conv_stokes"],
        ["stokes_uniform_velocity_lower_error", "stokes_uniform_pressure_lower_error"],
        "Paper section 6.4: steady Stokes, PolyDG, velocity broken H1 error and pressure L2 error; "
        "uniform refinement and adaptive r = 0.4.",
    ) + cv.render_study(
        r,
        "stokes_adaptive",
        [],
        ["stokes_adaptive_velocity_lower_error", "stokes_adaptive_pressure_lower_error"],
        "Adaptive part:",
    )
