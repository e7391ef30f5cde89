"""CLI: ``polyrefine adapt``: the output folder (VTU per step, history JSON/CSV, plot), atomicity, bad input."""

import csv
import json

import numpy as np
import pytest

import polyrefine as pr
from polyrefine import io
from polyrefine.cli import main


def files(folder):
    return sorted(p.name for p in folder.iterdir())


def test_adapt_lshape_writes_every_output(tmp_path, capsys):
    out = tmp_path / "run"
    assert (
        main(
            [
                "adapt",
                "lshape",
                "--problem",
                "lshape",
                "--method",
                "vem",
                "--strategy",
                "mp",
                "--estimator",
                "residual",
                "--marking",
                "bulk",
                "--theta",
                "0.5",
                "--steps",
                "3",
                "-o",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    assert files(out) == [
        ".polyrefine-adapt",
        "convergence.png",
        "history.csv",
        "history.json",
        "step_0.vtu",
        "step_1.vtu",
        "step_2.vtu",
        "step_3.vtu",
    ]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folder left
    doc = json.loads((out / "history.json").read_text())
    steps = doc["steps"]
    assert len(steps) == 4 and doc["settings"]["marking"] == "bulk" and doc["settings"]["norm"] == "h1"
    assert np.all(np.diff([s["ndofs"] for s in steps]) > 0)
    for s in steps:
        assert s["effectivity"] == pytest.approx(s["estimator"] / s["error"])
        assert s["time_solve"] > 0 and s["time_estimate"] > 0
    rows = list(csv.DictReader(open(out / "history.csv")))
    assert [int(r["ndofs"]) for r in rows] == [s["ndofs"] for s in steps]
    assert float(rows[-1]["estimator"]) == pytest.approx(steps[-1]["estimator"])
    m = io.read(out / "step_3.vtu")
    assert m.n_cells == steps[-1]["n_cells"]
    eta = np.asarray(m.cell_data["estimator"], float).ravel()
    err = np.asarray(m.cell_data["error"], float).ravel()
    assert np.sqrt(np.sum(eta**2)) == pytest.approx(steps[-1]["estimator"], rel=1e-9)
    assert np.sqrt(np.sum(err**2)) == pytest.approx(steps[-1]["error"], rel=1e-9)
    assert (out / "convergence.png").read_bytes()[:4] == b"\x89PNG"
    line = capsys.readouterr().out
    assert "effectivity" in line and "wrote" in line


def test_adapt_from_a_mesh_file_with_dg_and_replaces_a_previous_output(tmp_path):
    mesh_path = io.write(tmp_path / "m.vtu", pr.meshes.voronoi(20, rng=1))
    out = tmp_path / "run"
    args = [
        "adapt",
        str(mesh_path),
        "--problem",
        "sine",
        "--method",
        "dg",
        "--strategy",
        "mp",
        "--marking",
        "max",
        "-o",
        str(out),
    ]
    assert main(args + ["--steps", "1"]) == 0
    first = json.loads((out / "history.json").read_text())
    assert main(args + ["--steps", "2"]) == 0  # a previous output is replaced
    again = json.loads((out / "history.json").read_text())
    assert len(first["steps"]) == 2 and len(again["steps"]) == 3
    assert "step_2.vtu" in files(out)


def test_adapt_exact_fraction_marking(tmp_path):
    out = tmp_path / "run"
    assert (
        main(
            [
                "adapt",
                "square",
                "--problem",
                "boundary_layer",
                "--estimator",
                "exact",
                "--marking",
                "fraction",
                "--fraction",
                "0.3",
                "--strategy",
                "mp",
                "--steps",
                "1",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    doc = json.loads((out / "history.json").read_text())
    assert doc["steps"][0]["estimator"] is None and doc["steps"][0]["error"] > 0
    m = io.read(out / "step_0.vtu")
    assert "error" in m.cell_data and "estimator" not in m.cell_data


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--theta", "0"], "--theta"),
        (["--fraction", "2"], "--fraction"),
        (["--steps", "-1"], "--steps"),
        (["--max-ndofs", "0"], "--max-ndofs"),
        (["--problem", "nope"], "unknown problem"),
        (["--strategy", "nope"], "strategy"),
        (["--method", "vem", "--problem", "advection"], "advection"),
        (["--method", "dg", "--problem", "stokes"], "Stokes"),
    ],
)
def test_adapt_bad_input_is_one_line(tmp_path, capsys, extra, match):
    out = tmp_path / "run"
    assert main(["adapt", "lshape", "--strategy", "mp", "--steps", "1", "-o", str(out)] + extra) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err and err.startswith("polyrefine adapt: error:")
    assert not out.exists() and not list(tmp_path.iterdir())  # nothing written, no temporary folder


def test_adapt_refuses_a_foreign_folder_and_a_missing_mesh(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["adapt", "lshape", "--strategy", "mp", "--steps", "1", "-o", str(out)]) == 2
    assert "refusing" in capsys.readouterr().err and (out / "keep.txt").read_text() == "mine"
    assert main(["adapt", str(tmp_path / "none.vtu"), "-o", str(tmp_path / "x")]) == 2
    assert "no such mesh file" in capsys.readouterr().err


def test_a_mesh_of_a_domain_with_a_hole_goes_through_refine_and_solve(tmp_path):
    """The CLI reads meshes of domains with holes (docs/design.md#domains): mesh -> refine -> solve."""
    m, r, u = (str(tmp_path / f) for f in ("h.vtu", "r.vtu", "u.vtu"))
    assert main(["mesh", "voronoi", "-n", "120", "--domain", "square-with-hole", "-o", m]) == 0
    assert main(["refine", m, "-o", r, "--strategy", "mp"]) == 0
    assert main(["solve", r, "--method", "vem", "--problem", "sine", "-o", u]) == 0
    from polyrefine import io

    sol_mesh = io.read(u, allow_holes=True)
    assert sol_mesh.n_cells > 120
