"""Typed records of a reproduction run, and their JSON form.

``results.json`` is written through these records (``to_json``) and can be
read back into them (``from_json``); the JSON layout is the one documented in
:mod:`polyrefine.reproduce`:

- :class:`Curve`: one convergence run (one method, mesh and strategy);
- :class:`ConvergenceStudy`: one convergence study of the paper, its settings
  and every curve, keyed by ``(method, mesh, strategy)``;
- :class:`Claim`: one of the paper's claims, decided: the rule, the verdict
  and the items (per mesh, or per mesh and strategy) the verdict counts;
- :class:`SectionRecord`: what one report section computes (its keys of
  ``results.json``, its timings, and the meshes its figures draw).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

__all__ = ["Curve", "ConvergenceStudy", "Claim", "CLAIM_KINDS", "SectionRecord"]


@dataclass(frozen=True)
class Curve:
    """A convergence curve: one value per step (the initial mesh is step 0).

    Attributes
    ----------
    n_cells, n_points, ndofs, n_marked : list of int
    h : list of float
        Mesh size per step.
    errors : dict of str to list of float
        Error per step under each key of the solution's ``errors`` (e.g.
        ``"h1"``, ``"dg"``, ``"velocity_h1"``).
    rate : dict of str to float or None
        Fitted slope of log(error) against log(ndofs) per error key (None
        for a single step).
    solve_includes_assembly : bool
        The solver reports no separate assembly time.
    """

    n_cells: list
    n_points: list
    ndofs: list
    h: list
    n_marked: list
    errors: dict
    rate: dict
    solve_includes_assembly: bool

    @classmethod
    def from_history(cls, hist) -> Curve:
        """The curve of a :class:`polyrefine.adapt.History`."""
        d = hist.to_dict()
        steps = d["steps"]
        # DG's common key "energy" is its "dg" norm under the protocol's name (docs/design.md#public-api):
        # a curve records each norm once, under the method's own name
        keys = [k for k in steps[0]["errors"] if not (k == "energy" and "dg" in steps[0]["errors"])]
        return cls(
            n_cells=[s["n_cells"] for s in steps],
            n_points=[s["n_points"] for s in steps],
            ndofs=[s["ndofs"] for s in steps],
            h=[s["h"] for s in steps],
            n_marked=[s["n_marked"] for s in steps],
            errors={k: [s["errors"][k] for s in steps] for k in keys},
            rate={k: (hist.rate(k) if len(hist) > 1 else None) for k in keys},
            solve_includes_assembly=d["settings"]["solve_includes_assembly"],
        )

    def to_json(self) -> dict:
        return {
            "n_cells": list(self.n_cells),
            "n_points": list(self.n_points),
            "ndofs": list(self.ndofs),
            "h": list(self.h),
            "n_marked": list(self.n_marked),
            "errors": {k: list(v) for k, v in self.errors.items()},
            "rate": dict(self.rate),
            "solve_includes_assembly": self.solve_includes_assembly,
        }

    @classmethod
    def from_json(cls, d: dict) -> Curve:
        return cls(
            **{
                k: d[k]
                for k in ("n_cells", "n_points", "ndofs", "h", "n_marked", "errors", "rate", "solve_includes_assembly")
            }
        )


@dataclass
class ConvergenceStudy:
    """The settings and curves of one convergence study of a run.

    ``curves`` maps ``(method, mesh, strategy)`` to a :class:`Curve`, in the
    order the runs were planned; the JSON form nests them as
    ``curves[method][mesh][strategy]``.
    """

    key: str
    title: str
    problem: str
    fraction: float
    steps: int
    initial: str
    classifier: str
    norms: dict
    paper_section: str
    degree: dict
    curves: dict = field(default_factory=dict)

    def curve(self, method: str, mesh: str, strategy: str) -> Curve:
        return self.curves[(method, mesh, strategy)]

    def by_mesh(self, method: str) -> dict:
        """``{mesh: {strategy: Curve}}`` of one method."""
        out = {}
        for (meth, m, s), c in self.curves.items():
            if meth == method:
                out.setdefault(m, {})[s] = c
        return out

    def to_json(self) -> dict:
        curves = {}
        for (meth, m, s), c in self.curves.items():
            curves.setdefault(meth, {}).setdefault(m, {})[s] = c.to_json()
        return {
            "title": self.title,
            "problem": self.problem,
            "fraction": self.fraction,
            "steps": self.steps,
            "initial": self.initial,
            "classifier": self.classifier,
            "norms": self.norms,
            "paper_section": self.paper_section,
            "degree": self.degree,
            "curves": curves,
        }

    @classmethod
    def from_json(cls, key: str, d: dict) -> ConvergenceStudy:
        curves = {
            (meth, m, s): Curve.from_json(c)
            for meth, by_m in d["curves"].items()
            for m, by_s in by_m.items()
            for s, c in by_s.items()
        }
        return cls(
            key=key,
            curves=curves,
            **{
                k: d[k]
                for k in (
                    "title",
                    "problem",
                    "fraction",
                    "steps",
                    "initial",
                    "classifier",
                    "norms",
                    "paper_section",
                    "degree",
                )
            },
        )


#: The kinds of claim, i.e. the rule that decides one (see :mod:`polyrefine.reproduce.verdicts`).
CLAIM_KINDS = (
    "count_ratio",
    "quality",
    "accuracy",
    "accuracy_order",
    "lower_error",
    "more_for_vem",
    "weak_insensitive",
    "weak_more_sensitive",
    "share_small",
    "share_falls",
)


@dataclass(frozen=True)
class Claim:
    """A claim of the paper and its verdict.

    Attributes
    ----------
    kind : str
        Which rule decided it, one of :data:`CLAIM_KINDS` (not written to
        JSON: the claim's key in ``results.json`` determines it).
    claim, rule, verdict : str
        The paper's statement, the rule applied, and one of
        :data:`polyrefine.reproduce.verdicts.VERDICTS`.
    items : dict, optional
        The numbers per mesh (``count_ratio``) or per mesh and strategy that
        the verdict counts, each with its own ``"verdict"`` (JSON key
        ``per_mesh``).
    n_reproduced, n_items : int, optional
        How many items are reproduced, out of how many.
    norm : str, optional
        The error compared (``lower_error``).
    numbers : dict
        The claim's headline numbers (mean ratio, accuracy, shares, ...).
    detail : dict, optional
        Supporting numbers behind the items (the weak-network comparison:
        every error ratio per method).
    """

    kind: str
    claim: str
    rule: str
    verdict: str
    items: dict | None = None
    n_reproduced: int | None = None
    n_items: int | None = None
    norm: str | None = None
    numbers: dict = field(default_factory=dict)
    detail: dict | None = None

    def __post_init__(self):
        if self.kind not in CLAIM_KINDS:
            raise ValueError(f"unknown claim kind {self.kind!r}")  # a bug of the caller, not bad input

    @property
    def counted(self) -> bool:
        """Whether the verdict counts items (``n_reproduced`` of ``n_items``)."""
        return self.n_items is not None

    def with_detail(self, detail: dict) -> Claim:
        return replace(self, detail=detail)

    def to_json(self) -> dict:
        d = {"claim": self.claim}
        if self.norm is not None:
            d["norm"] = self.norm
        d["rule"] = self.rule
        if self.items is not None:
            d["per_mesh"] = self.items
        d.update(self.numbers)
        d["verdict"] = self.verdict
        if self.counted:
            d["n_reproduced"] = self.n_reproduced
            d["n_items"] = self.n_items
        if self.detail is not None:
            d["ratios"] = self.detail
        return d

    @classmethod
    def from_json(cls, kind: str, d: dict) -> Claim:
        fixed = {"claim", "norm", "rule", "per_mesh", "verdict", "n_reproduced", "n_items", "ratios"}
        return cls(
            kind=kind,
            claim=d["claim"],
            rule=d["rule"],
            verdict=d["verdict"],
            items=d.get("per_mesh"),
            n_reproduced=d.get("n_reproduced"),
            n_items=d.get("n_items"),
            norm=d.get("norm"),
            numbers={k: v for k, v in d.items() if k not in fixed},
            detail=d.get("ratios"),
        )


@dataclass
class SectionRecord:
    """What a report section's ``compute`` returns (see :mod:`polyrefine.reproduce.sections`).

    Attributes
    ----------
    results : dict
        The section's top-level keys of ``results.json`` (JSON-ready; every
        number its ``render`` prints comes from ``results.json``).
    timings : dict
        Its machine-dependent numbers, written under ``results.json["timings"]``.
    data : dict
        What its ``draw`` needs beyond the numbers (meshes, per-cell arrays);
        not written to JSON.
    """

    results: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    data: dict = field(default_factory=dict)
