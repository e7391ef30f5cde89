import hashlib
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")

from polyrefine import classify, raster, shapes  # noqa: E402
from polyrefine import train as T  # noqa: E402


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    meta = T.train(out, labels=(3, 4, 6), per_class=100, name="tiny", max_epochs=1, batch_size=32, seed=3)
    return out, meta


def test_architecture_is_the_papers():
    net = T.PaperCNN(4)
    convs = [m for m in net.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [2, 4, 8, 16, 32, 64]
    assert all(c.kernel_size == (3, 3) and c.padding == (1, 1) for c in convs)
    assert sum(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules()) == 6
    assert sum(isinstance(m, torch.nn.MaxPool2d) for m in net.modules()) == 5
    n_conv = sum(9 * a * b + b + 2 * b for a, b in zip((1, 2, 4, 8, 16, 32), (2, 4, 8, 16, 32, 64), strict=True))
    assert sum(p.numel() for p in net.parameters()) == n_conv + 64 * 4 * 4 + 4
    assert net(torch.zeros(5, 1, 64, 64)).shape == (5, 4)
    with pytest.raises(ValueError):
        T.PaperCNN(4, size=48)


def test_split_is_stratified_60_20_20():
    labels = np.repeat([3, 4, 5], 100)
    tr, va, te = T.split_indices(labels, rng=0)
    assert len(tr) == 180 and len(va) == 60 and len(te) == 60
    assert len(np.unique(np.concatenate([tr, va, te]))) == 300
    for part, n in ((tr, 60), (va, 20), (te, 20)):
        assert np.array_equal(np.bincount(labels[part])[3:], [n, n, n])


def test_confusion_matrix():
    cm = T.confusion_matrix([3, 3, 4, 6], [3, 4, 4, 3], (3, 4, 6))
    np.testing.assert_array_equal(cm, [[1, 1, 0], [0, 1, 0], [1, 0, 0]])
    with pytest.raises(ValueError):
        T.confusion_matrix([5], [3], (3, 4))


def test_tiny_training_end_to_end(tiny):
    out, meta = tiny
    for ext in (".onnx", ".json", ".png"):
        assert (out / f"tiny{ext}").is_file()
    assert json.loads((out / "tiny.json").read_text()) == json.loads(json.dumps(meta))
    assert meta["sha256"] == hashlib.sha256((out / "tiny.onnx").read_bytes()).hexdigest()
    assert meta["labels"] == [3, 4, 6] and meta["image_size"] == 64
    assert meta["dataset"]["n_train"] == 180 and meta["dataset"]["n_test"] == 60
    cm = np.array(meta["confusion_matrix"])
    assert cm.sum() == 60 and np.isclose(np.trace(cm) / 60, meta["test_accuracy"])
    assert meta["onnx_vs_torch_max_abs_diff"] < 1e-4
    assert meta["training"]["steps"] == 6  # one epoch of 180 images in batches of 32
    clf = classify.load(out)
    assert clf.labels == (3, 4, 6)
    ds = shapes.generate((3, 4, 6), per_class=20, rng=9)
    pred = clf.predict(ds)
    assert pred.shape == (60,) and set(pred) <= {3, 4, 6}
    assert np.allclose(clf.predict_proba(ds).sum(1), 1, atol=1e-5)


def test_training_is_deterministic(tiny, tmp_path):
    out, meta = tiny
    again = T.train(tmp_path, labels=(3, 4, 6), per_class=100, name="tiny", max_epochs=1, batch_size=32, seed=3)
    assert again["sha256"] == meta["sha256"]
    assert again["confusion_matrix"] == meta["confusion_matrix"]


def test_training_and_inference_share_the_rasterizer(monkeypatch, tmp_path):
    """Training rasterizes with raster.rasterize; inference with it or with its bit-packed twin
    raster.rasterize_rows (the same pixels bit for bit: tests/test_classify_fast.py), at the same size and
    with the same rule: plain for a model without a canonical pose, symmetric (metadata "raster") with one."""
    calls = []
    for name in ("rasterize", "rasterize_rows"):
        original = getattr(raster, name)

        def spy(polygons, size=64, symmetric=False, _original=original, _name=name):
            calls.append((_name, size, symmetric))
            return _original(polygons, size=size, symmetric=symmetric)

        monkeypatch.setattr(raster, name, spy)
    poly = [shapes.regular_polygon(3)]
    for canonical in (False, True):
        out = tmp_path / str(canonical)
        calls.clear()
        T.train(out, labels=(3, 4), per_class=10, max_epochs=1, name="m", seed=0, canonical=canonical)
        assert calls == [("rasterize", 64, canonical)]
        assert classify.load(out).metadata["raster"] == ("symmetric" if canonical else "plain")
        classify.load(out).predict(poly)
        assert calls[1:] == [("rasterize_rows", 64, canonical)]
        classify.load(out, packed=False).predict(poly)
        assert calls[2:] == [("rasterize", 64, canonical)]


def test_cli_train(tmp_path, capsys):
    from polyrefine.cli import main

    rc = main(["train", "--labels", "3-4", "--per-class", "20", "--out", str(tmp_path), "--max-epochs", "1", "--quiet"])
    assert rc == 0
    assert "test accuracy" in capsys.readouterr().out
    assert classify.load(tmp_path / "model.json").labels == (3, 4)
    assert main(["train", "--labels", "x", "--out", str(tmp_path)]) == 2
    assert main(["train", "--labels", "2-4", "--out", str(tmp_path)]) == 2


# ---------------------------------------------------------------- canonical pose, ranked labels
def test_canonical_pose_is_one_image_per_orbit():
    import polyrefine as pr

    img = torch.from_numpy(raster.rasterize(pr.meshes.voronoi(200, rng=3))).unsqueeze(1).float()
    canon = T.Canonical(64)
    base = canon(img)
    # the canonical image is one of the eight transforms of the input
    orbit = [torch.rot90(img if t < 4 else img.transpose(2, 3), t % 4, dims=(2, 3)) for t in range(8)]
    assert all(any(torch.equal(base[i], o[i]) for o in orbit) for i in range(len(img)))
    for k in range(4):
        for mirror in (False, True):
            x = torch.rot90(img, k, dims=(2, 3))
            if mirror:
                x = x.flip(3)
            assert torch.equal(canon(x), base)


SMALL = dict(
    seeds=(1,),
    triangles=(2,),
    distorted=(4,),
    distortion=(0.12,),
    voronoi=(12,),
    smoothed_voronoi=(),
    nonconvex=(2,),
    quads=(3,),
    quad_noise=(0.2,),
    skew=(0.5,),
    aspects=(1.0, 3.0),
    levels=1,
    max_per_source=80,
    large_voronoi=(300,),
    large_lloyd=(),
)


def test_ranked_training_is_exactly_orientation_invariant(tmp_path):
    import polyrefine as pr

    meta = T.train(
        tmp_path,
        labels=(3, 4, 5),
        per_class=60,
        name="r",
        source="ranked",
        canonical=True,
        ranked_params=SMALL,
        max_epochs=1,
        batch_size=32,
        seed=1,
    )
    assert meta["dataset"]["generator"] == "polyrefine.labeling.dataset"
    assert meta["dataset"]["params"]["max_per_source"] == 80 and meta["canonical_pose"]
    assert meta["training"]["augment"] is False  # subsumed by the canonical pose
    clf = classify.load(tmp_path / "r.json")
    polys = pr.meshes.voronoi(300, rng=9).polygons()
    p0 = clf.predict_proba(polys)
    for k in range(4):
        for mirror in (False, True):
            q = []
            for p in polys:
                p = p.copy()
                for _ in range(k):
                    p = np.stack([-p[:, 1], p[:, 0]], axis=1)
                if mirror:
                    p[:, 0] = -p[:, 0]
                q.append(p)
            np.testing.assert_array_equal(clf.predict_proba(q), p0)


def test_soft_targets_from_the_ranking_scores(tmp_path):
    meta = T.train(
        tmp_path,
        labels=(3, 4, 5),
        per_class=60,
        name="s",
        source="ranked",
        canonical=True,
        ranked_params=SMALL,
        max_epochs=1,
        batch_size=32,
        seed=1,
        temperature=0.05,
        decision="rule",
    )
    assert meta["training"]["temperature"] == 0.05 and "softmax" in meta["training"]["loss"]
    assert 0.0 <= meta["test_accuracy"] <= 1.0 and meta["confusion_matrix"]
    # the decision is recorded and the loaded model uses it (docs/design.md#corners-first)
    from polyrefine import classify

    assert meta["decision"] == "rule" and classify.load(tmp_path / "s.json").decision == "rule"
    with pytest.raises(ValueError, match="decision"):
        T.train(tmp_path, labels=(3, 4, 5), per_class=20, name="z", decision="vote", max_epochs=1)
    with pytest.raises(ValueError, match="temperature"):
        T.train(tmp_path, labels=(3, 4, 5), per_class=20, name="x", temperature=0.05, max_epochs=1)
    with pytest.raises(ValueError, match="temperature"):
        T.train(
            tmp_path,
            labels=(3, 4, 5),
            per_class=60,
            name="y",
            source="ranked",
            ranked_params=SMALL,
            max_epochs=1,
            temperature=0.0,
        )
