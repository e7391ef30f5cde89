"""Plots: one PolyCollection per mesh, metric panels per strategy, PNG output, no pyplot."""

import subprocess
import sys

import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from polyrefine import PolyMesh, plot, quality


def small_mesh():
    pts = [[0, 0], [0.5, 0], [1, 0], [0, 0.5], [0.5, 0.5], [1, 0.5], [0, 1], [1, 1], [0.5, 1]]
    return PolyMesh(pts, [[0, 1, 4, 3], [1, 2, 5], [1, 5, 4], [3, 4, 5, 7, 8, 6]])


def test_plot_mesh_artists():
    mesh = small_mesh()
    ax = plot.plot_mesh(mesh, cell_values=[0.1, 0.2, 0.3, 0.4])
    (coll,) = [c for c in ax.collections if isinstance(c, PolyCollection)]
    paths = coll.get_paths()
    assert len(paths) == mesh.n_cells
    for p, poly in zip(paths, mesh.polygons(), strict=True):
        np.testing.assert_allclose(p.vertices[: len(poly)], poly)
    np.testing.assert_array_equal(coll.get_array(), [0.1, 0.2, 0.3, 0.4])
    (dots,) = ax.lines  # all vertices in one Line2D of markers, the aligned vertex (1, 0.5) included
    assert dots.get_linestyle() == "None" and len(dots.get_xdata()) == mesh.n_points
    assert len(ax.figure.axes) == 2  # the plot and its colour bar
    assert ax.get_aspect() == 1.0


def test_plot_mesh_metric_by_name_and_given_axes():
    mesh = small_mesh()
    fig = Figure()
    ax = fig.add_subplot()
    out = plot.plot_mesh(mesh, ax=ax, cell_values="CR", show_vertices=False, colorbar=False)
    assert out is ax and not ax.lines and len(fig.axes) == 1
    np.testing.assert_allclose(ax.collections[0].get_array(), quality.metrics(mesh)["CR"])
    mesh = mesh.with_data(cell_data={"labels": np.array([4, 3, 3, 6])})
    ax = plot.plot_mesh(mesh, cell_values="labels")
    np.testing.assert_array_equal(ax.collections[0].get_array(), [4, 3, 3, 6])


def test_plot_mesh_bad_values():
    mesh = small_mesh()
    with pytest.raises(ValueError, match=r"expected \(4,\), one value per cell"):
        plot.plot_mesh(mesh, cell_values=[1, 2, 3])
    with pytest.raises(ValueError, match="unknown cell field 'XX'"):
        plot.plot_mesh(mesh, cell_values="XX")


def test_png_is_drawn(tmp_path):
    from matplotlib.image import imread

    mesh = small_mesh()
    path = plot.savefig(plot.plot_mesh(mesh).figure, tmp_path / "m.png", dpi=60)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = imread(path)[..., :3]
    ink = (img.sum(-1) < 2.5).mean()
    # edges and dots are drawn, on a mostly white background
    assert 0.01 < ink < 0.5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.png"]


@pytest.mark.parametrize("kind", plot.KINDS)
def test_plot_metrics_panels(tmp_path, kind):
    rng = np.random.default_rng(0)
    by = {s: {k: rng.random(30 + 10 * i) for k in quality.METRICS} for i, s in enumerate(["mp", "cnn-mp", "cnn-rp"])}
    fig = plot.plot_metrics(by, kind=kind)
    axes = [a for a in fig.axes if a.get_visible()]
    assert [a.get_title() for a in axes] == [quality.NAMES[k] for k in quality.METRICS]
    if kind == "hist":
        # one step histogram per strategy, each summing to 1 (fraction of cells)
        for ax in axes:
            assert len(ax.patches) == 3
        assert [t.get_text() for t in axes[0].get_legend().get_texts()] == list(by)
    else:
        for ax in axes:
            assert [t.get_text() for t in ax.get_xticklabels()] == list(by)
    if kind == "box":
        # the median lines sit at the medians of the data
        for ax, key in zip(axes, quality.METRICS, strict=True):
            medians = [
                ln.get_ydata()[0]
                for ln in ax.lines
                if len(ln.get_xdata()) == 2 and ln.get_ydata()[0] == ln.get_ydata()[1]
            ]
            for s in by:
                assert any(np.isclose(m, np.median(by[s][key])) for m in medians)
    plot.savefig(fig, tmp_path / f"{kind}.png", dpi=50)
    assert (tmp_path / f"{kind}.png").stat().st_size > 1000


def test_plot_metrics_single_dict_subset_and_errors():
    m = quality.metrics(small_mesh())
    fig = plot.plot_metrics(m, metrics=["CR", "MA"], ncols=2)
    assert [a.get_title() for a in fig.axes] == ["Circle Ratio", "Minimum Angle"]
    with pytest.raises(ValueError, match="unknown plot kind 'pie'"):
        plot.plot_metrics(m, kind="pie")
    with pytest.raises(ValueError, match="lacks metric"):
        plot.plot_metrics({"a": {"CR": m["CR"]}})


def test_imports_stay_light():
    code = (
        "import sys, polyrefine\n"
        "before = {m for m in ('matplotlib', 'meshio') if m in sys.modules}\n"
        "import polyrefine.plot, polyrefine.io, polyrefine.quality\n"
        "after = {m for m in ('matplotlib', 'meshio') if m in sys.modules}\n"
        "assert after <= before, after - before\n"
        "from polyrefine import PolyMesh\n"
        "m = PolyMesh([[0, 0], [1, 0], [0, 1]], [[0, 1, 2]])\n"
        "polyrefine.plot.plot_metrics(polyrefine.quality.metrics(m))\n"
        "polyrefine.plot.plot_mesh(m)\n"
        "plt = sys.modules.get('matplotlib.pyplot')\n"
        "assert plt is None or plt.get_fignums() == []  # no pyplot figure, nothing to show\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
