"""Fault injection: signals, kills, concurrent runs, hostile model files, transformed meshes.

The process tests run the real command line in a subprocess of its own
session (process group), kill it at a chosen moment and check what is left:
the old output intact, no temporary file or folder after the next run, and
no process of the group alive (workers die with their parent). Linux only
(/proc, prctl).
"""

import glob
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import polyrefine as pr
from polyrefine import classify, io, meshes, reproduce
from polyrefine.cli import main
from polyrefine.errors import ModelError

SRC = str(Path(__file__).resolve().parents[1] / "src")
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs Linux (/proc, prctl)")


def env():
    e = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""), MPLBACKEND="Agg")
    e.pop("POLYREFINE_THREADS", None)
    return e


def start(argv, cwd, code=None):
    """The CLI (or a Python snippet) in a new session: its pid is its process group id."""
    cmd = [sys.executable, "-c", code] if code else [sys.executable, "-m", "polyrefine.cli", *argv]
    # SIGINT at its default disposition in the child, as in a terminal: a test run started in the background
    # of a shell without job control inherits it ignored, and Python then never installs its Ctrl-C handler
    return subprocess.Popen(
        cmd,
        cwd=cwd,
        env=env(),
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def group(pgid):
    """Live (non-zombie) processes of a process group, from /proc."""
    pids = []
    for stat in glob.glob("/proc/[0-9]*/stat"):
        try:
            text = Path(stat).read_text()
        except OSError:
            continue
        fields = text[text.rindex(")") + 2 :].split()
        if int(fields[2]) == pgid and fields[0] != "Z":
            pids.append(int(stat.split("/")[2]))
    return pids


def wait_for(cond, timeout, what):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def no_orphans(pgid, timeout=10):
    wait_for(lambda: not group(pgid), timeout, f"the processes of group {pgid} to exit (left: {group(pgid)})")


def leftovers(folder, name):
    """polyrefine's temporary names for ``name`` in ``folder``."""
    return sorted(p.name for p in Path(folder).iterdir() if p.name.startswith(f".{name}."))


@pytest.fixture
def old_report(tmp_path):
    """A previous report folder (written through the real protocol, so it carries the marker)."""
    out = tmp_path / "rep"
    reproduce.publish(out, lambda tmp: (tmp / "report.md").write_text("the old report\n"))
    return out


def started_with_workers(p, folder, name, n=2):
    wait_for(
        lambda: p.poll() is not None or (len(group(p.pid)) >= n + 1 and leftovers(folder, name)),
        90,
        "the run to start its workers",
    )
    assert p.poll() is None, p.communicate()


# ------------------------------------------------------------------ reproduce: SIGTERM, SIGKILL
@pytest.mark.parametrize(
    "sig, to_group",
    [(signal.SIGTERM, False), (signal.SIGTERM, True), (signal.SIGINT, True)],
    ids=["TERM-parent", "TERM-group", "INT-group"],
)
def test_sigterm_during_reproduce_keeps_the_old_report(tmp_path, old_report, sig, to_group):
    # SIGINT to the group is Ctrl-C in a terminal; SIGTERM to the group is what timeout(1) and service managers send
    p = start(["reproduce", "--out", str(old_report), "--quick", "--no-progress", "-j", "2"], tmp_path)
    started_with_workers(p, tmp_path, "rep")
    (os.killpg if to_group else os.kill)(p.pid, sig)
    out, err = p.communicate(timeout=60)
    code, message = (143, "polyrefine: terminated") if sig == signal.SIGTERM else (130, "polyrefine: interrupted")
    assert p.returncode == code, err
    assert err.strip().splitlines() == [message], err
    no_orphans(p.pid)
    assert (old_report / "report.md").read_text() == "the old report\n"
    assert leftovers(tmp_path, "rep") == []


def test_sigkill_during_reproduce_leaves_no_orphan_and_the_next_run_sweeps(tmp_path, old_report):
    p = start(["reproduce", "--out", str(old_report), "--quick", "--no-progress", "-j", "2"], tmp_path)
    started_with_workers(p, tmp_path, "rep")
    stale = leftovers(tmp_path, "rep")
    os.kill(p.pid, signal.SIGKILL)  # the parent only: its workers must notice
    p.communicate(timeout=30)
    no_orphans(p.pid)
    assert (old_report / "report.md").read_text() == "the old report\n"
    assert stale and leftovers(tmp_path, "rep") == stale  # the killed run could not clean up...
    # ... the next run sweeps it at its start (here stopped by SIGTERM once it is under way)
    q = start(["reproduce", "--out", str(old_report), "--quick", "--no-progress", "-j", "2"], tmp_path)
    started_with_workers(q, tmp_path, "rep")
    assert not set(stale) & set(leftovers(tmp_path, "rep"))
    q.send_signal(signal.SIGTERM)
    assert q.wait(60) == 143
    no_orphans(q.pid)
    assert leftovers(tmp_path, "rep") == []
    assert (old_report / "report.md").read_text() == "the old report\n"


# ------------------------------------------------------------------ refine: SIGTERM, SIGKILL in the write
@pytest.fixture
def refine_input(tmp_path):
    src = io.write(tmp_path / "t.vtu", meshes.generate("triangles", n=24))
    old = io.write(tmp_path / "r.vtu", meshes.generate("triangles", n=1))
    return src, old, old.read_bytes()


def test_sigterm_during_refine_keeps_the_old_output(tmp_path, refine_input):
    src, old, before = refine_input
    p = start(["refine", str(src), "-o", str(old), "--strategy", "cnn-rp", "--steps", "4"], tmp_path)
    time.sleep(2.0)  # imported, reading or refining
    assert p.poll() is None, p.communicate()
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 143, err
    no_orphans(p.pid)
    assert old.read_bytes() == before
    assert leftovers(tmp_path, "r") == []


KILLED_WRITE = """
import os, signal, sys
import polyrefine.io as io
real = io._write_meshio
def killed(tmp, *args):
    real(tmp, *args)
    with open(tmp, "r+b") as fh:
        fh.truncate(100)  # half-written
    os.kill(os.getpid(), signal.SIGKILL)
io._write_meshio = killed
from polyrefine.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_sigkill_inside_an_atomic_write_is_swept_by_the_next_write(tmp_path, refine_input):
    src, old, before = refine_input
    p = subprocess.run(
        [sys.executable, "-c", KILLED_WRITE, "refine", str(src), "-o", str(old), "--strategy", "mp"],
        cwd=tmp_path,
        env=env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == -signal.SIGKILL
    assert old.read_bytes() == before  # the old output intact
    assert len(leftovers(tmp_path, "r")) == 1  # the killed write's temporary file...
    assert main(["refine", str(src), "-o", str(old), "--strategy", "mp"]) == 0
    assert leftovers(tmp_path, "r") == []  # ... is removed by the next write of that path
    assert io.read(old).n_cells > io.read(src).n_cells


# ------------------------------------------------------------------ concurrent runs into one folder
PUBLISHER = """
import sys, time
from pathlib import Path
from polyrefine import reproduce
out, tag, n = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
def build(tmp):
    for i in range(20):
        (tmp / f"part{i}.txt").write_text(tag)
    (tmp / "report.md").write_text(tag)
for k in range(n):
    reproduce.publish(out, build)
"""

WATCHER = """
import sys, os
from pathlib import Path
out, stop = Path(sys.argv[1]), Path(sys.argv[2])
bad = seen = 0
while not stop.exists():
    try:
        fd = os.open(out, os.O_RDONLY)  # one folder, whatever is renamed meanwhile
    except FileNotFoundError:
        bad += 1  # no report folder at this instant
        continue
    try:
        names = os.listdir(fd)
        tags = set()
        for n in names:
            if n != ".polyrefine-reproduce":
                f = os.open(n, os.O_RDONLY, dir_fd=fd)
                tags.add(os.read(f, 100))
                os.close(f)
        try:
            still = os.stat(out).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            still = False
            bad += 1
        if still:  # the folder read is still the report folder (not a replaced one being removed)
            seen += 1
            if len(names) != 22 or len(tags) != 1:
                bad += 1  # a report folder that was not complete
    except FileNotFoundError:
        pass  # this folder was replaced and removed while it was read: a later instant is checked next
    finally:
        os.close(fd)
print(bad, seen)
"""


def test_concurrent_replacements_always_leave_a_complete_folder(tmp_path):
    out = tmp_path / "rep"
    reproduce.publish(
        out,
        lambda tmp: [(tmp / f"part{i}.txt").write_text("0") for i in range(20)] and (tmp / "report.md").write_text("0"),
    )
    stop = tmp_path / "stop"
    watcher = start(
        [], tmp_path, WATCHER.replace("sys.argv[1]", repr(str(out))).replace("sys.argv[2]", repr(str(stop)))
    )
    code = PUBLISHER.replace("sys.argv[1]", repr(str(out))).replace("int(sys.argv[3])", "25")
    writers = [start([], tmp_path, code.replace("sys.argv[2]", repr(tag))) for tag in ("a", "b", "c")]
    for w in writers:
        _, err = w.communicate(timeout=120)
        assert w.returncode == 0, err
    stop.write_text("")
    wout, werr = watcher.communicate(timeout=30)
    bad, seen = map(int, wout.split())
    assert seen > 0 and bad == 0, (bad, seen, werr)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep", "stop"]
    assert (out / "report.md").read_text() in {"a", "b", "c"}


TINY = """
import sys
import polyrefine.reproduce as r
from polyrefine.reproduce.study import Config
# the quick run, smaller still (one step everywhere): every section, figure and file of the real one
r.QUICK = Config(mode="quick", table_steps=1, uniform_steps=1, adaptive_steps=1, adaptive_meshes="coarse")
from polyrefine.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_two_concurrent_reproduce_runs_into_one_folder_both_succeed(tmp_path, old_report):
    argv = ["reproduce", "--out", str(old_report), "--quick", "--no-progress", "-j", "1"]
    runs = [
        subprocess.Popen(
            [sys.executable, "-c", TINY, *argv],
            cwd=tmp_path,
            env=env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    for r in runs:
        _, err = r.communicate(timeout=300)
        assert r.returncode == 0, err
    res = json.loads((old_report / "results.json").read_text())
    for rel in list(res["figures"].values()) + list(res["mesh_files"].values()):
        assert (old_report / rel).is_file(), rel
    assert (old_report / "report.md").read_text().startswith("#")
    assert io.is_marked(old_report, "reproduce")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


# ------------------------------------------------------------------ tampered and malformed model files
def model_folder(tmp_path, meta_changes=None, onnx_bytes=None, raw_json=None):
    folder = tmp_path / "model"
    folder.mkdir()
    onnx = folder / "m.onnx"
    if onnx_bytes is None:
        shutil.copy(classify.MODELS_DIR / "cnn4.onnx", onnx)
    else:
        onnx.write_bytes(onnx_bytes)
    meta = json.loads((classify.MODELS_DIR / "cnn4.json").read_text())
    meta.update(onnx_file="m.onnx", sha256=pr.classify.trust.sha256_file(onnx))
    meta.update(meta_changes or {})
    (folder / "m.json").write_text(raw_json if raw_json is not None else json.dumps(meta))
    return folder


GOOD = (classify.MODELS_DIR / "cnn4.onnx").read_bytes()
HOSTILE = {
    "truncated onnx": dict(onnx_bytes=GOOD[: len(GOOD) // 2]),
    "empty onnx": dict(onnx_bytes=b""),
    "random onnx": dict(onnx_bytes=np.random.default_rng(0).bytes(5000)),
    "flipped byte, old hash": dict(
        meta_changes={"sha256": pr.classify.trust.sha256_file(classify.MODELS_DIR / "cnn4.onnx")},
        onnx_bytes=GOOD[:-10] + bytes([GOOD[-10] ^ 0xFF]) + GOOD[-9:],
    ),
    "not json": dict(raw_json="{labels: [3, 4"),
    "json list": dict(raw_json="[3, 4, 5, 6]"),
    "binary json": dict(raw_json="\x00\xff\xfe"),
    "no image_size": dict(raw_json=json.dumps({"onnx_file": "m.onnx", "sha256": "0", "labels": [3, 4]})),
    "absolute onnx_file": dict(meta_changes={"onnx_file": "/etc/passwd"}),
    "traversal": dict(meta_changes={"onnx_file": "../model/../../m.onnx"}),
    "onnx_file a number": dict(meta_changes={"onnx_file": 7}),
    "image_size string": dict(meta_changes={"image_size": "64"}),
    "image_size 0": dict(meta_changes={"image_size": 0}),
    "image_size mismatch": dict(meta_changes={"image_size": 48}),
    "labels unsorted": dict(meta_changes={"labels": [6, 5, 4, 3]}),
    "labels too few for the outputs": dict(meta_changes={"labels": [3, 4, 5]}),
    "labels bools": dict(meta_changes={"labels": [True, 4, 5, 6]}),
    "labels huge": dict(meta_changes={"labels": [3, 4, 5, 1e20]}),
    "other format": dict(meta_changes={"format": "pickle/1"}),
}


@pytest.mark.parametrize("case", list(HOSTILE))
def test_hostile_model_files_are_one_line_model_errors(tmp_path, capsys, case):
    folder = model_folder(tmp_path, **HOSTILE[case])
    with pytest.raises(ModelError) as info:
        classify.load(folder)
    assert "m.json" in str(info.value) or "m.onnx" in str(info.value) or "/etc/passwd" in str(info.value)
    mesh = io.write(tmp_path / "x.vtu", meshes.generate("triangles", n=1))
    out = tmp_path / "r.vtu"
    assert main(["refine", str(mesh), "-o", str(out), "--model", str(folder)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert not out.exists()


# ------------------------------------------------------------------ transformed meshes (hypothesis)
BASE = {
    "triangles": meshes.generate("triangles", n=2),
    "voronoi": meshes.generate("voronoi", n=8, rng=3),
    "nonconvex": meshes.generate("nonconvex", n=2),
}
EPS = np.finfo(float).eps


def _local_area(poly, ref):
    q = poly - ref  # shoelace relative to a nearby point: no rounding from coordinates far from the origin
    return 0.5 * float(np.sum(q[:, 0] * np.roll(q[:, 1], -1) - np.roll(q[:, 0], -1) * q[:, 1]))


def tiling_errors(old, new):
    """Per parent: |sum of the children's areas - the parent's area| and the tolerance it must meet.

    Tolerance (proposed statement of the README's "area conservation", relative to the coordinates'
    magnitude): 1e-12 of the parent's area, plus 4 eps X P, where X is the parent's largest absolute
    coordinate and P its perimeter; the second term is what points placed on an edge to floating-point
    precision (an offset of about eps X across an edge) can change. Measured: at most 0.21 eps X P
    (120 random scale/shift/rotation cases, every strategy).
    """
    polys = old.polygons()
    refs = np.array([p[0] for p in polys])
    parent_area = np.array([_local_area(p, p[0]) for p in polys])
    kids = np.array([_local_area(p, refs[k]) for p, k in zip(new.polygons(), new.parent)])
    err = np.abs(np.bincount(new.parent, weights=kids, minlength=old.n_cells) - parent_area)
    X = np.array([np.abs(p).max() for p in polys])
    P = np.array([np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1).sum() for p in polys])
    return err, 1e-12 * np.abs(parent_area) + 4 * EPS * X * P


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.sampled_from(sorted(BASE)),
    strategy=st.sampled_from(["mp", "cnn-mp", "cnn-rp"]),
    log_scale=st.floats(-6, 6),
    angle=st.floats(0, 2 * np.pi),
    shift=st.floats(-1e7, 1e7),
    steps=st.integers(1, 2),
)
@example(kind="triangles", strategy="mp", log_scale=0.0, angle=0.9, shift=1e7, steps=1)  # the case
@example(kind="triangles", strategy="cnn-rp", log_scale=0.0, angle=0.9, shift=483.0, steps=2)
def test_scaled_shifted_rotated_meshes_refine_valid_and_conserve_area(kind, strategy, log_scale, angle, shift, steps):
    m = BASE[kind]
    c, s = np.cos(angle), np.sin(angle)
    pts = (m.points @ np.array([[c, s], [-s, c]]) + shift) * 10.0**log_scale
    mesh = pr.PolyMesh(pts, (m.connectivity, m.offsets))
    for _ in range(steps):
        new = pr.refine(mesh, strategy, classifier="corner")
        new.is_valid(raise_=True)
        err, tol = tiling_errors(mesh, new)
        assert np.all(err <= tol), f"area error {(err / tol).max():.3g} x the tolerance"
        mesh = new
