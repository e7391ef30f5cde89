"""Reliability: regression tests, in-process and fast. Fault injection with processes: test_faults.py.

Each test names the item of the reliability list it covers. "work started" sentinels
replace the expensive step (study, refinement, solve) so that a test of
"checked before the work starts" fails at once, instead of after the work,
where that check is missing.
"""

import errno
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

import polyrefine as pr
from polyrefine import classify, io, meshes, problems, reproduce
from polyrefine.classify import trust
from polyrefine.classify.base import MAX_LABEL, check_cell_labels, check_labels
from polyrefine.cli import main
from polyrefine.errors import InputError, ModelError


class WorkStarted(Exception):
    """Raised by a patched expensive step: the command did not check its arguments first."""


def _started(*args, **kwargs):
    raise WorkStarted()


def one_line_error(capsys, *needles):
    """The command printed exactly one error line on stderr, containing every needle; returns it."""
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def dead_pid():
    """The id of a process that has exited (and been reaped)."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


@pytest.fixture
def fields_file(tmp_path):
    """A Voronoi mesh with a cell field 'foo' and a point field 'pt'."""
    m = meshes.generate("voronoi", n=12, rng=1)
    m = m.with_data(
        cell_data={"foo": np.arange(m.n_cells, dtype=float)}, point_data={"pt": np.arange(m.n_points, dtype=float)}
    )
    return io.write(tmp_path / "x.vtu", m), m


# ------------------------------------------------------------------ item 1: never delete a user's folder
def test_item1_reproduce_refuses_a_folder_it_did_not_write(tmp_path, capsys, monkeypatch):
    # the reproduction: report.md and results.json are not enough to be a report folder
    proj = tmp_path / "proj"
    (proj / "data").mkdir(parents=True)
    (proj / "report.md").write_text("notes")
    (proj / "results.json").write_text("{}")
    (proj / "thesis.tex").write_text("draft")
    (proj / "data" / "measurements.csv").write_text("1,2,3")
    monkeypatch.setattr(reproduce, "compute", _started)
    assert main(["reproduce", "--out", str(proj), "--quick", "--no-progress"]) == 2
    one_line_error(capsys, str(proj), "refusing", reproduce.MARKER)
    assert sorted(p.name for p in proj.rglob("*")) == [
        "data",
        "measurements.csv",
        "report.md",
        "results.json",
        "thesis.tex",
    ]
    assert (proj / "thesis.tex").read_text() == "draft"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["proj"]  # no temporary folder either


def test_item1_only_a_marked_or_empty_folder_is_replaced(tmp_path):
    out = tmp_path / "r"
    out.mkdir()  # an empty folder may be replaced: nothing is lost

    def build(text):
        def b(tmp):
            (tmp / "report.md").write_text(text)
            return text

        return b

    assert reproduce.publish(out, build("one")) == "one"
    assert (out / reproduce.MARKER).read_text().splitlines()[0] == reproduce.SIGNATURE
    assert reproduce.publish(out, build("two")) == "two"  # a marked folder is replaced
    assert sorted(p.name for p in out.iterdir()) == [reproduce.MARKER, "report.md"]
    assert (out / "report.md").read_text() == "two"
    # a marker without the signature is not a marker
    (out / reproduce.MARKER).write_text("something else\n")
    with pytest.raises(InputError, match="refusing"):
        reproduce.publish(out, build("three"))
    assert (out / "report.md").read_text() == "two"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_item1_a_failed_build_keeps_the_old_report(tmp_path):
    out = tmp_path / "r"
    reproduce.publish(out, lambda tmp: (tmp / "report.md").write_text("old"))

    def boom(tmp):
        (tmp / "report.md").write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        reproduce.publish(out, boom)
    assert (out / "report.md").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


# ------------------------------------------------------------------ item 2 (solver engineer): regression test
def test_item2_dg_source_of_the_wrong_shape_is_rejected():
    mesh = meshes.generate("triangles", n=2)
    with pytest.raises(InputError, match=r"f\(x, y\) must return"):
        pr.dg.solve_poisson(mesh, lambda x, y: np.array([1.0, 2.0, 3.0]))
    with pytest.raises(InputError, match=r"f\(x, y\) must return"):
        pr.vem.solve_poisson(mesh, lambda x, y: np.array([1.0, 2.0, 3.0]))


# ------------------------------------------------------------------ item 3: outputs keep the input's fields
@pytest.mark.parametrize("argv", [["classify", "--model", "corner"], ["quality"], ["solve", "--method", "dg"]])
def test_item3_writing_over_the_input_keeps_its_fields(fields_file, argv):
    # fixed on main by the PolyMesh redesign (io.write writes the mesh's own fields); kept as a regression test
    path, m = fields_file
    assert main([argv[0], str(path), *argv[1:], "-o", str(path)]) == 0
    got = io.read(path)
    np.testing.assert_array_equal(got.cell_data["foo"], m.cell_data["foo"])
    np.testing.assert_array_equal(got.point_data["pt"], m.point_data["pt"])


def test_item3_refine_carries_cell_fields_and_says_it_drops_point_fields(fields_file, tmp_path, capsys):
    path, m = fields_file
    out = tmp_path / "r.vtu"
    assert main(["refine", str(path), "-o", str(out), "--strategy", "mp"]) == 0
    assert "point data not carried" in capsys.readouterr().out
    got = io.read(out)
    np.testing.assert_array_equal(got.cell_data["foo"], m.cell_data["foo"][got.cell_data["parent"]])
    # over its own input, the point field would be lost: refused, the file unchanged
    before = path.read_bytes()
    assert main(["refine", str(path), "-o", str(path), "--strategy", "mp"]) == 2
    one_line_error(capsys, "point data (pt)", "another file")
    assert path.read_bytes() == before


# ------------------------------------------------------------------ item 5: trust only the shipped models
@pytest.fixture
def shipped_copy(tmp_path, monkeypatch):
    """The shipped models folder copied, and made *the* shipped folder (as an edit of the installed files)."""
    folder = tmp_path / "models"
    shutil.copytree(classify.MODELS_DIR, folder)
    monkeypatch.setattr(classify, "MODELS_DIR", folder)
    monkeypatch.setattr(trust, "MODELS_DIR", folder.resolve(), raising=False)
    return folder


def _edit_json(path, **changes):
    meta = json.loads(path.read_text())
    meta.update(changes)
    path.write_text(json.dumps(meta))


def test_item5_the_pinned_hashes_are_those_of_the_shipped_files():
    assert set(trust.PINNED) == {p.stem for p in classify.MODELS_DIR.glob("*.json")}
    for name, (sha, labels, size) in trust.PINNED.items():
        assert trust.sha256_file(classify.MODELS_DIR / f"{name}.onnx") == sha
        clf = classify.load(name)
        assert clf.trusted and clf.labels == labels and clf.image_size == size


def test_item5_edited_weights_with_an_updated_hash_are_refused(shipped_copy):
    onnx = shipped_copy / "cnn4.onnx"
    data = bytearray(onnx.read_bytes())
    data[-10] ^= 0xFF
    onnx.write_bytes(bytes(data))
    _edit_json(shipped_copy / "cnn4.json", sha256=trust.sha256_file(onnx))
    with pytest.raises(ModelError, match="pinned"):
        classify.load("cnn4")


def test_item5_edited_labels_of_a_shipped_model_are_refused(shipped_copy):
    _edit_json(shipped_copy / "cnn4.json", labels=[3, 4, 5, 7])
    with pytest.raises(ModelError, match="pinned"):
        classify.load("cnn4")


def user_model(tmp_path, name="m", **changes):
    folder = tmp_path / name
    folder.mkdir()
    shutil.copy(classify.MODELS_DIR / "cnn4.onnx", folder / f"{name}.onnx")
    meta = json.loads((classify.MODELS_DIR / "cnn4.json").read_text())
    meta.update(onnx_file=f"{name}.onnx", **changes)
    (folder / f"{name}.json").write_text(json.dumps(meta))
    return folder


def test_item5_a_user_model_loads_untrusted(tmp_path):
    clf = classify.load(user_model(tmp_path))
    assert clf.trusted is False and clf.labels == (3, 4, 5, 6)


def test_item5_onnx_file_outside_the_model_folder_is_refused(tmp_path):
    other = user_model(tmp_path, "other")
    folder = user_model(tmp_path)
    _edit_json(folder / "m.json", onnx_file="../other/other.onnx")
    with pytest.raises(ModelError, match="outside the model's folder"):
        classify.load(folder)
    # a symbolic link leading out is the same
    (folder / "m.onnx").unlink()
    (folder / "m.onnx").symlink_to(other / "other.onnx")
    _edit_json(folder / "m.json", onnx_file="m.onnx")
    with pytest.raises(ModelError, match="outside the model's folder"):
        classify.load(folder)


@pytest.mark.parametrize("labels", [[6, 5, 4, 3], [3, 4, 4, 5], [3, 4, 5.5, 6], ["3", "4", "5", "6"], [2, 3, 4, 5]])
def test_item5_labels_must_be_strictly_increasing_integers(tmp_path, labels):
    with pytest.raises(ModelError, match="labels"):
        classify.load(user_model(tmp_path, labels=labels))


def test_item5_check_labels_never_re_sorts():
    assert check_labels((3, 4, 6)) == (3, 4, 6)
    with pytest.raises(InputError, match="strictly increasing"):
        check_labels((6, 5, 4, 3))


def test_item9_garbage_onnx_with_a_matching_hash_is_a_model_error(tmp_path, capsys):
    folder = user_model(tmp_path)
    (folder / "m.onnx").write_bytes(b"\x08\x07 this is not an ONNX model" * 10)
    _edit_json(folder / "m.json", sha256=trust.sha256_file(folder / "m.onnx"))
    with pytest.raises(ModelError, match="not a loadable ONNX model") as info:
        classify.load(folder)
    assert "m.onnx" in str(info.value)
    mesh = io.write(tmp_path / "x.vtu", meshes.generate("triangles", n=2))
    assert main(["classify", str(mesh), "--model", str(folder)]) == 2
    one_line_error(capsys, "m.onnx", "not a loadable ONNX model")


def test_item9_image_size_differing_from_the_onnx_input_is_a_model_error(tmp_path, capsys):
    folder = user_model(tmp_path, image_size=32)
    with pytest.raises(ModelError, match="image_size 32"):
        classify.load(folder)
    mesh = io.write(tmp_path / "x.vtu", meshes.generate("triangles", n=2))
    assert main(["refine", str(mesh), "-o", str(tmp_path / "r.vtu"), "--model", str(folder)]) == 2
    one_line_error(capsys, "m.onnx", "image_size 32")


def test_item5_the_cli_says_when_a_model_is_not_shipped(tmp_path, capsys):
    mesh = io.write(tmp_path / "x.vtu", meshes.generate("triangles", n=2))
    assert main(["classify", str(mesh), "--model", str(user_model(tmp_path))]) == 0
    assert "not one of polyrefine's shipped models" in capsys.readouterr().err
    assert main(["classify", str(mesh), "--model", "cnn4"]) == 0
    assert "shipped" not in capsys.readouterr().err


# ------------------------------------------------------------------ item 7: temporaries of dead processes are swept
def test_item7_stale_temporary_folders_are_swept_only_polyrefines_own(tmp_path):
    out = tmp_path / "r"
    host = io._host_tag()
    dead = dead_pid()
    stale = tmp_path / f".r.tmp-{dead}@{host}-abc123"
    live = tmp_path / f".r.tmp-{os.getpid()}@{host}-xyz789"  # a live run's: kept
    legacy = tmp_path / ".r.tmp-k2j3h4g5"  # an older version's name (its process unknown): kept
    foreign_host = tmp_path / f".r.tmp-{dead}@00000000-abc"  # another machine's (shared disk): kept
    other = tmp_path / f".s.tmp-{dead}@{host}-abc123"  # another report folder's: kept
    for d in (stale, live, legacy, foreign_host, other):
        d.mkdir()
        (d / "report.md").write_text("x")
    reproduce.publish(out, lambda tmp: (tmp / "report.md").write_text("new"))
    assert not stale.exists()
    assert live.exists() and legacy.exists() and foreign_host.exists() and other.exists()


def test_item7_stale_temporary_files_of_atomic_writes_are_swept(tmp_path):
    mesh = meshes.generate("triangles", n=2)
    dead = dead_pid()
    stale = tmp_path / f".x.{dead}-abcd1234.tmp.vtu"
    live = tmp_path / f".x.{os.getpid()}-abcd1234.tmp.vtu"
    other = tmp_path / f".y.{dead}-abcd1234.tmp.vtu"
    user = tmp_path / ".x.mine.tmp.vtu"
    for f in (stale, live, other, user):
        f.write_text("partial")
    io.write(tmp_path / "x.vtu", mesh)
    assert not stale.exists()
    assert live.exists() and other.exists() and user.exists()
    io.write(tmp_path / "x.vtu", mesh)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, other.name, user.name, "x.vtu"])


# ------------------------------------------------------------------ item 8: replace protocol
def test_item8_a_kill_between_the_renames_is_recovered(tmp_path):
    out = tmp_path / "r"
    reproduce.publish(out, lambda tmp: (tmp / "report.md").write_text("old"))
    # the state a SIGKILL leaves between "old -> backup" and "new -> out" (where no atomic swap exists)
    backup = tmp_path / f".r.old-{dead_pid()}@{io._host_tag()}"
    os.rename(out, backup)
    seen = {}

    def build(tmp):
        seen["before"] = (out / "report.md").read_text()  # recovered before the work starts
        (tmp / "report.md").write_text("new")

    reproduce.publish(out, build)
    assert seen["before"] == "old"
    assert (out / "report.md").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_item8_without_an_atomic_swap_the_fallback_replaces_too(tmp_path, monkeypatch):
    monkeypatch.setattr(io, "_exchange", lambda a, b: False)
    out = tmp_path / "r"
    for text in ("one", "two"):
        reproduce.publish(out, lambda tmp: (tmp / "report.md").write_text(text))
    assert (out / "report.md").read_text() == "two"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


# ------------------------------------------------------------------ item 9: clear errors
def test_item9_plot_dpi_limit(tmp_path, capsys):
    mesh = io.write(tmp_path / "x.vtu", meshes.generate("triangles", n=2))
    assert main(["plot", str(mesh), "-o", str(tmp_path / "x.png"), "--dpi", "100000"]) == 2
    one_line_error(capsys, "x.png", "too large", "pixels")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.vtu"]
    with pytest.raises(InputError, match="positive"):
        pr.plot.savefig(
            pr.plot.plot_mesh(meshes.generate("triangles", n=1)).figure, tmp_path / "y.png", dpi=float("nan")
        )


def test_item9_refine_size_guard_before_the_memory_runs_out(tmp_path, capsys, monkeypatch):
    path = io.write(tmp_path / "v.vtu", meshes.generate("voronoi", n=20, rng=0))
    monkeypatch.setattr(pr.refinement, "refine", _started)
    assert main(["refine", str(path), "-o", str(tmp_path / "r.vtu"), "--steps", "9", "--strategy", "mp"]) == 2
    line = one_line_error(capsys, "9 more step(s) of 20 cells", "--max-cells 2,000,000")
    assert int(line.split("about ")[1].split(" cells")[0].replace(",", "")) > 10**7
    monkeypatch.undo()
    # triangles grow faster than their vertex count: the observed growth stops the run after one step
    tri = io.write(tmp_path / "t.vtu", meshes.generate("triangles", n=4))
    assert (
        main(
            [
                "refine",
                str(tri),
                "-o",
                str(tmp_path / "r.vtu"),
                "--steps",
                "3",
                "--strategy",
                "cnn-rp",
                "--model",
                "corner",
                "--max-cells",
                "1000",
            ]
        )
        == 2
    )
    one_line_error(capsys, "after step 1", "128 cells")
    assert not (tmp_path / "r.vtu").exists()


class BadLabels:
    labels = (3, 4, 5, 6)

    def __init__(self, value):
        self.value = value

    def predict(self, polygons):
        return np.array([self.value] * len(polygons))


@pytest.mark.parametrize("value, shown", [("4", "'4'"), (1e20, "1e+20"), (2, "label 2"), (4.5, "4.5")])
def test_item9_bad_classifier_labels_are_named(tmp_path, capsys, monkeypatch, value, shown):
    with pytest.raises(InputError, match="polygon 0") as info:
        check_cell_labels(BadLabels(value).predict([0, 0]), 2)
    assert shown in str(info.value)
    path = io.write(tmp_path / "x.vtu", meshes.generate("triangles", n=2))
    real = classify.resolve
    # a name gives the bad classifier; refinement's own resolve(object) keeps the CLI's checking wrapper
    monkeypatch.setattr(
        classify, "resolve", lambda m=None: BadLabels(value) if m is None or isinstance(m, str) else real(m)
    )
    assert main(["refine", str(path), "-o", str(tmp_path / "r.vtu")]) == 2
    one_line_error(capsys, shown)
    assert main(["classify", str(path)]) == 2
    one_line_error(capsys, shown)


def test_check_cell_labels_accepts_integer_labels():
    np.testing.assert_array_equal(check_cell_labels([3, 4.0, MAX_LABEL], 3), [3, 4, MAX_LABEL])
    assert check_cell_labels(np.array([5], dtype=np.uint8), 1).dtype == np.int64
    with pytest.raises(InputError, match="shape"):
        check_cell_labels([3, 4], 3)
    with pytest.raises(InputError, match="polygon 1"):
        check_cell_labels(np.array([3, np.nan]), 2)
    with pytest.raises(InputError, match="polygon 0"):
        check_cell_labels(np.array([True]), 1)


def test_item9_singular_solve_is_one_line(tmp_path, capsys, monkeypatch):
    path = io.write(tmp_path / "x.vtu", meshes.generate("triangles", n=2))

    def singular(*args, **kwargs):
        raise RuntimeError("Factor is exactly singular")

    monkeypatch.setattr(pr.solvers, "solve", singular)
    assert main(["solve", str(path), "--method", "dg", "--problem", "stokes"]) == 2
    one_line_error(capsys, "x.vtu", "singular", "disconnected or cracked")


def test_item9_non_finite_advection_field_is_one_line(tmp_path, capsys, monkeypatch):
    path = io.write(tmp_path / "x.vtu", meshes.generate("triangles", n=2))
    adv = problems.get("advection")
    bad = problems.Problem(adv.u, adv.grad, adv.f, adv.g, beta=(float("nan"), 0.0), name="advection")
    real_get = problems.get
    monkeypatch.setattr(problems, "get", lambda name: bad if name == "advection" else real_get(name))
    assert main(["solve", str(path), "--method", "dg", "--problem", "advection"]) == 2
    one_line_error(capsys, "beta", "not finite")


# ------------------------------------------------------------------ item 11: messages and small deviations
def test_item11_write_errors_name_the_target_not_the_temporary(tmp_path, monkeypatch, capsys):
    mesh = meshes.generate("triangles", n=2)

    def full_disk(tmp, *args):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp))

    monkeypatch.setattr(io, "_write_npz", full_disk)
    with pytest.raises(OSError) as info:
        io.write(tmp_path / "x.npz", mesh)
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(tmp_path / "x.npz")
    assert ".tmp" not in str(info.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    src = io.write(tmp_path / "m.vtu", mesh)
    assert main(["refine", str(src), "-o", str(tmp_path / "x.npz"), "--strategy", "mp"]) == 2
    line = one_line_error(capsys, "x.npz", "No space left on device")
    assert ".tmp" not in line


def test_item11_read_only_folder_names_the_target(tmp_path, monkeypatch, capsys):
    import tempfile

    def read_only(*args, dir=None, prefix="", suffix="", **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", os.path.join(dir, prefix + "abcdefgh" + suffix))

    mesh = meshes.generate("triangles", n=2)
    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    with pytest.raises(PermissionError) as info:
        io.write(tmp_path / "x.vtu", mesh)
    assert info.value.filename == str(tmp_path / "x.vtu")
    monkeypatch.setattr(tempfile, "mkdtemp", read_only)
    monkeypatch.setattr(reproduce, "compute", _started)
    assert main(["reproduce", "--out", str(tmp_path / "rep"), "--no-progress"]) == 2
    line = one_line_error(capsys, str(tmp_path / "rep"), "Permission denied")
    assert ".tmp" not in line


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["refine", "{m}", "-o", "{d}/x.xyz"], "unsupported mesh extension '.xyz'"),
        (["refine", "{m}", "-o", "{d}/nodir/x.vtu"], "does not exist"),
        (["solve", "{m}", "-o", "{d}/nodir/x.vtu"], "does not exist"),
        (["solve", "{m}", "-o", "{d}/x.xyz"], "unsupported mesh extension '.xyz'"),
        (["classify", "{m}", "--model", "corner", "-o", "{d}/x.xyz"], "unsupported mesh extension '.xyz'"),
    ],
)
def test_item11_output_paths_are_checked_before_the_work(tmp_path, capsys, monkeypatch, argv, needle):
    m = io.write(tmp_path / "m.vtu", meshes.generate("triangles", n=2))
    monkeypatch.setattr(pr.refinement, "refine", _started)
    monkeypatch.setattr(pr.solvers, "solve", _started)
    monkeypatch.setattr(classify.CornerClassifier, "predict", _started)
    argv = [a.format(m=m, d=tmp_path) for a in argv]
    assert main(argv) == 2
    one_line_error(capsys, needle)


@pytest.mark.parametrize("out", [".", "..", "{d}"])
def test_item11_reproduce_into_the_current_folder_is_refused_at_once(tmp_path, capsys, monkeypatch, out):
    work = tmp_path / "work"
    work.mkdir()
    (work / reproduce.MARKER).write_text(reproduce.SIGNATURE + "\n")  # even a report folder, when it is the cwd
    monkeypatch.chdir(work)
    monkeypatch.setattr(reproduce, "compute", _started)
    assert main(["reproduce", "--out", out.format(d=work), "--quick", "--no-progress"]) == 2
    one_line_error(capsys, "current folder")


def test_item11_report_folder_has_normal_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        out = reproduce.publish(tmp_path / "r", lambda tmp: tmp) and tmp_path / "r"
    finally:
        os.umask(old)
    assert (out.stat().st_mode & 0o777) == 0o755


@pytest.mark.parametrize("ext", ["pdf", "svg"])
def test_item11_vector_plots_are_deterministic(tmp_path, ext):
    import time

    mesh = meshes.generate("voronoi", n=8, rng=2)
    data = []
    for i in range(2):
        fig = pr.plot.plot_mesh(mesh, cell_values="CR").figure
        data.append(pr.plot.savefig(fig, tmp_path / f"{i}.{ext}").read_bytes())
        time.sleep(1.1)  # a creation date would differ
    assert data[0] == data[1]


def test_item11_complex_coordinates_are_refused(tmp_path):
    path = tmp_path / "c.npz"
    np.savez(
        path,
        format=np.array("polyrefine-mesh-1"),
        points=np.array([[0, 0], [1, 0], [0, 1j]]),
        connectivity=np.array([0, 1, 2]),
        offsets=np.array([0, 3]),
    )
    with pytest.raises(InputError, match="complex"):
        io.read(path)


def test_item11_a_fraction_that_marks_no_cell_says_so(tmp_path, capsys, monkeypatch):
    path = io.write(tmp_path / "x.vtu", meshes.generate("triangles", n=2))
    monkeypatch.setattr(pr.refinement, "refine", _started)
    assert main(["refine", str(path), "-o", str(tmp_path / "r.vtu"), "--fraction", "1e-12", "--strategy", "mp"]) == 2
    one_line_error(capsys, "marks no cell", "8 cells")


def test_item11_argparse_errors_are_one_line(capsys):
    # kept here so every item of the reliability list has its test
    assert main(["refine", "--steps", "x"]) == 2
    one_line_error(capsys, "polyrefine refine: error:")


def test_item1_output_folders_of_one_tool_are_not_another_tools(tmp_path):
    # io.publish_folder is the protocol for any command writing a folder (reproduce; `adapt -o DIR` can use it)
    out = tmp_path / "o"
    io.publish_folder(out, lambda tmp: (tmp / "history.json").write_text("{}"), kind="adapt")
    assert io.is_marked(out, "adapt") and not io.is_marked(out, "reproduce")
    with pytest.raises(InputError, match=r"-o .*refusing.*\.polyrefine-study marker"):
        io.publish_folder(out, lambda tmp: None, kind="study")
    with pytest.raises(InputError, match="refusing"):
        reproduce.publish(out, lambda tmp: None)
    assert (out / "history.json").read_text() == "{}"


def test_library_refuses_singular_problems_by_name():
    """Item 9 at the library level: Stokes on a disconnected mesh and advection with a NaN field."""
    two = pr.PolyMesh([[0, 0], [1, 0], [1, 1], [0, 1], [2, 0], [3, 0], [3, 1], [2, 1]], [[0, 1, 2, 3], [4, 5, 6, 7]])
    st = pr.problems.get("stokes")
    with pytest.raises(pr.InputError, match="2 disconnected parts"):
        pr.dg.solve_stokes(two, st.f, st.g, degree=2)
    m = pr.meshes.voronoi(30, rng=1)
    with pytest.raises(pr.InputError, match="beta is not finite"):
        pr.dg.solve_advection_diffusion(m, lambda x, y: np.ones_like(x), (np.nan, 0.0))
    # a genuinely singular matrix reaching the direct solver is named, not a SuperLU RuntimeError
    import scipy.sparse as sp

    with pytest.raises(pr.InputError, match="singular"):
        pr.linalg.direct_solve(sp.csc_matrix(np.array([[1.0, 1.0], [1.0, 1.0]])), np.ones(2))
