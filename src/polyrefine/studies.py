"""Estimator-driven adaptivity on the L-shaped domain: the study and its figures (docs/design.md#adaptivity, docs/design.md#estimators).

:func:`lshape_study` runs, for each method (VEM, PolyDG p = 1) and each
strategy (MP, CNN-MP, CNN-RP), the residual-estimator loop with bulk marking
(:func:`polyrefine.adapt.run` with ``estimator="residual"``,
``marking="bulk"``) and uniform refinement, on the corner singularity
``u = r^(2/3) sin(2 theta / 3)`` and on a smooth problem on the same domain,
and returns every curve, the convergence rates and the effectivity indices as
plain JSON-ready data; :func:`figure_convergence`, :func:`figure_effectivity`
and :func:`figure_meshes` draw them.

Rates are least-squares slopes of ``-log(error)`` against ``log(ndofs)``:
``"rate"`` over every step and ``"rate_asymptotic"`` over the second half of
the steps (the coarse start is pre-asymptotic). Optimal is 1/2 for the
H1 / DG norm at degree 1; uniform refinement gives about 1/3 on the L-shape.

Examples
--------
>>> from polyrefine import studies
>>> res = studies.lshape_study(max_ndofs=2000)                  # doctest: +SKIP
>>> res["curves"]["vem"]["cnn-rp"]["adaptive"]["rate_asymptotic"]  # doctest: +SKIP
0.53
"""

from __future__ import annotations

import numpy as np

from . import adapt, problems
from .errors import InputError
from .mesh import PolyMesh
from .plot import plot_mesh, savefig
from .refinement.strategy import CNN_MP, CNN_RP, MP

__all__ = [
    "lshape_mesh",
    "lshape_problem",
    "smooth_problem",
    "lshape_study",
    "curve_of",
    "figure_convergence",
    "figure_effectivity",
    "figure_meshes",
    "METHODS",
    "STRATEGIES",
]

METHODS = ("vem", "dg")
#: The built-in strategies of :data:`polyrefine.refinement.STRATEGIES`, in the registry's order.
STRATEGIES = tuple(s.name for s in (MP, CNN_MP, CNN_RP))


def lshape_mesh(n: int = 2, kind: str = "squares") -> PolyMesh:
    """Squares of side ``1 / n`` covering the L-shape ``(-1, 1)^2`` minus ``[0, 1] x [-1, 0]`` (``3 n^2`` cells).

    ``kind="triangles"`` splits every square by its diagonal parallel to ``x = y`` (``6 n^2`` triangles).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError(f"n must be a positive integer, not {n!r}")
    if kind not in ("squares", "triangles"):
        raise InputError(f"kind must be 'squares' or 'triangles', not {kind!r}")
    m = 2 * n + 1
    xs = np.linspace(-1.0, 1.0, m)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    gi, gj = np.meshgrid(np.arange(2 * n), np.arange(2 * n), indexing="ij")  # squares (i, j) of the full grid
    keep = ~((gi >= n) & (gj < n))
    i, j = gi[keep], gj[keep]
    cells = np.stack([i * m + j, (i + 1) * m + j, (i + 1) * m + j + 1, i * m + j + 1], axis=1)
    used = np.unique(cells)
    remap = np.full(m * m, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    pts = np.column_stack([X.ravel(), Y.ravel()])[used]
    cells = remap[cells]
    if kind == "triangles":
        cells = np.concatenate([cells[:, [0, 1, 2]], cells[:, [0, 2, 3]]], axis=1).reshape(-1, 3)
    return PolyMesh(pts, cells)


def lshape_problem():
    """The corner singularity ``u = r^(2/3) sin(2 theta / 3)``, ``f = 0``, ``g = u``: ``problems.get("lshape")``."""
    return problems.get("lshape")


def smooth_problem():
    """The smooth problem on the L-shape, ``u = sin(pi x) sin(pi y)``: ``problems.get("lshape_smooth")``."""
    return problems.get("lshape_smooth")


def curve_of(hist) -> dict:
    """The JSON-ready curve of a :class:`polyrefine.adapt.History` run with the residual estimator."""
    norm = hist.settings["norm"]
    n = len(hist)
    has_err = bool(hist.steps and norm in hist.steps[0].errors)
    out = {
        "ndofs": hist.ndofs.tolist(),
        "n_cells": hist.n_cells.tolist(),
        "estimator": hist.estimator.tolist(),
        "error": hist.error(norm).tolist() if has_err else None,
        "effectivity": hist.effectivity.tolist() if has_err else None,
        "norm": norm,
        "estimator_rate": -hist.rate("estimator") if n > 1 else None,
        "estimator_rate_asymptotic": -hist.rate("estimator", start=n // 2) if n > 3 else None,
        "rate": -hist.rate(norm) if has_err and n > 1 else None,
        "rate_asymptotic": -hist.rate(norm, start=n // 2) if has_err and n > 3 else None,
    }
    if has_err:
        eff = hist.effectivity
        out["effectivity_range"] = [float(eff.min()), float(eff.max())]
        out["effectivity_band"] = float(eff.max() / eff.min())
    return out


def lshape_study(
    methods=METHODS,
    strategies=STRATEGIES,
    *,
    mesh: PolyMesh | None = None,
    theta: float = 0.5,
    max_ndofs: int = 4000,
    max_steps: int = 60,
    uniform_steps: int = 3,
    classifier=None,
    problem=None,
    smooth=None,
    smooth_steps: int = 12,
    order: str = "simultaneous",
    progress=None,
) -> dict:
    """Uniform vs estimator-driven (residual + bulk) refinement on the L-shape, with effectivities.

    Parameters
    ----------
    methods : iterable of {"vem", "dg"}
        PolyDG runs at degree 1.
    strategies : iterable of str
    mesh : PolyMesh, optional
        Initial mesh of the L-shape (default :func:`lshape_mesh` (2), 12 squares).
    theta : float
        Bulk parameter.
    max_ndofs : int
        Adaptive runs stop after the first step with this many dofs.
    max_steps : int
        At most this many adaptive refinements.
    uniform_steps : int
        Uniform refinements.
    classifier
        For the CNN strategies (default :data:`polyrefine.classify.DEFAULT`).
    problem, smooth : Problem, optional
        The singular and the smooth problem (default :func:`lshape_problem`, :func:`smooth_problem`).
    smooth_steps : int
        Adaptive refinements on the smooth problem (its effectivity band).
    order : {"simultaneous", "sequential"}
        Refinement order (:func:`polyrefine.refine`). Simultaneous by default: in the paper's sequential
        order MP's children accumulate the hanging nodes of earlier neighbours and the adaptive MP rate
        drops to about 0.40 (measured: VEM 0.41 / 0.40 second half, PolyDG 0.42 / 0.40, against 0.48 /
        0.47 simultaneous; docs/design.md#estimators).
    progress : callable, optional
        ``progress(label)`` after each run.

    Returns
    -------
    dict
        ``{"settings": ..., "curves": {method: {strategy: {"uniform": curve, "adaptive": curve,
        "smooth": curve}}}, "table": [rows], "meshes": {method: {strategy: final adaptive PolyMesh}}}``;
        a curve is :func:`curve_of`; "meshes" is not JSON (drop it before writing).
    """
    mesh = lshape_mesh(2) if mesh is None else mesh
    problem = lshape_problem() if problem is None else problem
    smooth = smooth_problem() if smooth is None else smooth
    curves, meshes, table = {}, {}, []
    for method in methods:
        curves[method], meshes[method] = {}, {}
        for strategy in strategies:
            common = dict(classifier=classifier, estimator="residual", order=order)
            uni = adapt.run(mesh, problem, method, strategy, steps=uniform_steps, **common)
            ada = adapt.run(
                mesh,
                problem,
                method,
                strategy,
                steps=max_steps,
                marking="bulk",
                theta=theta,
                max_ndofs=max_ndofs,
                **common,
            )
            smo = adapt.run(
                mesh,
                smooth,
                method,
                strategy,
                steps=smooth_steps,
                marking="bulk",
                theta=theta,
                max_ndofs=max_ndofs,
                **common,
            )
            c = {"uniform": curve_of(uni), "adaptive": curve_of(ada), "smooth": curve_of(smo)}
            curves[method][strategy] = c
            meshes[method][strategy] = ada.meshes[-1]
            a, s = c["adaptive"], c["smooth"]
            table.append(
                {
                    "method": method,
                    "strategy": strategy,
                    "steps": len(ada) - 1,
                    "ndofs": a["ndofs"][-1],
                    "rate_uniform": c["uniform"]["rate"],
                    "rate": a["rate"],
                    "rate_asymptotic": a["rate_asymptotic"],
                    "estimator_rate_asymptotic": a["estimator_rate_asymptotic"],
                    "effectivity_lshape": a.get("effectivity_range"),
                    "band_lshape": a.get("effectivity_band"),
                    "effectivity_smooth": s.get("effectivity_range"),
                    "band_smooth": s.get("effectivity_band"),
                    "final_valid": bool(ada.meshes[-1].is_valid()),
                }
            )
            if progress is not None:
                progress(f"{method}/{strategy}")
    settings = {
        "problem": problem.name,
        "smooth": smooth.name,
        "theta": float(theta),
        "max_ndofs": int(max_ndofs),
        "uniform_steps": int(uniform_steps),
        "initial_cells": int(mesh.n_cells),
        "dg_degree": 1,
        "marking": "bulk",
        "estimator": "residual",
        "order": order,
    }
    return {"settings": settings, "curves": curves, "table": table, "meshes": meshes}


# ------------------------------------------------------------------ figures
_LABEL = {s: s.upper() for s in STRATEGIES}
_METHOD = {"vem": "VEM", "dg": "PolyDG p=1"}


def _figure(figsize):
    from matplotlib.figure import Figure  # lazy: 0.5-1 s to import, as long as all of polyrefine

    return Figure(figsize=figsize, layout="constrained")


def figure_convergence(results: dict, path=None):
    """Error (solid) and estimator (dashed) against ndofs per method: uniform and adaptive, each strategy."""
    curves = results["curves"]
    fig = _figure((5.0 * len(curves), 4.2))
    axes = fig.subplots(1, len(curves), squeeze=False)[0]
    for ax, (method, per) in zip(axes, curves.items(), strict=True):
        for k, (strategy, c) in enumerate(per.items()):
            color = f"C{k}"
            for mode, marker in (("uniform", "s"), ("adaptive", "o")):
                cur = c[mode]
                lab = f"{_LABEL.get(strategy, strategy)} {mode}"
                if cur["error"] is not None:
                    r = cur["rate_asymptotic"] if mode == "adaptive" else cur["rate"]
                    ax.loglog(
                        cur["ndofs"],
                        cur["error"],
                        marker=marker,
                        ms=3,
                        color=color,
                        ls="-" if mode == "adaptive" else ":",
                        label=f"{lab} error (rate {r:.2f})",
                    )
                ax.loglog(cur["ndofs"], cur["estimator"], color=color, ls="--", lw=0.8, alpha=0.7)
        nd = np.array(per[next(iter(per))]["adaptive"]["ndofs"], float)
        e0 = per[next(iter(per))]["adaptive"]["error"]
        if e0 is not None:
            ax.loglog(nd, e0[0] * (nd / nd[0]) ** -0.5, color="gray", lw=0.6, label="slope 1/2")
        ax.set_xlabel("ndofs")
        ax.set_ylabel(f"{per[next(iter(per))]['adaptive']['norm']} error / estimator (dashed)")
        ax.set_title(_METHOD.get(method, method))
        ax.legend(fontsize=6)
    if path is not None:
        savefig(fig, path)
    return fig


def figure_effectivity(results: dict, path=None):
    """Effectivity index per step of the adaptive runs (L-shape solid, smooth problem dashed)."""
    curves = results["curves"]
    fig = _figure((5.0 * len(curves), 3.6))
    axes = fig.subplots(1, len(curves), squeeze=False)[0]
    for ax, (method, per) in zip(axes, curves.items(), strict=True):
        for k, (strategy, c) in enumerate(per.items()):
            for mode, ls in (("adaptive", "-"), ("smooth", "--")):
                eff = c[mode]["effectivity"]
                if eff is not None:
                    ax.semilogx(
                        c[mode]["ndofs"],
                        eff,
                        ls=ls,
                        marker="o",
                        ms=3,
                        color=f"C{k}",
                        label=f"{_LABEL.get(strategy, strategy)} {'L-shape' if mode == 'adaptive' else 'smooth'}",
                    )
        ax.set_xlabel("ndofs")
        ax.set_ylabel("effectivity (estimator / error)")
        ax.set_title(_METHOD.get(method, method))
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=6)
    if path is not None:
        savefig(fig, path)
    return fig


def figure_meshes(results: dict, path=None):
    """The final adaptive mesh of every method and strategy."""
    meshes = results["meshes"]
    rows = len(meshes)
    cols = max(len(v) for v in meshes.values())
    fig = _figure((3.4 * cols, 3.4 * rows))
    axes = fig.subplots(rows, cols, squeeze=False)
    for i, (method, per) in enumerate(meshes.items()):
        for j, (strategy, m) in enumerate(per.items()):
            ax = axes[i, j]
            plot_mesh(m, ax=ax, show_vertices=False)
            ax.set_title(
                f"{_METHOD.get(method, method)}, {_LABEL.get(strategy, strategy)}: {m.n_cells} cells", fontsize=8
            )
            ax.set_aspect("equal")
            ax.set_axis_off()
    if path is not None:
        savefig(fig, path)
    return fig
