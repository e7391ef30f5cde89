"""Strategy objects, the registry, the classifier resolver and cell data through refinement."""

import numpy as np
import pytest
from test_refine import CornerCount, canonical_cells, grid_triangles, nonconvex_mesh, refine_one_at_a_time, voronoi_mesh

import polyrefine as pr
from polyrefine import adapt, classify, geometry
from polyrefine.errors import InputError
from polyrefine.mesh import PolyMesh
from polyrefine.refinement import Children, Strategy, builders, register_strategy


def fan_children(xy, label, centres, areas):
    """2 n triangles [c, p, p + 1] from the centre through every vertex and edge midpoint."""
    m, n, _ = xy.shape
    j = np.arange(2 * n)
    one = np.stack([np.full(2 * n, -1), j, (j + 1) % (2 * n)], axis=1).ravel()
    return Children(np.tile(one, m), np.full(2 * n * m, 3), np.repeat(np.arange(m), 2 * n), centres[:, None, :])


def flipped_fan_children(xy, label, centres, areas):
    """The fan, with every child of a non-convex cell clockwise (invalid on purpose)."""
    m, n, _ = xy.shape
    ch = fan_children(xy, label, centres, areas)
    convex = geometry.is_convex(xy.reshape(-1, 2), np.arange(0, m * n + 1, n))
    tok = ch.tokens.reshape(-1, 3).copy()
    flip = ~convex[ch.child_parent]
    tok[flip] = tok[flip][:, ::-1]
    return Children(tok.ravel(), ch.child_sizes, ch.child_parent, ch.special_xy)


def generic(builder):
    """A built-in builder seen as a user strategy: only the four required fields, the engine does the rest."""

    def children(xy, label, centres, areas):
        ch = builder(xy, label, centres, areas)
        return Children(ch.tokens, ch.child_sizes, ch.child_parent, ch.special_xy)

    return children


@pytest.fixture
def user_strategies():
    made = [
        register_strategy(Strategy("test-fan", fan_children, needs_classifier=False)),
        register_strategy(Strategy("test-flip", flipped_fan_children, needs_classifier=False)),
        register_strategy(Strategy("test-generic-mp", generic(builders.mp_children), needs_classifier=False)),
        register_strategy(Strategy("test-generic-cnn-mp", generic(builders.cnn_mp_children))),
        register_strategy(Strategy("test-generic-cnn-rp", generic(builders.cnn_rp_children))),
    ]
    yield {s.name: s for s in made}
    for s in made:
        pr.refine.STRATEGIES.pop(s.name, None)


def same_mesh(a, b):
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.connectivity, b.connectivity)
    np.testing.assert_array_equal(a.offsets, b.offsets)
    np.testing.assert_array_equal(a.parent, b.parent)


# ----------------------------------------------------------------------------- registry
def test_registry_and_get_strategy(user_strategies):
    assert pr.refinement.get_strategy("mp") is pr.refinement.MP
    assert pr.refinement.get_strategy(pr.refinement.CNN_RP) is pr.refinement.CNN_RP
    assert pr.refine.STRATEGIES["test-fan"] is user_strategies["test-fan"]
    with pytest.raises(InputError, match="mp, cnn-mp, cnn-rp"):
        pr.refinement.get_strategy("bisect")
    with pytest.raises(InputError, match="non-empty"):
        Strategy("", fan_children)
    with pytest.raises(InputError, match="callable"):
        Strategy("x", 3)
    # a Strategy object can be passed without registering it
    s = Strategy("unregistered-fan", fan_children, needs_classifier=False)
    m = grid_triangles(1)
    same_mesh(pr.refine(m, s), pr.refine(m, "test-fan"))


# ----------------------------------------------------------------------------- user strategies
def test_user_strategy_gets_sequential_waves_and_conformity(user_strategies):
    m = voronoi_mesh(12, rng=5)
    res = pr.refine(m, "test-fan", result=True)
    new = res.mesh
    new.is_valid(raise_=True)  # conforming: no T-junction where neighbours met inserted midpoints
    assert res.n_waves > 1 and res.n_classified == 0
    # P* of cell c: its vertices plus the midpoint every earlier (smaller index) neighbour put on the shared edge
    ec = m.edge_cells[m.edge_cells[:, 1] >= 0]
    later = np.maximum(ec[:, 0], ec[:, 1])
    expected = np.diff(m.offsets) + np.bincount(later, minlength=m.n_cells)
    np.testing.assert_array_equal(res.labels, expected)
    np.testing.assert_array_equal(np.bincount(new.parent, minlength=m.n_cells), 2 * expected)
    np.testing.assert_allclose(np.bincount(new.parent, weights=new.areas), m.areas, rtol=1e-12)
    # exactly the one-cell-at-a-time result
    ref, origin = refine_one_at_a_time(m, "test-fan", None)
    assert canonical_cells(new) == canonical_cells(ref)
    assert sorted(new.parent.tolist()) == sorted(origin.tolist())
    # simultaneous order: every cell sees the input mesh
    sim = pr.refine(m, "test-fan", order="simultaneous", result=True)
    np.testing.assert_array_equal(sim.labels, np.diff(m.offsets))
    assert sim.n_waves == 1


def test_user_strategy_gets_the_fallback(user_strategies):
    m = pr.meshes.paper_meshes()["nonconvex"] if hasattr(pr, "meshes") else nonconvex_mesh()
    nonconvex = ~geometry.is_convex(m.points[m.connectivity], m.offsets)
    assert nonconvex.any() and not nonconvex.all()
    res = pr.refine(m, "test-flip", order="simultaneous", result=True)
    new = res.mesh
    new.is_valid(raise_=True)
    np.testing.assert_array_equal(res.fallback, nonconvex)
    assert res.n_fallback == int(nonconvex.sum())
    np.testing.assert_allclose(np.bincount(new.parent, weights=new.areas), m.areas, rtol=1e-12)
    # convex cells got the strategy's own 2 n children
    n = np.diff(m.offsets)
    counts = np.bincount(new.parent, minlength=m.n_cells)
    np.testing.assert_array_equal(counts[~nonconvex], 2 * n[~nonconvex])
    # sequential order too
    pr.refine(m, "test-flip").is_valid(raise_=True)


@pytest.mark.parametrize("strategy", ["mp", "cnn-mp", "cnn-rp"])
@pytest.mark.parametrize("order", ["sequential", "simultaneous"])
def test_builtin_builders_through_the_user_path_give_the_same_mesh(user_strategies, strategy, order):
    """The engine's derived chain data and full validity check agree with the built-in shortcuts."""
    for m in (voronoi_mesh(30, rng=2), grid_triangles(3)):
        a = pr.refine(m, strategy, classifier=CornerCount(), order=order, result=True)
        b = pr.refine(m, f"test-generic-{strategy}", classifier=CornerCount(), order=order, result=True)
        same_mesh(a.mesh, b.mesh)
        np.testing.assert_array_equal(a.labels, b.labels)
        np.testing.assert_array_equal(a.fallback, b.fallback)


def test_bad_user_children_raise_input_error():
    def short(xy, label, centres, areas):
        m, n, _ = xy.shape
        return Children(np.zeros(m * 2, dtype=int), np.full(m, 2), np.arange(m), np.zeros((m, 0, 2)))

    def outside(xy, label, centres, areas):
        m, n, _ = xy.shape
        return Children(np.tile([0, 2, 2 * n], m), np.full(m, 3), np.arange(m), np.zeros((m, 0, 2)))

    m = grid_triangles(1)
    with pytest.raises(InputError, match="short"):
        pr.refine(m, Strategy("short", short, needs_classifier=False))
    with pytest.raises(InputError, match="tokens must lie"):
        pr.refine(m, Strategy("outside", outside, needs_classifier=False))


# ----------------------------------------------------------------------------- result object
@pytest.mark.parametrize("strategy", ["mp", "cnn-mp", "cnn-rp", "test-fan"])
def test_result_mesh_equals_refine_mesh(user_strategies, strategy):
    m = voronoi_mesh(15, rng=1)
    marked = np.arange(0, m.n_cells, 2)
    plain = pr.refine(m, strategy, marked=marked, classifier=CornerCount())
    res = pr.refine(m, strategy, marked=marked, classifier=CornerCount(), result=True)
    assert isinstance(res, pr.refinement.RefineResult)
    same_mesh(plain, res.mesh)
    assert set(res.timings) == {"validate", "classify", "refine"}
    assert (res.labels >= 0).sum() == len(marked) and np.all(res.labels[marked] >= 3)
    needs = pr.refinement.get_strategy(strategy).needs_classifier
    assert res.n_classified == (len(marked) + 2 * res.n_fallback if needs else 0)
    assert (res.timings["classify"] > 0) == needs


# ----------------------------------------------------------------------------- classifier resolver
def test_resolve_none_name_path_object():
    default = classify.resolve(None)
    assert default is classify.resolve("cnn4-ranked") is classify.resolve(classify.DEFAULT)  # one cache
    assert isinstance(default, classify.CNNClassifier) and default.labels == (3, 4, 5, 6)
    cnn4 = classify.resolve("cnn4")
    for path in (
        classify.MODELS_DIR / "cnn4.json",
        classify.MODELS_DIR / "cnn4.onnx",
        str(classify.MODELS_DIR / "cnn4.json"),
    ):
        clf = classify.resolve(path)
        assert isinstance(clf, classify.CNNClassifier) and clf is not cnn4
        sq = [np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float), np.array([[0, 0], [1, 0], [0, 1]], float)]
        assert clf.predict(sq).tolist() == cnn4.predict(sq).tolist() == default.predict(sq).tolist() == [4, 3]
    corner = CornerCount()
    assert classify.resolve(corner) is corner
    assert classify.resolve("corner") is classify.resolve("corner")
    with pytest.raises(InputError, match="predict"):
        classify.resolve(object())
    with pytest.raises(InputError, match="cnn4"):
        classify.resolve("no-such-model")


def test_refine_accepts_a_classifier_name():
    m = voronoi_mesh(10, rng=4)
    same_mesh(pr.refine(m, "cnn-rp", classifier="cnn4"), pr.refine(m, "cnn-rp", classifier=classify.resolve("cnn4")))
    same_mesh(pr.refine(m, "cnn-rp"), pr.refine(m, "cnn-rp", classifier="cnn4-ranked"))


def test_adapt_with_a_strategy_without_classifier_loads_none(user_strategies, monkeypatch):
    calls = []
    resolve = classify.resolve

    def spy(classifier=None):
        calls.append(classifier)
        return resolve(classifier)

    def no_load(*args, **kwargs):
        raise AssertionError("a classifier was loaded")

    load = classify.load
    monkeypatch.setattr(classify, "resolve", spy)
    monkeypatch.setattr(classify, "load", no_load)
    tri = pr.meshes.triangles(2) if hasattr(pr, "meshes") else grid_triangles(2)
    hist = adapt.run(tri, "sine", "vem", "test-fan", steps=1)
    meshes, costs = adapt.uniform_meshes(tri, "test-fan", 1)
    pr.refine(tri, "test-fan")
    assert calls == []
    assert hist.settings["classifier"] is None and [s.n_classified for s in hist] == [0, 0]
    assert hist[1].times["classify"] == 0 and costs[1]["n_classified"] == 0
    same_mesh(hist.meshes[1], meshes[1])
    # the spy does see the strategies that need a classifier
    monkeypatch.setattr(classify, "load", load)
    adapt.uniform_meshes(tri, "cnn-rp", 1, classifier="corner")
    assert calls and calls[0] == "corner"


# ----------------------------------------------------------------------------- cell data
def test_cell_data_is_carried_and_point_data_dropped(user_strategies):
    base = pr.meshes.paper_meshes()["nonconvex"] if hasattr(pr, "meshes") else nonconvex_mesh()
    n = base.n_cells
    m = PolyMesh(
        base.points,
        (base.connectivity, base.offsets),
        cell_data={"id": np.arange(n) * 10, "vec": np.c_[np.arange(n), -np.arange(n)].astype(float)},
        point_data={"u": np.zeros(base.n_points)},
    )
    for strategy, order in (("mp", "sequential"), ("cnn-rp", "simultaneous"), ("test-flip", "simultaneous")):
        res = pr.refine(m, strategy, marked=np.arange(0, n, 2), classifier=CornerCount(), order=order, result=True)
        new = res.mesh
        assert set(new.cell_data) == {"id", "vec"}
        np.testing.assert_array_equal(new.cell_data["id"], m.cell_data["id"][new.parent])
        np.testing.assert_array_equal(new.cell_data["vec"], m.cell_data["vec"][new.parent])
        assert res.dropped_point_data == ("u",) and "u" not in new.point_data
    assert res.n_fallback > 0  # the fallback path carries the data too
    plain = pr.refine(base, "mp", result=True)
    assert plain.dropped_point_data == () and dict(plain.mesh.cell_data) == {}


def test_a_zero_one_integer_array_with_repeats_is_refused_as_marked():
    """[1, 0, 1] is a mask or the indices {0, 1}: refused, never guessed."""
    m = pr.meshes.voronoi(5, rng=1)
    with pytest.raises(InputError, match="ambiguous"):
        pr.refine(m, "mp", marked=np.array([1, 0, 1, 0, 0]))
    ref = pr.refine(m, "mp", marked=np.array([True, False, True, False, False]))
    assert (np.bincount(ref.parent) > 1).tolist() == [True, False, True, False, False]
    two = pr.meshes.triangles(1)  # 2 cells: distinct values are indices
    assert pr.refine(two, "mp", marked=[1, 0]).n_cells == pr.refine(two, "mp").n_cells


@pytest.mark.parametrize("bad", [["3", "4"], [3.5, 4.0], [1e20, 4], [np.nan, 4]])
def test_classifier_labels_are_checked_where_they_enter_refinement(bad):
    """Strings, non-integral, huge and NaN labels are named, not cast."""

    class Bad:
        labels = (3, 4, 5, 6)

        def predict(self, polygons):
            return np.array((bad * len(polygons))[: len(polygons)], dtype=object if isinstance(bad[0], str) else float)

    m = pr.meshes.triangles(1)
    with pytest.raises(InputError, match="label"):
        pr.refine(m, "cnn-rp", classifier=Bad())
