"""CLI: ``polyrefine quality`` and ``polyrefine plot``, including bad input (one line, exit 2, no file)."""

import meshio
import numpy as np
import pytest

from polyrefine import PolyMesh, io, quality
from polyrefine.cli import main
from polyrefine.cli.quality import format_table


@pytest.fixture
def mesh_file(tmp_path):
    pts = [[0, 0], [0.5, 0], [1, 0], [0, 0.5], [0.5, 0.5], [1, 0.5], [0, 1], [1, 1], [0.5, 1]]
    mesh = PolyMesh(pts, [[0, 1, 4, 3], [1, 2, 5], [1, 5, 4], [3, 4, 5, 7, 8, 6]])
    return io.write(tmp_path / "m.vtu", mesh, cell_data={"label": np.array([4, 3, 3, 6])}), mesh


def files(folder):
    return sorted(p.name for p in folder.iterdir())


def test_quality_table(mesh_file, capsys):
    path, mesh = mesh_file
    assert main(["quality", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"{path}: 4 cells")
    assert out[1].split() == ["metric", "min", "mean", "median", "max"]
    s = quality.summary(quality.metrics(mesh))
    rows = {line.split()[0]: [float(x) for x in line.split()[-4:]] for line in out[2:]}
    assert list(rows) == list(quality.METRICS)
    for k in quality.METRICS:
        np.testing.assert_allclose(rows[k], [s[k][q] for q in ("min", "mean", "median", "max")], atol=5e-5)


def test_quality_plot_and_output(mesh_file, tmp_path, capsys):
    path, mesh = mesh_file
    png, out = tmp_path / "q.png", tmp_path / "q.npz"
    assert main(["quality", str(path), "--plot", str(png), "--kind", "violin", "-o", str(out)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    back = io.read(out)
    np.testing.assert_array_equal(back.cell_data["CR"], quality.metrics(mesh)["CR"])
    np.testing.assert_array_equal(back.cell_data["label"], [4, 3, 3, 6])  # the file's own data is kept
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize("extra", [[], ["--color", "CR"], ["--color", "label", "--no-vertices", "--dpi", "50"]])
def test_plot(mesh_file, tmp_path, extra):
    path, _ = mesh_file
    png = tmp_path / "m.png"
    assert main(["plot", str(path), "-o", str(png), *extra]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert files(tmp_path) == ["m.png", "m.vtu"]


def bad_inputs(tmp_path):
    (tmp_path / "garbage.vtu").write_text("not xml")
    meshio.Mesh(np.eye(4, 3), [("tetra", np.array([[0, 1, 2, 3]]))]).write(tmp_path / "tet.vtu")
    meshio.Mesh(np.eye(3), [("triangle", np.array([[0, 1, 2]]))]).write(tmp_path / "z.vtk")
    meshio.Mesh(np.eye(3) * [1, 1, 0], [("triangle", np.array([[0, 2, 1]]))]).write(tmp_path / "cw.vtk")
    return BAD_INPUTS


BAD_INPUTS = {
    "missing.vtu": "no such file",
    "garbage.vtu": "not a readable VTU",
    "tet.vtu": "non-polygonal cells",
    "z.vtk": "not a 2D mesh",
    "cw.vtk": "invalid mesh: cell 0 is clockwise",
    "m.stl": "unknown mesh file extension",
}


@pytest.mark.parametrize("command", ["quality", "plot"])
@pytest.mark.parametrize("name", list(BAD_INPUTS))
def test_bad_input_one_line_exit_2_no_output(tmp_path, capsys, command, name):
    message = bad_inputs(tmp_path)[name]
    before = files(tmp_path)
    argv = [command, str(tmp_path / name)]
    argv += ["-o", str(tmp_path / "out.png")] if command == "plot" else ["--plot", str(tmp_path / "out.png")]
    assert main(argv) == 2, name
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"polyrefine {command}: error: ") and message in err[0], err
    assert "Traceback" not in err[0]
    assert files(tmp_path) == before  # no output file, no temporary left behind


@pytest.mark.parametrize(
    "argv, message",
    [
        (["plot", "{m}", "-o", "{d}/x.notanimage"], "unsupported image extension"),
        (["plot", "{m}", "-o", "{d}/nofolder/x.png"], "does not exist"),
        (["plot", "{m}", "-o", "{d}/x.png", "--color", "nope"], "unknown cell field 'nope'"),
        (["plot", "{m}", "-o", "{d}/x.png", "--cmap", "nope"], "unknown colour map"),
        (["quality", "{m}", "--plot", "{d}/x.txt"], "unsupported image extension"),
        (["quality", "{m}", "-o", "{d}/x.stl"], "unsupported mesh extension"),
        (["quality", "{m}", "-o", "{d}/x.off"], "OFF files cannot store"),
        (["plot", "{m}", "-o", "{d}/x.png", "--dpi", "0"], "--dpi must be positive"),
    ],
)
def test_bad_options(mesh_file, tmp_path, capsys, argv, message):
    path, _ = mesh_file
    argv = [a.format(m=path, d=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert files(tmp_path) == ["m.vtu"]


def test_help_and_missing_arguments(capsys):
    for cmd in ("quality", "plot"):
        assert main([cmd, "--help"]) == 0
        assert cmd in capsys.readouterr().out
    assert main(["plot", "x.vtu"]) == 2  # -o is required: argparse's usage error, on one line
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("polyrefine plot: error: ") and "required" in err[0], err


def test_format_table():
    table = format_table({"CR": {"min": 0.25, "mean": 0.5, "median": 0.5, "max": 0.75}}, title="t")
    assert table.splitlines() == [
        "t",
        f"{'metric':<32}{'min':>10}{'mean':>10}{'median':>10}{'max':>10}",
        f"{'CR  Circle Ratio':<32}{0.25:>10.4f}{0.5:>10.4f}{0.5:>10.4f}{0.75:>10.4f}",
    ]


def test_common_helpers(tmp_path, capsys):
    from polyrefine.cli import _common

    assert list(_common.progress(range(5), enabled=False)) == [0, 1, 2, 3, 4]
    assert list(_common.progress(iter(range(3)), total=3, description="x", enabled=True)) == [0, 1, 2]
    assert capsys.readouterr().out == ""  # the bar goes to stderr
    with pytest.raises(ValueError, match="unsupported image extension '.gif'"):
        _common.check_output(tmp_path / "a.gif", {".png"}, "image")
    assert ".png" in _common.agg_formats() and ".pdf" in _common.agg_formats()
    with pytest.raises(RuntimeError):
        with _common.atomic_output(tmp_path / "a.txt") as tmp:
            tmp.write_text("partial")
            raise RuntimeError
    assert files(tmp_path) == []
