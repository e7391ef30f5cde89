"""`polyrefine refine` command line."""

import numpy as np
import pytest
from test_refine import grid_triangles, voronoi_mesh

import polyrefine as pr
from polyrefine import io
from polyrefine.cli import main


@pytest.fixture
def vtu(tmp_path):
    path = tmp_path / "m.vtu"
    io.write(path, voronoi_mesh(12, rng=3))
    return path


def test_refine_uniform_writes_parent_and_labels(tmp_path, vtu, capsys):
    out = tmp_path / "r.vtu"
    assert main(["refine", str(vtu), "-o", str(out), "--strategy", "cnn-rp", "--steps", "2", "--model", "corner"]) == 0
    m = io.read(out)
    m.is_valid(raise_=True)
    src = io.read(vtu)
    assert m.n_cells > 4 * src.n_cells
    parent = np.asarray(m.cell_data["parent"]).ravel()
    assert parent.min() == 0 and parent.max() == src.n_cells - 1
    np.testing.assert_allclose(np.bincount(parent, weights=m.areas), src.areas, rtol=1e-12)
    labels = np.asarray(m.cell_data["label"]).ravel()
    assert set(np.unique(labels)) <= {3, 4, 5, 6}
    assert "cells ->" in capsys.readouterr().out


def test_refine_same_as_library(tmp_path):
    mesh = grid_triangles(2)
    src = tmp_path / "t.npz"
    io.write(src, mesh)
    out = tmp_path / "r.npz"
    assert main(["refine", str(src), "-o", str(out), "--strategy", "mp", "--steps", "2"]) == 0
    ref = pr.refine(pr.refine(mesh, "mp"), "mp")
    got = io.read(out)
    assert got.n_cells == ref.n_cells
    np.testing.assert_allclose(np.sort(got.areas), np.sort(ref.areas), rtol=1e-12)


def test_refine_fraction_with_markers(tmp_path, vtu):
    out = tmp_path / "f.vtu"
    src = io.read(vtu)
    assert main(["refine", str(vtu), "-o", str(out), "--strategy", "mp", "--fraction", "0.25", "--marker", "area"]) == 0
    m = io.read(out)
    parent = np.asarray(m.cell_data["parent"]).ravel()
    counts = np.bincount(parent, minlength=src.n_cells)
    k = int(np.ceil(0.25 * src.n_cells))
    assert (counts > 1).sum() == k
    # the refined ones are the largest cells
    assert set(np.flatnonzero(counts > 1)) == set(np.argsort(-src.areas)[:k])
    assert (
        main(["refine", str(vtu), "-o", str(out), "--fraction", "0.5", "--marker", "random", "--strategy", "mp"]) == 0
    )


def test_refine_bad_input_one_line_exit_2(tmp_path, vtu, capsys):
    out = tmp_path / "x.vtu"
    assert main(["refine", str(vtu), "-o", str(out), "--strategy", "nope"]) == 2
    err = capsys.readouterr().err
    assert "valid strategies: mp, cnn-mp, cnn-rp" in err and err.count("\n") == 1
    assert main(["refine", str(vtu), "-o", str(out), "--steps", "0"]) == 2
    assert main(["refine", str(vtu), "-o", str(out), "--fraction", "0.3", "--marker", "nofield"]) == 2
    assert main(["refine", str(tmp_path / "missing.vtu"), "-o", str(out)]) == 2
    assert main(["refine", str(vtu), "-o", str(tmp_path / "nodir" / "x.vtu"), "--strategy", "mp"]) == 2
    assert not out.exists()


def test_refine_default_model_three_steps_as_a_new_user_types_it(tmp_path, capsys):
    """`polyrefine refine m.vtu -o r.vtu --strategy cnn-rp --steps 3` on the paper's triangles: 2048 cells."""
    src = tmp_path / "m.vtu"
    io.write(src, grid_triangles(4))
    out = tmp_path / "r.vtu"
    assert main(["refine", str(src), "-o", str(out), "--strategy", "cnn-rp", "--steps", "3"]) == 0
    m = io.read(out)
    assert m.n_cells == 2048
    assert set(np.unique(np.asarray(m.cell_data["label"]))) == {3}
