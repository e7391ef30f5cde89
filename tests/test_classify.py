import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from polyrefine import classify, meshes, raster, refine, shapes
from polyrefine.classify import Classifier, CNNClassifier, CornerClassifier, ProcrustesClassifier
from polyrefine.classify.base import ragged_input
from polyrefine.classify.procrustes import _preshape, resample


def regular_with_nodes(L, n_extra, rng):
    """Regular L-gon, random rotation / scale / position, with n_extra aligned vertices."""
    p = shapes.regular_polygon(L, rng.uniform(0, 2 * np.pi)) * np.exp(rng.uniform(np.log(1e-3), np.log(1e3)))
    p = p + rng.uniform(-100, 100, 2)
    for _ in range(n_extra):
        i = rng.integers(len(p))
        t = rng.uniform(0.1, 0.9)
        p = np.insert(p, i + 1, (1 - t) * p[i] + t * p[(i + 1) % len(p)], axis=0)
    return np.roll(p, rng.integers(len(p)), axis=0)


@pytest.fixture(scope="module")
def cnn4():
    return classify.load("cnn4")


def test_available_and_unknown_name():
    names = classify.available()
    for n in ("cnn4", "cnn6", "cnn4-weak", "procrustes", "corner"):
        assert n in names
    with pytest.raises(ValueError, match="cnn4"):
        classify.load("cnn5")


def test_shipped_metadata(cnn4):
    assert cnn4.labels == (3, 4, 5, 6) and cnn4.image_size == 64
    cnn6 = classify.load("cnn6")
    assert cnn6.labels == (3, 4, 5, 6, 7, 8)
    weak = classify.load("cnn4-weak")
    for clf in (cnn4, cnn6, weak):
        m = clf.metadata
        cm = np.array(m["confusion_matrix"])
        assert cm.shape == (len(clf.labels),) * 2
        assert cm.sum() == m["dataset"]["n_test"] == 0.2 * m["dataset"]["per_class"] * len(clf.labels)
        assert np.isclose(np.trace(cm) / cm.sum(), m["test_accuracy"])
        assert m["dataset"]["per_class"] == 20000
    assert cnn4.metadata["test_accuracy"] > 0.9
    assert 0.75 <= weak.metadata["test_accuracy"] <= 0.85


def test_protocol_shapes_and_determinism(cnn4):
    rng = np.random.default_rng(0)
    polys = [regular_with_nodes(L, 0, rng) for L in (3, 4, 5, 6) * 5]
    for clf in (cnn4, ProcrustesClassifier(), CornerClassifier()):
        assert isinstance(clf, Classifier)
        pred = clf.predict(polys)
        assert pred.shape == (20,) and pred.dtype == np.int64 and set(pred) <= set(clf.labels)
        proba = clf.predict_proba(polys)
        assert proba.shape == (20, 4)
        np.testing.assert_allclose(proba.sum(axis=1), 1.0, rtol=1e-5)
        np.testing.assert_array_equal(np.asarray(clf.labels)[proba.argmax(1)], pred)
        np.testing.assert_array_equal(clf.predict(polys), pred)
        assert clf.predict([]).shape == (0,)


def test_cnn_uses_the_training_rasterizer_and_batches(cnn4):
    ds = shapes.generate(per_class=40, rng=3)
    polys = ds.polygons()
    proba = cnn4.predict_proba(polys)
    np.testing.assert_array_equal(proba, cnn4.proba_images(raster.rasterize(polys)))
    small = classify.load("cnn4", batch_size=7, threads=2)
    np.testing.assert_allclose(small.predict_proba(polys), proba, atol=1e-5)
    piped = classify.load("cnn4", batch_size=16, pipeline=True)
    np.testing.assert_allclose(piped.predict_proba(polys), proba, atol=1e-5)
    np.testing.assert_array_equal(cnn4.predict(ds), cnn4.predict(polys))  # object with polygons()


def test_cnn_accuracy_on_fresh_data_matches_metadata(cnn4):
    # a fresh sample from the training distribution (other seed): accuracy within 3 standard errors
    m = cnn4.metadata
    ds = shapes.generate(cnn4.labels, per_class=500, params=shapes.ShapeParams(**m["dataset"]["params"]), rng=12345)
    acc = np.mean(cnn4.predict(ds) == ds.labels)
    p = m["test_accuracy"]
    assert abs(acc - p) < 3 * np.sqrt(p * (1 - p) / len(ds)) + 0.005


def test_hanging_node_invariance(cnn4):
    """Regular polygons with 1-4 extra aligned vertices, random rotation and scale: >= 99% right."""
    rng = np.random.default_rng(2024)
    polys, truth, plain = [], [], []
    for L in (3, 4, 5, 6):
        for _ in range(150):
            p = regular_with_nodes(L, 0, rng)
            plain.append(p)
            q = p
            for _ in range(rng.integers(1, 5)):
                i = rng.integers(len(q))
                t = rng.uniform(0.1, 0.9)
                q = np.insert(q, i + 1, (1 - t) * q[i] + t * q[(i + 1) % len(q)], axis=0)
            polys.append(q)
            truth.append(L)
    pred = cnn4.predict(polys)
    assert np.mean(pred == np.array(truth)) >= 0.99
    assert np.mean(pred == cnn4.predict(plain)) >= 0.99


def test_cnn6_regular_polygons():
    cnn6 = classify.load("cnn6")
    rng = np.random.default_rng(7)
    truth = np.repeat(np.arange(3, 9), 50)
    polys = [regular_with_nodes(int(L), int(rng.integers(0, 3)), rng) for L in truth]
    assert np.mean(cnn6.predict(polys) == truth) >= 0.95


def test_sha256_mismatch_is_refused(tmp_path):
    src = classify.MODELS_DIR
    for ext in (".onnx", ".json"):
        shutil.copy(src / f"cnn4{ext}", tmp_path / f"cnn4{ext}")
    ok = classify.load(tmp_path)  # a directory with one model
    assert ok.labels == (3, 4, 5, 6)
    assert classify.load(tmp_path / "cnn4.onnx").labels == ok.labels
    data = bytearray((tmp_path / "cnn4.onnx").read_bytes())
    data[-10] ^= 0xFF
    (tmp_path / "cnn4.onnx").write_bytes(bytes(data))
    with pytest.raises(ValueError, match="sha256"):
        classify.load(tmp_path / "cnn4.json")


def test_load_errors(tmp_path):
    with pytest.raises(ValueError, match="no metadata"):
        classify.load(tmp_path)
    (tmp_path / "m.json").write_text(json.dumps({"labels": [3, 4]}))
    with pytest.raises(ValueError, match="onnx_file"):
        classify.load(tmp_path)
    (tmp_path / "m.json").write_text(
        json.dumps({"labels": [3, 4], "onnx_file": "m.onnx", "sha256": "0", "image_size": 64})
    )
    with pytest.raises(ValueError, match="does not exist"):
        classify.load(tmp_path / "m.json")


def test_inference_never_imports_torch():
    # torch and onnx are made unimportable, as after `pip install polyrefine` without extras
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('torch', 'onnx'):\n"
        "            raise ImportError('blocked ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import numpy as np\n"
        "import polyrefine, polyrefine.classify as c\n"
        "t = np.linspace(0, 2 * np.pi, 4)[:-1]\n"
        "p = [np.c_[np.cos(t), np.sin(t)]]\n"
        "assert c.load('cnn4').predict(p).tolist() == [3]\n"
        "c.load('cnn6').predict(p); c.load('cnn4-weak').predict(p)\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
        "print('ok')\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


def test_shipped_models_work_without_onnxruntime_and_without_the_compiled_kernel(tmp_path):
    # `pip install polyrefine` without the extra 'onnx' on a machine without a C compiler: the NumPy kernel
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('torch', 'onnx', 'onnxruntime'):\n"
        "            raise ImportError('blocked ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import numpy as np, polyrefine as pr, polyrefine.classify as c\n"
        "from polyrefine.errors import ModelError\n"
        "assert not c.trust.has_onnxruntime()\n"
        "mesh = pr.meshes.voronoi(300, rng=2)\n"
        "for name in ('cnn4', 'cnn6', 'cnn4-weak', 'cnn4-ranked'):\n"
        "    clf = c.load(name)\n"
        "    assert clf.backend == 'fast', clf.backend\n"
        "    np.save(sys.argv[1] + '/' + name + '.npy', clf.predict_proba(mesh))\n"
        "try:\n"
        "    c.load('cnn4', backend='onnx')\n"
        "except ModelError as exc:\n"
        "    assert \"polyrefine[onnx]\" in str(exc) and 'cnn4.onnx' in str(exc), exc\n"
        "else:\n"
        "    raise AssertionError('backend onnx without onnxruntime')\n"
        "fine = pr.refine(mesh, 'cnn-rp')\n"
        "assert fine.is_valid()\n"
        "assert 'onnxruntime' not in sys.modules and 'torch' not in sys.modules\n"
        "print('ok', fine.n_cells)\n"
    )
    env = {**os.environ, "POLYREFINE_NATIVE": "0"}
    res = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, timeout=120, env=env
    )
    assert res.returncode == 0, res.stderr
    ok, n = res.stdout.split()
    mesh = meshes.voronoi(300, rng=2)
    assert ok == "ok" and int(n) == refine(mesh, "cnn-rp").n_cells
    for name in ("cnn4", "cnn6", "cnn4-weak", "cnn4-ranked"):
        # the NumPy kernel computes the function of this process's backend to float32 round-off
        np.testing.assert_allclose(
            np.load(tmp_path / f"{name}.npy"), classify.load(name).predict_proba(mesh), rtol=0, atol=2e-5
        )


# ---------------------------------------------------------------- classical


def test_resample_is_equally_spaced_on_the_boundary():
    sq = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    z = resample(sq, np.array([0, 4]), 8)[0]
    np.testing.assert_allclose(z, [0, 1, 2, 2 + 1j, 2 + 2j, 1 + 2j, 2j, 1j], atol=1e-12)


def test_procrustes_regular_polygons_are_exact():
    clf = ProcrustesClassifier(labels=(3, 4, 5, 6, 7, 8))
    rng = np.random.default_rng(3)
    truth = np.repeat(np.arange(3, 9), 20)
    polys = [regular_with_nodes(int(L), int(rng.integers(0, 4)), rng) for L in truth]
    d = clf.distances(polys)
    np.testing.assert_array_equal(clf.predict(polys), truth)
    # distance to the own class is only the resampling offset, far below the others
    own = d[np.arange(len(truth)), truth - 3]
    assert own.max() < 1e-3 and np.all(np.sort(d, axis=1)[:, 1] > 4 * own)
    # orientation does not matter
    np.testing.assert_array_equal(clf.predict([p[::-1] for p in polys]), truth)


def test_procrustes_fft_equals_brute_force_over_shifts():
    clf = ProcrustesClassifier(n_samples=60)
    rng = np.random.default_rng(4)
    ds = shapes.generate(per_class=3, rng=5)
    d = clf.distances(ds)
    xy, off = ds.ragged()
    z = _preshape(resample(xy, off, 60))
    for L_i, L in enumerate(clf.labels):
        t = 2 * np.pi * np.arange(L) / L
        w = _preshape(resample(np.c_[np.cos(t), np.sin(t)], np.array([0, L]), 60))[0]
        for i in range(len(z)):
            best = min(1 - abs(np.vdot(w, np.roll(z[i], -s))) ** 2 for s in range(60))
            assert abs(best - d[i, L_i]) < 1e-10
    del rng


def test_corner_counts():
    clf = CornerClassifier()
    assert clf.threshold == 30
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0], [2.0, 2.0], [0.0, 2.0], [0.0, 1.5]])
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)  # L-shape: 5 convex + 1 reflex
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    octagon = shapes.regular_polygon(8)  # turns by 45 > 30 at each of 8 vertices
    np.testing.assert_array_equal(clf.count([sq, ell, tri, octagon]), [4, 6, 3, 8])
    np.testing.assert_array_equal(clf.predict([sq, ell, tri, octagon]), [4, 6, 3, 6])
    assert CornerClassifier(threshold=50).count([octagon])[0] == 0
    assert CornerClassifier(labels=(3, 4, 6)).predict([shapes.regular_polygon(5)])[0] == 4


def test_classical_by_name_and_bad_arguments():
    assert isinstance(classify.load("procrustes"), ProcrustesClassifier)
    assert classify.load("corner", labels=(3, 4, 5, 6, 7, 8)).labels == (3, 4, 5, 6, 7, 8)
    with pytest.raises(ValueError):
        ProcrustesClassifier(labels=(2, 3))
    with pytest.raises(ValueError):
        ProcrustesClassifier(labels=(3, 4), n_samples=4)
    with pytest.raises(ValueError):
        CornerClassifier(threshold=0)
    with pytest.raises(ValueError):
        CNNClassifier(classify.MODELS_DIR / "cnn4.json", batch_size=0)


def test_polymesh_input(cnn4):
    from polyrefine import PolyMesh

    pts = np.array([[0, 0], [1, 0], [2, 0], [2, 1], [1, 1], [0, 1]], dtype=float)
    mesh = PolyMesh(pts, [[0, 1, 4, 5], [1, 2, 3], [1, 3, 4]])
    np.testing.assert_array_equal(cnn4.predict(mesh), [4, 3, 3])
    np.testing.assert_array_equal(CornerClassifier().predict(mesh), [4, 3, 3])
    np.testing.assert_array_equal(ProcrustesClassifier().predict(mesh), [4, 3, 3])


def test_cli_classify(tmp_path, capsys):
    from polyrefine import io, meshes
    from polyrefine.cli import main

    mesh = meshes.triangles(3)
    path = tmp_path / "tri.vtu"
    io.write(path, mesh)
    out = tmp_path / "labelled.vtu"
    assert main(["classify", str(path), "--model", "cnn4", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "18 cells" in text and "3:       18 cells  100.0%" in text
    back = io.read(out)
    np.testing.assert_array_equal(back.cell_data["label"], np.full(18, 3))
    assert main(["classify", str(path), "--model", "nope"]) == 2
    assert main(["classify", str(tmp_path / "missing.vtu")]) == 2
    assert "error" in capsys.readouterr().err


def test_d4_transforms_and_orientation_invariance():
    from polyrefine.classify.base import d4_transforms, orientation_invariant

    p = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 1.0], [0.0, 1.0]])
    ts = d4_transforms(p)
    assert [t for t, _ in ts][0] == (0, False) and len({t for t, _ in ts}) == 8
    np.testing.assert_array_equal(ts[0][1], p)
    # the eight images are distinct for an asymmetric cell and all preserve lengths
    q = np.array([[0.0, 0.0], [2.0, 0.0], [0.3, 1.0]])
    imgs = {tuple(np.round(x, 12).ravel()) for _, x in d4_transforms(q)}
    assert len(imgs) == 8
    for _, x in d4_transforms(q):
        np.testing.assert_allclose(np.linalg.norm(x - x[[1, 2, 0]], axis=1), np.linalg.norm(q - q[[1, 2, 0]], axis=1))

    class Wide:  # label 4 for cells wider than tall, else 3: not invariant under quarter turns
        def predict(self, polygons):
            xy, off = ragged_input(polygons)
            w = np.array([np.ptp(xy[a:b, 0]) > np.ptp(xy[a:b, 1]) for a, b in zip(off[:-1], off[1:])])
            return np.where(w, 4, 3)

    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert orientation_invariant(Wide(), [p, square]).tolist() == [False, True]
    assert orientation_invariant(CornerClassifier(), [p, square, q]).all()


def test_merge_equivalent_sums_the_labels_of_one_rule():
    """For an n-gon the labels >= n are one refinement rule (L' = min(L, n)): their probabilities are summed
    onto the smallest, the others set to 0; smaller labels are untouched. Checked against a loop."""
    from polyrefine.classify.base import merge_equivalent

    labels = (3, 4, 5, 6)
    rng = np.random.default_rng(2)
    p = rng.dirichlet(np.ones(4), size=200)
    n = rng.integers(3, 9, size=200)
    out = merge_equivalent(p, labels, n)
    for i in range(200):
        ref = p[i].copy()
        ge = [j for j, L in enumerate(labels) if L >= n[i]]
        if ge:
            ref[ge[0]] = p[i, ge].sum()
            ref[ge[1:]] = 0.0
        np.testing.assert_allclose(out[i], ref, rtol=1e-15)
    np.testing.assert_allclose(out.sum(axis=1), p.sum(axis=1))
    # the quadrilateral of docs/design.md#corners-first: label 3 by argmax, rule 4 by 0.61
    q = np.array([[0.39, 0.37, 0.24, 0.0]])
    assert merge_equivalent(q, labels, [4]).argmax() == 1 and merge_equivalent(q, labels, [5]).argmax() == 0
    with pytest.raises(ValueError, match="does not match"):
        merge_equivalent(q, labels, [4, 4])


def test_cnn_decision_rule_on_cells_with_hanging_nodes():
    """decision="rule" changes a label only where the summed probability of labels >= n beats the argmax,
    and never gives a label above the vertex count's rule; the paper's models keep "label" by default."""
    from polyrefine.classify.base import merge_equivalent

    assert classify.load("cnn4-ranked").decision == "guarded" and classify.load("cnn4").decision == "label"
    m = classify.load("cnn4-ranked", decision="rule")
    with pytest.raises(ValueError, match="unknown decision"):
        classify.load("cnn4", decision="vote")
    rng = np.random.default_rng(4)
    polys = [
        regular_with_nodes(L, int(rng.integers(0, 3)), rng) * rng.uniform(0.5, 2)
        for L in (3, 4, 5, 6)
        for _ in range(60)
    ]
    polys += [
        np.array([[0, 0], [1, 0], [1 + 3 * np.cos(a), 3 * np.sin(a)], [3 * np.cos(a), 3 * np.sin(a)]])
        for a in np.radians(np.linspace(8, 40, 60))
    ]
    p = m.predict_proba(polys)
    n = np.array([len(q) for q in polys])
    by_label = np.asarray(m.labels)[p.argmax(1)]
    by_rule = m.predict(polys)
    np.testing.assert_array_equal(by_rule, np.asarray(m.labels)[merge_equivalent(p, m.labels, n).argmax(1)])
    changed = by_rule != by_label
    assert np.all((n[changed] <= 6) & (by_rule[changed] == n[changed]))  # only ever to the vertex count's rule
    assert np.all(np.asarray(classify.load("cnn4-ranked", decision="label").predict(polys)) == by_label)


def test_model_names_its_rasterization(tmp_path):
    """cnn4-ranked (canonical pose) reads symmetric images, the paper's cnn4 plain ones; a model naming an
    unknown rasterization is refused with the key named."""
    from polyrefine.errors import ModelError

    assert classify.load("cnn4-ranked").symmetric_raster
    assert not classify.load("cnn4").symmetric_raster
    src = classify.trust.MODELS_DIR
    for suffix in ("json", "onnx"):
        shutil.copy(src / f"cnn4-ranked.{suffix}", tmp_path / f"m.{suffix}")
    meta = json.loads((tmp_path / "m.json").read_text())
    meta["onnx_file"] = "m.onnx"
    meta["raster"] = "antialiased"
    (tmp_path / "m.json").write_text(json.dumps(meta))
    with pytest.raises(ModelError, match="raster"):
        classify.load(tmp_path / "m.json")
