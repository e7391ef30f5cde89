"""The Markdown report of a reproduction run.

:func:`render` turns the contents of ``results.json`` into ``report.md``: a
preamble with the run's settings, then one section per table / figure of the
paper, each rendered by its module of :mod:`polyrefine.reproduce.sections`
(:data:`SECTIONS` lists their headings in order).
"""

from __future__ import annotations

from .. import classify
from .markdown import ReportInput
from .sections import SECTIONS as _SECTIONS

__all__ = ["render", "SECTIONS", "ReportInput"]

#: Section headings of the report, in order.
SECTIONS = tuple(s.TITLE for s in _SECTIONS)


def _preamble(results: dict) -> list:
    cfg = results["config"]
    L = [
        "# Reproduction of Antonietti & Manuzzi (J. Comput. Phys. 2022) with polyrefine\n",
        f"Mode **{cfg['mode']}** (`polyrefine reproduce --out DIR{' --quick' if cfg['mode'] == 'quick' else ''}`): "
        f"{cfg['table_steps']} uniform refinements for Table 1, the refined meshes and the quality metrics; "
        f"{cfg['uniform_steps']} uniform and {cfg['adaptive_steps']} adaptive refinement steps in the convergence "
        f"studies, adaptive studies from the {'finer' if cfg['adaptive_meshes'] == 'fine' else 'coarse'} initial "
        f"meshes; PolyDG degree {cfg['dg_degree']} (Stokes: {cfg['stokes_degree']}); refinement order "
        f'"{cfg["order"]}"; classifier `cnn4` unless stated. Every number below is in `results.json` '
        "(timings under its key `timings`, the only machine-dependent part). "
        f"The paper's claims use the paper's classifier `cnn4`, while the library's default classifier (what "
        f"`pr.refine` takes when none is given) is `{classify.DEFAULT}`.\n",
    ]
    if cfg["mode"] == "quick":
        L.append(
            "> This is the **quick** run (fewer steps, coarse initial meshes for the adaptive studies): the "
            "verdicts rest on fewer points than the full run's and are indicative only.\n"
        )
    elapsed = results["timings"].get("total_seconds")
    if elapsed is not None:
        L.append(f"Wall time of this run: {elapsed:.0f} s.\n")
    return L


def render(results: dict) -> str:
    """The report as a Markdown string, from the contents of ``results.json``.

    Parameters
    ----------
    results : dict
        Every number of the run, with the machine-dependent ones under
        ``"timings"`` (its ``"total_seconds"``, when present, is printed as the
        wall time) and the figure paths under ``"figures"``.
    """
    lines = _preamble(results)
    for section in _SECTIONS:
        lines.append(f"## {section.TITLE}\n")
        lines += section.render(results)
    return "\n".join(lines)
