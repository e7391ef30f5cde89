"""Figures of meshes and of quality-metric distributions.

Every function returns the matplotlib ``Axes`` or ``Figure`` it drew on and
never calls ``show()``. New figures are plain :class:`matplotlib.figure.Figure`
objects, not pyplot figures: they belong to no GUI backend, are rendered
with Agg by ``fig.savefig("x.png")`` (or :func:`savefig`, which writes
atomically) and are freed when dropped. Pass ``ax`` from
``matplotlib.pyplot.subplots()`` to draw into an interactive session instead.

matplotlib is imported inside the functions, so ``import polyrefine`` stays
light: ``matplotlib.figure`` alone takes 0.5-1 s to import, as long as the
whole of polyrefine (``python -X importtime``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import geometry, quality
from .errors import InputError
from .io import atomic_path

__all__ = ["plot_mesh", "plot_metrics", "savefig", "KINDS", "MAX_PIXELS"]

#: The largest raster image :func:`savefig` writes, in pixels (width x height): 100 megapixels, 400 MB of RGBA.
MAX_PIXELS = 100_000_000

#: Vector formats: their size does not grow with ``dpi``.
_VECTOR = {"pdf", "svg", "svgz", "eps", "ps", "pgf"}

#: What :func:`savefig` fixes so that the same figure gives the same bytes: no creation date, fixed SVG ids.
_DETERMINISTIC_METADATA = {
    "pdf": {"CreationDate": None},
    "svg": {"Date": None},
    "svgz": {"Date": None},
    "eps": {"CreationDate": None},
    "ps": {"CreationDate": None},
}

#: Kinds of distribution plot accepted by :func:`plot_metrics`.
KINDS = ("box", "violin", "hist")


def plot_mesh(
    mesh,
    ax=None,
    cell_values=None,
    *,
    show_vertices=True,
    cmap="viridis",
    vmin=None,
    vmax=None,
    colorbar=True,
    label=None,
    facecolor="white",
    edgecolor="black",
    linewidth=None,
    vertex_size=None,
    vertex_color="black",
    title=None,
):
    """Draw a mesh: cell edges, optional per-cell colours, vertices as dots.

    All cells go into one :class:`~matplotlib.collections.PolyCollection`.

    Parameters
    ----------
    mesh : PolyMesh
    ax : matplotlib.axes.Axes, optional
        Where to draw; a new figure is made if omitted.
    cell_values : array_like of shape (n_cells,) or str, optional
        A value per cell, coloured with ``cmap``; or the name of a quality
        metric (``"CR"``, ...) or of an entry of ``mesh.cell_data`` (meshes
        read by :func:`polyrefine.io.read`).
    show_vertices : bool
        Mark every vertex with a dot, as in the paper's figures (aligned
        vertices included, so hanging nodes are visible).
    cmap, vmin, vmax : colour map and its limits for ``cell_values``.
    colorbar : bool
        Add a colour bar when ``cell_values`` is given.
    label : str, optional
        Colour-bar label (default: the name when ``cell_values`` is a str).
    facecolor, edgecolor, linewidth : style of the cells; ``linewidth``
        defaults to a width that shrinks with the number of cells.
    vertex_size, vertex_color : style of the vertex dots (marker size in
        points; default shrinks with the number of cells, 4 for a coarse mesh).
    title : str, optional

    Returns
    -------
    matplotlib.axes.Axes

    Examples
    --------
    >>> ax = plot_mesh(mesh, cell_values="CR")  # doctest: +SKIP
    >>> ax.figure.savefig("mesh.png")           # doctest: +SKIP
    """
    from matplotlib.collections import PolyCollection  # lazy: see the module docstring

    values, name = _cell_values(mesh, cell_values)
    # keep dense meshes readable: sizes scale with the typical cell width
    density = 1.0 / np.sqrt(max(mesh.n_cells, 1))
    if linewidth is None:
        linewidth = float(np.clip(10 * density, 0.1, 1.0))
    if vertex_size is None:
        vertex_size = float(np.clip(30 * density, 0.3, 4.0))
    if ax is None:
        ax = _new_figure(figsize=(5, 5)).add_subplot()
    coll = PolyCollection(
        mesh.polygons(),
        closed=True,
        edgecolors=edgecolor,
        linewidths=linewidth,
        facecolors=facecolor,
    )
    if values is not None:
        coll.set_array(values)
        coll.set_cmap(cmap)
        coll.set_clim(vmin, vmax)
    ax.add_collection(coll)
    if show_vertices and mesh.n_points:
        used = geometry.unique_sorted(mesh.connectivity)
        ax.plot(*mesh.points[used].T, linestyle="none", marker="o", markersize=vertex_size, color=vertex_color)
    if mesh.n_cells:
        lo, hi = mesh.points[mesh.connectivity].min(0), mesh.points[mesh.connectivity].max(0)
        pad = 0.02 * max(float((hi - lo).max()), 1e-300)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    if values is not None and colorbar:
        cb = ax.figure.colorbar(coll, ax=ax, shrink=0.8)
        if label or name:
            cb.set_label(label or name)
    if title:
        ax.set_title(title)
    return ax


def plot_metrics(
    metrics_by_strategy,
    metrics=None,
    *,
    kind="box",
    ncols=3,
    bins=20,
    fig=None,
    title=None,
):
    """Distributions of quality metrics, one panel per metric, strategies side by side.

    Parameters
    ----------
    metrics_by_strategy : dict of str to dict of str to ndarray
        ``{"mp": quality.metrics(m1), "cnn-rp": quality.metrics(m2), ...}``;
        a single metrics dict (values are arrays) is shown as one entry.
    metrics : sequence of str, optional
        Which metrics, in panel order; default all six
        (:data:`polyrefine.quality.METRICS`).
    kind : {"box", "violin", "hist"}
        Box plots or violin plots per strategy, or overlaid step histograms
        on [0, 1] with ``bins`` bins (fraction of cells).
    ncols : int
        Panels per row.
    fig : matplotlib.figure.Figure, optional
        Figure to draw into (cleared first); a new one otherwise.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        With one Axes per metric, titled with the metric's name.
    """
    if kind not in KINDS:
        raise InputError(f"unknown plot kind {kind!r}; choose one of {', '.join(KINDS)}")
    data = dict(metrics_by_strategy)
    if data and all(isinstance(v, np.ndarray) for v in data.values()):
        data = {"mesh": data}
    if not data:
        raise InputError("no metrics to plot")
    names = list(data)
    metrics = list(quality.METRICS if metrics is None else metrics)
    for s, m in data.items():
        missing = [k for k in metrics if k not in m]
        if missing:
            raise InputError(f"strategy {s!r} lacks metric(s) {', '.join(missing)}")
    ncols = max(1, min(int(ncols), len(metrics)))
    nrows = -(-len(metrics) // ncols)
    if fig is None:
        fig = _new_figure(figsize=(3.4 * ncols + 0.4, 2.9 * nrows + 0.4))
    else:
        fig.clear()
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    colours = [f"C{i % 10}" for i in range(len(names))]
    pos = np.arange(1, len(names) + 1)
    for ax, key in zip(axes, metrics, strict=False):  # spare panels stay empty
        values = [np.asarray(data[s][key], dtype=np.float64).ravel() for s in names]
        values = [v[np.isfinite(v)] for v in values]
        if kind == "hist":
            edges = np.linspace(0.0, 1.0, bins + 1)
            for v, s, c in zip(values, names, colours, strict=True):
                w = np.full(len(v), 1.0 / max(len(v), 1))
                ax.hist(np.clip(v, 0, 1), bins=edges, weights=w, histtype="step", color=c, label=s, linewidth=1.4)
            ax.set_xlim(0, 1)
            ax.set_xlabel(key)
            ax.set_ylabel("fraction of cells")
        else:
            shown = [v if len(v) else np.array([np.nan]) for v in values]
            if kind == "box":
                art = ax.boxplot(shown, positions=pos, widths=0.6, patch_artist=True, showfliers=True)
                for patch, c in zip(art["boxes"], colours, strict=True):
                    patch.set_facecolor(c)
                    patch.set_alpha(0.55)
            else:
                ok = [i for i, v in enumerate(values) if len(v)]
                if ok:
                    art = ax.violinplot([values[i] for i in ok], positions=pos[ok], widths=0.7, showmedians=True)
                    for body, i in zip(art["bodies"], ok, strict=True):
                        body.set_facecolor(colours[i])
            ax.set_xticks(pos, names, rotation=30 if len(names) > 3 else 0)
            ax.set_xlim(0.4, len(names) + 0.6)
            ax.set_ylim(-0.03, 1.03)
        ax.set_title(quality.NAMES.get(key, key), fontsize=10)
        ax.grid(True, axis="y", alpha=0.3)
    for ax in axes[len(metrics) :]:
        ax.set_visible(False)
    if kind == "hist" and len(names) > 1:
        axes[0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


def savefig(fig, path, dpi=150, **kwargs):
    """Save a figure atomically (the file appears complete or not at all) and reproducibly.

    The same figure gives the same bytes in every format: PDF/PS without a
    creation date, SVG without a date and with fixed element ids
    (``svg.hashsalt``); PNG carries no date anyway.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or Path
        The extension picks the format (png, pdf, svg, ...).
    dpi : float
        Positive; a raster image may have at most :data:`MAX_PIXELS` pixels
        and 65535 per side (figure size in inches x dpi).

    Returns
    -------
    Path

    Raises
    ------
    InputError
        A non-positive or non-finite ``dpi``, or a raster image too large.
    """
    import matplotlib  # lazy: see the module docstring

    path = Path(path)
    fmt = kwargs.get("format") or path.suffix.lower().lstrip(".") or matplotlib.rcParams["savefig.format"]
    dpi = float(dpi)
    if not np.isfinite(dpi) or dpi <= 0:
        raise InputError(f"{path}: dpi must be a positive number, got {dpi}")
    if fmt not in _VECTOR:
        w, h = (float(x) * dpi for x in fig.get_size_inches())
        if w * h > MAX_PIXELS or max(w, h) >= 2**16:
            raise InputError(
                f"{path}: an image of {w:,.0f} x {h:,.0f} pixels at dpi {dpi:g} is too large (at most "
                f"{MAX_PIXELS:,} pixels and 65535 per side); use a smaller dpi"
            )
    meta = {**_DETERMINISTIC_METADATA.get(fmt, {}), **(kwargs.pop("metadata", None) or {})}
    if meta:
        kwargs["metadata"] = meta
    with atomic_path(path) as tmp, matplotlib.rc_context({"svg.hashsalt": "polyrefine"}):
        fig.savefig(tmp, dpi=dpi, **kwargs)
    return path


def _new_figure(figsize):
    from matplotlib.figure import Figure  # lazy: see the module docstring

    return Figure(figsize=figsize, layout="constrained")


def _cell_values(mesh, cell_values):
    if cell_values is None:
        return None, None
    name = None
    if isinstance(cell_values, str):
        name = cell_values
        data = mesh.cell_data
        if name in quality.METRICS:
            cell_values = quality.metrics(mesh)[name]
        elif name in data:
            cell_values = data[name]
        else:
            known = list(quality.METRICS) + list(data)
            raise InputError(f"unknown cell field {name!r}; choose one of {', '.join(known)}")
    values = np.asarray(cell_values, dtype=np.float64)
    if values.shape != (mesh.n_cells,):
        raise InputError(f"cell_values has shape {values.shape}, expected ({mesh.n_cells},), one value per cell")
    return values, name
