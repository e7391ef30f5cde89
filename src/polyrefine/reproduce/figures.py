"""Figures of the reproduction report, one PNG each (matplotlib).

Every function draws one figure of the paper from the numbers and meshes of
a report section's record (the sections' ``draw`` plan them as jobs), saves
it and closes it. The
backend is the caller's choice: ``polyrefine reproduce`` selects Agg; a
library user without a display gets matplotlib's own headless fallback.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

from .. import plot
from .constants import MESH_TITLES, METRICS, SAMPLE_STRATEGIES, STRATEGIES, STRATEGY_LABEL

__all__ = [
    "draw_mesh",
    "mesh_grid",
    "sample_cells",
    "quality",
    "confusion",
    "convergence_grid",
    "STRATEGY_STYLE",
    "NORM_TITLE",
    "DPI",
]

#: Line style of each strategy's curves (its label is :data:`~.constants.STRATEGY_LABEL`).
STRATEGY_STYLE = {
    "mp": {"color": "#d62728", "marker": "o"},
    "cnn-rp": {"color": "#1f77b4", "marker": "s"},
    "cnn-mp": {"color": "#2ca02c", "marker": "^"},
}
NORM_TITLE = {
    "h1": "VEM discrete $H^1$ error",
    "dg": "DG-norm error",
    "velocity_h1": "velocity broken $H^1$ error",
    "pressure_l2": "pressure $L^2$ error",
    "l2": "$L^2$ error",
    "energy": "energy error",
}
DPI = 110


def _save(fig, path):
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def draw_mesh(ax, mesh, linewidth=None, vertices=False, color="k"):
    """Draw ``mesh`` on ``ax`` with :func:`polyrefine.plot.plot_mesh`, line width scaled to the cell count."""
    lw = linewidth if linewidth is not None else max(0.15, min(1.0, 6.0 / np.sqrt(max(mesh.n_cells, 1))))
    plot.plot_mesh(mesh, ax=ax, show_vertices=vertices, linewidth=lw, edgecolor=color, colorbar=False)
    ax.set_xticks([])
    ax.set_yticks([])
    return ax


def mesh_grid(rows: dict, columns: list, path, title=None):
    """A grid of meshes: ``rows[row_name] = [mesh per column]``."""
    nr, nc = len(rows), len(columns)
    fig, axes = plt.subplots(nr, nc, figsize=(2.4 * nc, 2.4 * nr), squeeze=False)
    for i, (rname, ms) in enumerate(rows.items()):
        for j, m in enumerate(ms):
            ax = axes[i, j]
            draw_mesh(ax, m)
            if i == 0:
                ax.set_title(columns[j], fontsize=10)
            if j == 0:
                ax.set_ylabel(MESH_TITLES.get(rname, rname), fontsize=10)
            ax.text(0.5, -0.02, f"{m.n_cells} cells", transform=ax.transAxes, ha="center", va="top", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def sample_cells(samples: dict, path):
    """The paper's Figure of sample polygons refined by MP / CNN-MP / CNN-RP, labels as columns."""
    order = SAMPLE_STRATEGIES
    labels = sorted(samples)
    fig, axes = plt.subplots(len(order), len(labels), figsize=(2.3 * len(labels), 2.3 * len(order)), squeeze=False)
    names = {3: "triangle", 4: "quad", 5: "pentagon", 6: "hexagon"}
    for j, L in enumerate(labels):
        poly = np.asarray(samples[L]["polygon"])
        for i, s in enumerate(order):
            ax = axes[i, j]
            draw_mesh(ax, samples[L][s], linewidth=0.9, color="#1f4e9c")
            ax.plot(poly[:, 0], poly[:, 1], "k.", ms=6)
            if i == 0:
                ax.set_title(f"L = {L} ({names.get(L, L)})", fontsize=10)
            if j == 0:
                ax.set_ylabel(STRATEGY_LABEL[s], fontsize=10)
            ax.text(
                0.5,
                -0.02,
                f"{samples[L][s].n_cells} children",
                transform=ax.transAxes,
                ha="center",
                va="top",
                fontsize=8,
            )
    fig.tight_layout()
    return _save(fig, path)


def quality(values: dict, mesh_name: str, path):
    """Distributions of the six metrics on one mesh, the three strategies overlaid.

    ``values[strategy][metric]`` is the per-cell array of values; drawn by
    :func:`polyrefine.plot.plot_metrics` as histograms on [0, 1] (fraction
    of cells), like the paper's figure.
    """
    fig = plot.plot_metrics(
        {STRATEGY_LABEL[s]: values[s] for s in STRATEGIES},
        list(METRICS),
        kind="hist",
        ncols=3,
        title=f"{MESH_TITLES.get(mesh_name, mesh_name)}: quality metrics after three uniform refinements",
    )
    fig.savefig(path, dpi=DPI)
    return path


def confusion(entry: dict, name: str, path):
    """Row-normalized confusion matrix with counts."""
    cm = np.asarray(entry["matrix"], dtype=float)
    labels = entry["labels"]
    norm = cm / np.maximum(cm.sum(1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(0.6 * len(labels) + 2.2, 0.6 * len(labels) + 1.8))
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    for i in range(len(labels)):
        for j in range(len(labels)):
            ax.text(
                j,
                i,
                f"{norm[i, j]:.1%}\n{int(cm[i, j])}",
                ha="center",
                va="center",
                fontsize=7,
                color="white" if norm[i, j] > 0.6 else "black",
            )
    ax.set_xticks(range(len(labels)))
    ax.set_xticklabels(labels)
    ax.set_yticks(range(len(labels)))
    ax.set_yticklabels(labels)
    ax.set_xlabel("predicted label")
    ax.set_ylabel("true label")
    ax.set_title(f"{name}: test accuracy {entry['accuracy']:.1%}", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def _tick(v, _pos=None):
    if v >= 1e4 or v < 1e-3:
        m, e = f"{v:.0e}".split("e")
        return f"{m}e{int(e)}"
    return f"{v:g}"


def convergence_grid(panels: dict, columns: list, path, title=None):
    """Error against ndofs, log-log, one row per mesh, one column per panel kind.

    ``panels[mesh][j] = (ylabel, {series_label: (ndofs, errors, style)})``.
    """
    rows = list(panels)
    nc = len(columns)
    fig, axes = plt.subplots(len(rows), nc, figsize=(3.6 * nc, 2.7 * len(rows)), squeeze=False)
    for i, mesh in enumerate(rows):
        for j in range(nc):
            ax = axes[i, j]
            ylabel, series = panels[mesh][j]
            for lab, (x, y, style) in series.items():
                ax.loglog(x, y, label=lab, lw=1.2, ms=4, **style)
            # labelled ticks at 1, 2, 5 x 10^k and no minor ticks: readable on short ranges, and cheap
            # (matplotlib's minor log ticks dominate the drawing time of these grids)
            for axis, lim in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
                decades = np.log10(max(lim) / max(min(lim), 1e-300))
                subs = (1.0, 2.0, 5.0) if decades < 1.6 else ((1.0, 3.0) if decades < 3 else (1.0,))
                axis.set_major_locator(LogLocator(base=10, subs=subs))
                axis.set_major_formatter(FuncFormatter(_tick))
                axis.set_minor_locator(NullLocator())
            ax.grid(True, which="major", lw=0.3, alpha=0.5)
            ax.tick_params(labelsize=7)
            if i == 0:
                ax.set_title(columns[j], fontsize=9)
            if i == len(rows) - 1:
                ax.set_xlabel("ndofs", fontsize=8)
            ax.set_ylabel(f"{MESH_TITLES.get(mesh, mesh)}\n{ylabel}", fontsize=8)
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)
