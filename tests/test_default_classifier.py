"""The library's default classifier: ``cnn4-ranked``, whose labels do not change under the square's symmetries.

``classifier=None`` means it everywhere (refine, adapt, the command line), and a mesh refined with it turns with
the mesh: ``refine(rot90(m)) == rot90(refine(m))`` cell for cell, numbering aside.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

import polyrefine as pr
from polyrefine import adapt, classify, meshes
from polyrefine.cli import main

ROT90 = np.array([[0.0, -1.0], [1.0, 0.0]])


def rotated(mesh):
    """``mesh`` turned by 90 degrees about the origin (cells stay counter-clockwise, first vertex kept)."""
    return pr.PolyMesh(mesh.points @ ROT90.T, (mesh.connectivity, mesh.offsets))


def cell_cycles(conn, offs):
    """Each cell as its cycle of point indices, started at its smallest index (orientation kept)."""
    out = []
    for c in range(len(offs) - 1):
        cyc = conn[offs[c] : offs[c + 1]]
        out.append(tuple(np.roll(cyc, -int(np.argmin(cyc))).tolist()))
    return sorted(out)


def assert_same_cells(a, b, rtol=1e-9):
    """``a`` and ``b`` have the same cells up to numbering, their points matched to round-off."""
    assert a.n_cells == b.n_cells
    used_a, used_b = np.unique(a.connectivity), np.unique(b.connectivity)
    assert len(used_a) == len(used_b)
    scale = np.ptp(a.points, axis=0).max()
    dist, idx = cKDTree(b.points[used_b]).query(a.points[used_a])
    assert dist.max() <= rtol * scale, f"{int((dist > rtol * scale).sum())} points unmatched"
    amap = np.full(a.n_points, -1, dtype=np.int64)
    amap[used_a] = used_b[idx]
    assert cell_cycles(amap[a.connectivity], a.offsets) == cell_cycles(b.connectivity, b.offsets)


def test_default_is_cnn4_ranked():
    assert classify.DEFAULT == "cnn4-ranked"
    assert classify.DEFAULT in classify.available()
    assert classify.resolve(None) is classify.resolve("cnn4-ranked")


def test_refine_and_adapt_use_the_default():
    mesh = meshes.voronoi(120, rng=3)
    for strategy in ("cnn-mp", "cnn-rp"):
        got = pr.refine(mesh, strategy, result=True)
        ref = pr.refine(mesh, strategy, classifier="cnn4-ranked", result=True)
        np.testing.assert_array_equal(got.labels, ref.labels)
        np.testing.assert_array_equal(got.mesh.connectivity, ref.mesh.connectivity)
        np.testing.assert_array_equal(got.mesh.points, ref.mesh.points)
    hist = adapt.run(mesh, "sine", "vem", "cnn-rp", steps=1)
    assert hist.settings["classifier"] == "cnn4-ranked"


def test_cli_refine_default_model(tmp_path):
    src, out, ref = tmp_path / "m.npz", tmp_path / "a.npz", tmp_path / "b.npz"
    pr.io.write(src, meshes.voronoi(80, rng=4))
    assert main(["refine", str(src), "-o", str(out), "--strategy", "cnn-rp"]) == 0
    assert main(["refine", str(src), "-o", str(ref), "--strategy", "cnn-rp", "--model", "cnn4-ranked"]) == 0
    a, b = pr.io.read(out), pr.io.read(ref)
    np.testing.assert_array_equal(a.connectivity, b.connectivity)
    np.testing.assert_array_equal(a.points, b.points)


@pytest.mark.parametrize("order", ["sequential", "simultaneous"])
@pytest.mark.parametrize("strategy", ["cnn-mp", "cnn-rp"])
@pytest.mark.parametrize("seed", [0, 1])
def test_default_refinement_turns_with_the_mesh(strategy, order, seed):
    mesh = meshes.voronoi(200, rng=seed)
    ref = pr.refine(mesh, strategy, order=order)
    got = pr.refine(rotated(mesh), strategy, order=order)
    assert_same_cells(got, rotated(ref))


def test_same_cells_check_can_fail():
    # the check above sees a refinement that does not turn with the mesh: cnn4's labels change under rot90
    mesh = meshes.voronoi(200, rng=0)
    ref = pr.refine(mesh, "cnn-rp", classifier="cnn4")
    got = pr.refine(rotated(mesh), "cnn-rp", classifier="cnn4")
    with pytest.raises(AssertionError):
        assert_same_cells(got, rotated(ref))
