import numpy as np
import pytest

import polyrefine as pr
from polyrefine import labeling as lb
from polyrefine import quality, raster

SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
TRIANGLE = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, np.sqrt(3) / 2]])


def regular(n, r=1.0, phase=0.1):
    t = phase + 2 * np.pi * np.arange(n) / n
    return np.stack([r * np.cos(t), r * np.sin(t)], axis=1)


def test_square_quad_rule_and_its_score():
    r = lb.rank_cells([SQUARE])
    # labels >= 4 are the same rule on a quadrilateral (L' = min(L, n)): same scores, ties go to the smallest
    assert r.labels.tolist() == [4]
    assert np.all(r.score[0, 1:] == r.score[0, 1])
    # CNN-RP L = 4 on a square: four squares of half the diameter, k rho^2 = 1, so score = Q exactly
    a = r.label_set.index(4)
    assert r.n_children[0, a, 0] == 4 and np.isclose(r.rho[0, a, 0], 0.5)
    q = quality.metrics([SQUARE * 0.5])
    Q = np.mean([q[k][0] for k in quality.METRICS])  # four equal children: worst = mean
    assert np.isclose(r.quality[0, a, 0], Q)
    # four squares similar to the parent: k E_children / E_parent = 4 * 4 / 2^4 = 1, no efficiency charge
    assert abs(r.efficiency[0, a, 0]) < 1e-12
    assert np.isclose(r.rule_score[0, a, 0], Q)
    # the L = 3 rules leave a child of diameter 0.79 of the square's: not a real refinement
    assert np.all(r.rho[0, 0] > lb.RHO_MAX) and r.score[0, 0] == -np.inf


def test_triangle_every_label_is_the_triangle_rule():
    r = lb.rank_cells([TRIANGLE])
    assert r.labels.tolist() == [3]
    assert np.all(r.score[0] == r.score[0, 0]) and np.isfinite(r.score[0, 0])


def test_cost_term_charges_children_per_size_reduction():
    # the score is Q - beta log2(k rho^2) - gamma log2(k E_children / E_parent): recompute it from the parts
    cells = pr.meshes.voronoi(60, rng=4)
    r = lb.rank_cells(cells, beta=0.4, gamma=0.7)
    s = r.quality - 0.4 * np.log2(r.n_children * r.rho**2) - 0.7 * r.efficiency
    s[(r.rho > lb.RHO_MAX) | (r.n_children < 2)] = -np.inf
    np.testing.assert_allclose(r.rule_score, s)
    np.testing.assert_allclose(r.score, s.mean(axis=2))
    finite = np.where(np.isfinite(r.score), r.score, -np.inf)
    assert np.array_equal(r.labels, np.asarray(r.label_set)[finite.argmax(axis=1)])


def test_batched_equals_one_cell_at_a_time():
    polys = pr.meshes.voronoi(25, rng=2).polygons()
    together = lb.rank_cells(polys)
    for i, p in enumerate(polys):
        alone = lb.rank_cells([p])
        assert alone.labels[0] == together.labels[i]
        np.testing.assert_allclose(alone.rule_score[0], together.rule_score[i], rtol=1e-9, atol=1e-12)
    # batches of 7 cells give the same as one batch
    np.testing.assert_allclose(lb.rank_cells(polys, batch=7).rule_score, together.rule_score, rtol=1e-9, atol=1e-12)


def test_ranking_is_similarity_invariant():
    polys = pr.meshes.voronoi(40, rng=5).polygons()
    base = lb.rank_cells(polys)
    c, s = np.cos(0.7), np.sin(0.7)
    moved = [3.7 * p @ np.array([[c, s], [-s, c]]) + [10.0, -2.0] for p in polys]
    other = lb.rank_cells(moved)
    assert np.array_equal(base.labels, other.labels)
    np.testing.assert_allclose(base.quality, other.quality, atol=1e-7)
    # clockwise input is accepted and gives the same ranking
    assert np.array_equal(lb.rank_cells([p[::-1] for p in polys]).labels, base.labels)


def _reference_interpolation_error(poly):
    """Independent of lb.interpolation_error: the VEM interpolant built explicitly (trapezoid edge integrals
    of the vertex values give the projection's gradient), |grad q - g|^2 integrated over a fan of triangles
    with the three-edge-midpoint rule (exact for the quadratic integrand), the stabilization summed."""
    poly = np.asarray(poly, float)
    if np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1]) < 0:
        poly = poly[::-1]
    total = 0.0
    for H in (np.eye(2), np.diag([1.0, -1.0]), np.array([[0.0, 1.0], [1.0, 0.0]])):
        q = lambda x: 0.5 * np.einsum("...i,ij,...j->...", x, H, x)
        a, b = poly, np.roll(poly, -1, axis=0)
        t = b - a
        normal = np.stack([t[:, 1], -t[:, 0]], axis=1)  # outward, times the length
        area = 0.5 * np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1])
        g = np.sum(normal * (0.5 * (q(a) + q(b)))[:, None], axis=0) / area
        c = poly.mean(axis=0)
        integral = 0.0
        for i in range(len(poly)):
            tri = np.array([c, a[i], b[i]])
            (ux, uy), (vx, vy) = tri[1] - tri[0], tri[2] - tri[0]
            ar = 0.5 * abs(ux * vy - uy * vx)
            mids = 0.5 * (tri + np.roll(tri, -1, axis=0))
            integral += ar / 3 * sum(np.sum((H @ m - g) ** 2) for m in mids)
        proj = poly @ g
        proj += np.mean(q(poly)) - np.mean(proj)
        total += integral + np.sum((q(poly) - proj) ** 2)
    return total


def test_interpolation_error_closed_form():
    # unit square: g = 0 for the three quadratics by symmetry; each consistency term is int |x|^2 = 1/6; xy has
    # vertex values +-1/4 and adds 4/16 of stabilization
    assert np.isclose(lb.interpolation_error([SQUARE])[0], 3 / 6 + 1 / 4, rtol=1e-14)
    # a triangle: the projection is the linear interpolant, no stabilization, the error is that of
    # linear interpolation; it blows up as the largest angle tends to 180 degrees (maximum-angle condition)
    flat = [np.array([[0.0, 0.0], [1.0, 0.0], [0.5, h]]) for h in (0.3, 0.1, 0.03, 0.01)]
    e = lb.interpolation_error(flat) / np.array([0.5 * h for h in (0.3, 0.1, 0.03, 0.01)])  # per unit area
    assert np.all(np.diff(e) > 0) and e[-1] > 50 * e[0]
    polys = pr.meshes.voronoi(30, rng=6).polygons() + [TRIANGLE, regular(7), *flat]
    polys += pr.refine(pr.meshes.voronoi(6, rng=1), "cnn-rp", classifier="corner").polygons()  # hanging nodes
    ref = np.array([_reference_interpolation_error(p) for p in polys])
    np.testing.assert_allclose(lb.interpolation_error(polys), ref, rtol=1e-10)


def test_interpolation_error_refuses_zero_area():
    with pytest.raises(pr.errors.InputError, match="polygon 1 has area 0"):
        lb.interpolation_error([SQUARE, np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])])
    assert lb.interpolation_error([]).shape == (0,)


def test_interpolation_error_scaling_and_invariance():
    polys = pr.meshes.voronoi(40, rng=7).polygons()
    e = lb.interpolation_error(polys)
    c, s = np.cos(1.1), np.sin(1.1)
    R = np.array([[c, s], [-s, c]])
    np.testing.assert_allclose(lb.interpolation_error([0.5 * p @ R + [3.0, -7.0] for p in polys]), e / 16, rtol=1e-9)
    np.testing.assert_allclose(lb.interpolation_error([p[::-1] * [-1.0, 1.0] for p in polys]), e, rtol=1e-9)
    np.testing.assert_allclose(lb.interpolation_error([np.roll(p, 2, axis=0) for p in polys]), e, rtol=1e-9)


def test_error_term_refuses_the_large_angle_child():
    # a quadrilateral with an angle of 150 degrees: read as a triangle (L = 3), CNN-RP cuts it into a sliver
    # with an angle near 180 degrees. Quality and count alone prefer that rule; the error per unknown does not.
    quad = np.array([[0.0, 0.0], [1.0, 0.0], [0.85, 0.43], [-0.06, 1.19]])
    r0, r = lb.rank_cells([quad], gamma=0.0), lb.rank_cells([quad])
    assert r0.labels.tolist() == [3] and r.labels.tolist() == [4]
    assert r.efficiency[0, 0, 0] > r.efficiency[0, 1, 0] + 0.3
    np.testing.assert_allclose(r0.quality, r.quality)


def test_lookahead_adds_the_childrens_best_scores():
    r0 = lb.rank_cells([SQUARE, regular(5)])
    r1 = lb.rank_cells([SQUARE, regular(5)], lookahead=True)
    # square, CNN-RP L = 4: four squares, each of which scores Q again
    a = r0.label_set.index(4)
    np.testing.assert_allclose(r1.rule_score[0, a, 0], 2 * r0.rule_score[0, a, 0])


def test_ranked_classifier_and_bad_input():
    clf = lb.RankedClassifier()
    assert clf.predict([SQUARE, TRIANGLE]).tolist() == [4, 3]
    m = pr.refine(pr.meshes.voronoi(9, rng=1), "cnn-rp", classifier=clf)
    assert m.is_valid()
    for kw in (dict(labels=(4,)), dict(labels=(2, 3)), dict(rho_max=0.0), dict(beta=-1.0), dict(gamma=-0.1)):
        with pytest.raises(pr.errors.InputError):
            lb.rank_cells([SQUARE], **kw)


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
    max_per_source=60,
    large_voronoi=(),
    large_lloyd=(),
    sheared_aspects=(4.0,),
    sheared_skews=(6.0,),
)


def test_dataset_is_deduplicated_balanced_and_seeded():
    d, info = lb.dataset((3, 4, 5), per_class=20, params=SMALL, rng=3)
    counts = np.bincount(d.labels, minlength=6)[3:]
    assert np.all(counts == counts[0]) and counts[0] == info["per_class"] >= 1
    # no two cells share an image up to the eight symmetries of the square
    keys = lb._canonical_keys(raster.rasterize(d.ragged()))
    assert len(np.unique(keys, axis=0)) == len(d)
    # the labels are the labeler's
    assert np.array_equal(lb.rank_cells(d.ragged(), (3, 4, 5)).labels, d.labels)
    d2, info2 = lb.dataset((3, 4, 5), per_class=20, params=SMALL, rng=3)
    assert np.array_equal(d.xy, d2.xy) and info == info2
    assert info["params"]["max_per_source"] == 60 and all(not s.startswith("real") for s in info["sources"])
    with pytest.raises(pr.errors.InputError):
        lb.dataset(params={"no_such": 1})


def test_candidates_and_margin():
    r = lb.rank_cells([SQUARE, TRIANGLE, regular(5), np.array([[0.0, 0.0], [1.0, 0.0], [0.85, 0.43], [-0.06, 1.19]])])
    c = r.candidates
    # square: labels 4, 5, 6 are one rule (4 stands for it), label 3 is not a real refinement
    assert c[0].tolist() == [-np.inf, r.score[0, 1], -np.inf, -np.inf]
    # triangle: every label is the triangle rule: one candidate, no runner-up
    assert np.isfinite(c[1, 0]) and np.all(c[1, 1:] == -np.inf) and r.margin[1] == np.inf and r.margin[0] == np.inf
    # pentagon: 5 and 6 are one rule
    assert c[2, 3] == -np.inf and c[2, 2] == r.score[2, 2]
    # in general: the finite candidates are distinct, every label's score is that of a candidate label <= it,
    # the margin is the gap between the best two candidates
    v = lb.rank_cells(pr.meshes.voronoi(80, rng=3))
    for sc, cand, mg in zip(v.score, v.candidates, v.margin):
        fin = np.sort(cand[np.isfinite(cand)])
        assert len(np.unique(fin)) == len(fin)
        for j in np.flatnonzero(np.isfinite(sc)):
            assert np.any(cand[: j + 1] == sc[j])
        assert mg == (np.inf if len(fin) == 1 else fin[-1] - fin[-2])
    assert r.margin[3] > 0 and np.argmax(c[3]) == r.label_set.index(r.labels[3])


def test_dataset_carries_scores_and_drops_near_ties():
    d, info = lb.dataset((3, 4, 5), per_class=40, params=SMALL, rng=3)
    assert d.scores.shape == (len(d), 3)
    # the best candidate is the label; a subset keeps the rows
    np.testing.assert_array_equal(np.asarray((3, 4, 5))[np.argmax(d.scores, axis=1)], d.labels)
    np.testing.assert_array_equal(d.subset([2, 0]).scores, d.scores[[2, 0]])
    d2, info2 = lb.dataset((3, 4, 5), per_class=40, params={**SMALL, "min_margin": 0.02}, rng=3)
    assert info2["n_ambiguous"] > 0 and info["n_ambiguous"] == 0
    assert np.all(lb.rank_cells(d2.ragged(), (3, 4, 5)).margin >= 0.02)


def test_canonical_keys_are_orbit_invariant():
    img = raster.rasterize(pr.meshes.voronoi(30, rng=6))
    k = lb._canonical_keys(img)
    for t in range(1, 4):
        np.testing.assert_array_equal(lb._canonical_keys(np.rot90(img, t, axes=(1, 2))), k)
    np.testing.assert_array_equal(lb._canonical_keys(img[:, :, ::-1]), k)
    assert len(np.unique(k, axis=0)) == 30


def test_real_cells_carry_hanging_nodes():
    xy, off, src = lb.real_cells(SMALL, rng=0)
    sizes = np.diff(off)
    assert len(src) == len(sizes)
    # refined cells have aligned vertices (hanging nodes): more vertices than any base triangle or quad
    assert sizes[np.char.find(src.astype(str), "/") >= 0].max() > sizes[src == "quads"].max()


def test_distorted_grids_have_near_flat_corners():
    rng = np.random.default_rng(0)
    m = lb._distorted_grid(16, 0.15, rng)
    assert m is not None and m.is_valid() and m.n_cells == 256
    np.testing.assert_allclose(
        m.areas.sum(), 1.0, rtol=1e-12
    )  # periodic map: opposite sides move alike, the total area stays 1
    worst = []
    for p in m.polygons():
        e_in, e_out = p - np.roll(p, 1, axis=0), np.roll(p, -1, axis=0) - p
        cos = np.sum(e_in * e_out, axis=1) / np.linalg.norm(e_in, axis=1) / np.linalg.norm(e_out, axis=1)
        worst.append(180.0 - np.degrees(np.arccos(np.clip(cos, -1, 1))).min())
    assert max(worst) > 150.0
    # the source is in the dataset
    _, _, src = lb.real_cells(SMALL, rng=0)
    assert "distorted_quads" in set(src.tolist()) and any(s.startswith("distorted_quads/") for s in src.tolist())


def _angles(xy, off):
    """Interior angles (degrees) of each 4-vertex cell, (n4, 4), and the cells' indices."""
    q = np.flatnonzero(np.diff(off) == 4)
    p = xy[off[q][:, None] + np.arange(4)]
    e_in, e_out = p - np.roll(p, 1, axis=1), np.roll(p, -1, axis=1) - p
    cos = -np.sum(e_in * e_out, axis=2) / np.linalg.norm(e_in, axis=2) / np.linalg.norm(e_out, axis=2)
    return np.degrees(np.arccos(np.clip(cos, -1, 1))), q


def test_sheared_grids_give_thin_parallelograms():
    """The sheared source: thin parallelograms (a corner below 12 degrees, d^2 / A > 15; the 3 x 3 grid of
    4:1 cells sheared by 6), each labelled 4 by the labeler."""
    xy, off, src = lb.real_cells(SMALL, rng=0)
    ang, q = _angles(xy, off)
    base = src[q] == "sheared_quads"
    assert base.sum() == 9 and ang[base].min(axis=1).max() < 12.0
    cells = [xy[off[i] : off[i + 1]] for i in q[base]]
    d = np.array([np.max(np.linalg.norm(c[:, None] - c[None], axis=2)) for c in cells])
    area = np.array([abs(np.sum(c[:, 0] * np.roll(c[:, 1], -1) - c[:, 1] * np.roll(c[:, 0], -1))) / 2 for c in cells])
    assert np.all(d**2 / area > 15)
    assert np.all(lb.rank_cells(cells).labels == 4)


def test_thin_parallelogram_source_has_the_asked_corners_and_ratios():
    """The opt-in source: for each corner angle t and ratio r, grids of 6 x 6 parallelograms with corners near
    t and 180 - t (node noise 0.1 of the spacing) and long / short sides near r, the long side slanted and
    not; none without ``thin_angles``."""
    xy, off, src = lb.real_cells(dict(SMALL, refiners=()), rng=0)
    assert "thin_parallelograms" not in set(src)
    xy, off, src = lb.real_cells(dict(SMALL, refiners=(), thin_angles=(12.5,), thin_ratios=(1.0, 4.0)), rng=0)
    ang, q = _angles(xy, off)
    base = src[q] == "thin_parallelograms"
    assert base.sum() == 3 * 36  # ratio 1 once, ratio 4 with either side slanted
    cells = xy[off[q[base]][:, None] + np.arange(4)]
    side = np.linalg.norm(np.roll(cells, -1, axis=1) - cells, axis=2)
    ratio = side.max(axis=1) / side.min(axis=1)
    # the grid's boundary nodes are not moved: the corner cells are exact
    assert np.isclose(np.median(ang.min(axis=1)[base]), 12.5, atol=1.5)
    assert np.all(ang.min(axis=1)[base] < 25) and np.all(ang.max(axis=1)[base] > 155)
    assert np.sum(ratio < 1.6) >= 30 and np.sum(ratio > 3.0) >= 60


def test_turned_sources_are_turned_copies_with_the_same_labels():
    """``turned``: each grid of the named sources enters again turned by an angle strictly between the axes
    (its own source, name + "_turned"), cell for cell congruent to the original, the labeler's labels equal."""
    params = dict(SMALL, refiners=(), aspects=(3.0,), distorted=(), turned=("rectangles", "sheared_quads"))
    xy, off, src = lb.real_cells(params, rng=0)
    for name in ("rectangles", "sheared_quads"):
        a, b = np.flatnonzero(src == name), np.flatnonzero(src == name + "_turned")
        assert len(a) == len(b) > 0
        pa = xy[off[a][:, None] + np.arange(4)]
        pb = xy[off[b][:, None] + np.arange(4)]
        ea, eb = np.roll(pa, -1, axis=1) - pa, np.roll(pb, -1, axis=1) - pb
        np.testing.assert_allclose(np.linalg.norm(ea, axis=2), np.linalg.norm(eb, axis=2), rtol=1e-12)
        turn = np.arctan2(eb[:, 0, 1], eb[:, 0, 0]) - np.arctan2(ea[:, 0, 1], ea[:, 0, 0])
        turn = np.mod(turn, 2 * np.pi)
        assert np.ptp(turn) < 1e-9 and np.min(np.abs(np.mod(turn[0], np.pi / 2))) > 1e-3
        assert np.array_equal(lb.rank_cells(list(pa)).labels, lb.rank_cells(list(pb)).labels)


def test_shipped_ranked_model_labels_thin_parallelograms_four():
    """Thin parallelograms and trapezoids (corners of 10-40 degrees, sides 1:1 to 8:1), as drawn and turned by
    random angles: the labeler gives 4 to all 210 (the 3-rule cuts them into triangles with a 150-170 degree
    angle) and to every turned copy (it is similarity-invariant); the shipped cnn4-ranked to at least 95% of
    them on the axes and 85% turned (0.9.2's model: 89% and 65%, trained on grids with sides on the axes
    only; 0.4's: 70% on the axes)."""
    polys = []
    for ang in (10, 13, 16, 20, 25, 30, 40):
        a = np.radians(ang)
        for ratio in (1, 2, 3, 5, 8):
            for shrink in np.linspace(0, 0.5, 6):
                top = ratio * (1 - shrink)
                polys.append(np.array([[0, 0], [ratio, 0], [np.cos(a) + top, np.sin(a)], [np.cos(a), np.sin(a)]]))
    turns = np.random.default_rng(0).uniform(0, np.pi / 2, len(polys))
    turned = [p @ np.array([[np.cos(t), np.sin(t)], [-np.sin(t), np.cos(t)]]) for p, t in zip(polys, turns)]
    assert np.all(lb.rank_cells(polys).labels == 4) and np.all(lb.rank_cells(turned).labels == 4)
    net = pr.classify.load("cnn4-ranked")
    on_axes, off_axes = np.mean(net.predict(polys) == 4), np.mean(net.predict(turned) == 4)
    assert on_axes >= 0.95 and off_axes >= 0.85, (on_axes, off_axes)


def _hard_cells():
    """Voronoi cells, their refinements (hanging nodes), thin parallelograms and long rectangles."""
    m = pr.meshes.voronoi(40, rng=3)
    fine = pr.refine(m, "cnn-rp", classifier=lb.ConstantLabel(3), order="sequential")
    thin = [
        np.array([[0, 0], [r, 0], [r + np.cos(a), np.sin(a)], [np.cos(a), np.sin(a)]])
        for a in np.radians([10, 25, 60])
        for r in (1, 4, 8)
    ]
    rects = [np.array([[0, 0], [a, 0], [a, 1], [0, 1]], float) for a in (1, 3, 6)]
    return m.polygons() + fine.polygons()[:80] + thin + rects


def test_real_refinement_is_the_labelers_bound():
    """On the labeler's own layout (normalized copies in one mesh), real_refinement is rank_cells' bound."""
    polys = _hard_cells()
    r = lb.rank_cells(polys)
    xy, rag = pr.ragged.polygons(polys)
    layout, _ = lb._normalized_layout(xy, rag)
    for j, L in enumerate(r.label_set):
        got = lb.real_refinement(layout, np.full(len(polys), L))
        np.testing.assert_array_equal(got, np.isfinite(r.score[:, j]))
    # the check can fail: the 3-rule is no real refinement of some of these cells
    assert not np.isfinite(r.score[:, 0]).all()
    mixed = np.random.default_rng(0).choice(r.label_set, len(polys))
    want = np.isfinite(r.score[np.arange(len(polys)), np.searchsorted(r.label_set, mixed)])
    np.testing.assert_array_equal(lb.real_refinement(layout, mixed), want)
    with pytest.raises(pr.InputError, match="one entry per polygon"):
        lb.real_refinement(polys, [3])


def _real_alone(poly, label):
    """The bound measured by hand: the polygon alone as a one-cell mesh, its rule under both strategies."""
    m = pr.PolyMesh(poly, [np.arange(len(poly))])
    for s in lb.STRATEGIES:
        res = pr.refine(m, s, classifier=lb.ConstantLabel(label), order="simultaneous", guard=False)
        if res.n_cells < 2 or res.diameters.max() > lb.RHO_MAX * m.diameters[0]:
            return False
    return True


def test_real_refinement_measures_the_cell_as_given():
    """Not a rescaled copy: every cell's answer is the cell's own refined alone, and the thin 19:1 rectangle
    gets one answer wherever it sits (label 3 halves it: no refinement ray leaves from the centre along the
    diagonal, so the triangle rule cuts the long side too)."""
    rect = np.array(
        [
            [0.3, 0.02368421052631579],
            [0.35, 0.02368421052631579],
            [0.35, 0.02631578947368421],
            [0.3, 0.02631578947368421],
        ]
    )
    placed = [rect, 20 * rect + [3.0, -7.0], rect @ np.array([[0.6, -0.8], [0.8, 0.6]]).T * 1e-3]
    for L in (3, 4):
        answers = [bool(lb.real_refinement([q], [L])[0]) for q in placed]
        assert answers == [_real_alone(q, L) for q in placed] == [True] * 3
    polys = _hard_cells()[::3]
    for L in (3, 4, 5):
        got = lb.real_refinement(polys, np.full(len(polys), L))
        want = [_real_alone(p, L) for p in polys]
        np.testing.assert_array_equal(got, want)
        if L == 3:
            assert not got.all()


def test_guarded_choice_against_a_loop():
    polys = _hard_cells()[::2]
    labels = np.array([3, 4, 5, 6])
    nv = np.array([len(p) for p in polys])
    rng = np.random.default_rng(1)
    p = pr.classify.base.merge_equivalent(rng.dirichlet(np.ones(4) * 0.5, len(polys)), labels, nv)
    got = lb.guarded_choice(p, labels, polys)
    for i in range(len(polys)):
        tried = [j for j in np.argsort(-p[i], kind="stable") if p[i, j] > 0]
        ok = [j for j in tried if _real_alone(polys[i], labels[j])]
        assert got[i] == labels[ok[0] if ok else tried[0]]
    assert np.any(got != labels[p.argmax(1)])


def test_shipped_ranked_model_never_picks_a_rule_that_does_not_refine():
    """On the paper's Voronoi grid and a Voronoi mesh of 600 cells, cnn4-ranked's most probable rule for some
    cells is one whose largest child keeps more than 0.75 of the cell's diameter; the
    engine's guard (cnn4-ranked's decision "guarded") rebuilds exactly those cells with another rule, and
    every child shrinks."""
    net = pr.classify.load("cnn4-ranked")
    assert net.decision == "guarded"
    rule_net = pr.classify.load("cnn4-ranked", decision="rule")
    coarse = pr.meshes.paper_meshes()["voronoi"]
    n_bad = 0
    for m in (coarse, pr.meshes.voronoi(600, rng=1)):
        rule = rule_net.predict(m)
        np.testing.assert_array_equal(net.predict(m), rule)  # the classifier gives the rule; the engine guards
        bad = ~lb.real_refinement(m, rule)
        n_bad += int(bad.sum())
        guarded = np.zeros(m.n_cells, dtype=bool)
        for s in lb.STRATEGIES:
            res = pr.refine(m, s, classifier=net, order="simultaneous", result=True)
            assert np.all(res.mesh.diameters <= 0.75 * m.diameters[res.mesh.parent])
            guarded |= res.guarded
        np.testing.assert_array_equal(guarded, bad)
    assert n_bad > 0  # the guard had work
