"""Markdown helpers of the report sections: tables, numbers, figure links, and :class:`ReportInput`."""

from __future__ import annotations

from dataclasses import dataclass

from .constants import MESH_TITLES, METHOD_LABEL, STRATEGY_LABEL
from .records import Claim
from .verdicts import TIMING_CLAIMS, claims_from_json

__all__ = [
    "ReportInput",
    "LABEL",
    "METHOD",
    "MARK",
    "SHORT",
    "SHORT_MESH",
    "mesh",
    "f",
    "g",
    "table",
    "img",
    "verdict_cell",
    "solve_total",
]

LABEL = STRATEGY_LABEL
METHOD = METHOD_LABEL
#: The summary's mark of an item's verdict.
MARK = {"reproduced": "✓", "not reproduced": "✗", "inconclusive": "~", "partly reproduced": "½"}
SHORT = {"cnn-rp": "RP", "cnn-mp": "MP'"}
SHORT_MESH = {"triangles": "tri", "voronoi": "vor", "smoothed_voronoi": "svor", "nonconvex": "ncvx"}


@dataclass(frozen=True)
class ReportInput:
    """What the sections of the report read, from ``results.json`` alone.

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
        return cls(
            results=results,
            claims=claims_from_json(results["verdicts"]),
            timing_claims=claims_from_json(results["timings"]["verdicts"], TIMING_CLAIMS),
            figs=results.get("figures", {}),
            names=list(results["table1"]["initial"]),
        )

    @property
    def timings(self) -> dict:
        return self.results["timings"]


def mesh(m):
    """A mesh's name as the report prints it."""
    return MESH_TITLES.get(m, m)


def f(x, nd=2):
    return "n/a" if x is None else f"{x:.{nd}f}"


def g(x):
    return "n/a" if x is None else f"{x:.3g}"


def table(header, rows):
    """A Markdown table."""
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def img(figs, key, alt):
    """The link to figure ``key``, or a note that it is missing."""
    return f"![{alt}]({figs[key]})" if key in figs else f"*(figure {key} missing)*"


def verdict_cell(v: Claim):
    return f"**{v.verdict}**" + (f" ({v.n_reproduced}/{v.n_items})" if v.counted else "")


def solve_total(t):
    """Assembly + linear solve seconds of one step's timings."""
    return (t.get("assemble") or 0.0) + t["solve"]
