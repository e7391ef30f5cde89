import numpy as np
import pytest
import shapely
from matplotlib.path import Path

from polyrefine import geometry, shapes
from polyrefine.shapes import ShapeParams, generate, perturbed_polygons


def signed_area(p):
    x, y = p[:, 0], p[:, 1]
    return 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)


def brute_simple(p):
    k = len(p)
    segs = [(p[i], p[(i + 1) % k]) for i in range(k)]

    def inter(a, b, c, d):
        def o(u, v, w):
            return np.sign((v[0] - u[0]) * (w[1] - u[1]) - (v[1] - u[1]) * (w[0] - u[0]))

        return o(a, b, c) != o(a, b, d) and o(c, d, a) != o(c, d, b)

    for i in range(k):
        for j in range(i + 2, k):
            if i == 0 and j == k - 1:
                continue
            if inter(*segs[i], *segs[j]):
                return False
    return True


def test_generate_sizes_labels_and_seed():
    ds = generate((3, 4, 5), per_class=50, rng=7)
    assert len(ds) == 150
    assert np.array_equal(np.bincount(ds.labels)[3:], [50, 50, 50])
    again = generate((3, 4, 5), per_class=50, rng=7)
    np.testing.assert_array_equal(ds.xy, again.xy)
    np.testing.assert_array_equal(ds.offsets, again.offsets)
    other = generate((3, 4, 5), per_class=50, rng=8)
    assert not np.array_equal(ds.xy[:10], other.xy[:10])


def test_samples_are_simple_ccw_with_aligned_extra_vertices():
    params = ShapeParams(max_extra=3)
    ds = generate((3, 4, 5, 6), per_class=100, params=params, rng=1)
    sizes = np.diff(ds.offsets)
    extra = sizes - ds.labels
    assert extra.min() == 0 and extra.max() == 3
    for poly, L in zip(ds.polygons(), ds.labels, strict=True):
        assert signed_area(poly) > 0
        # exactly L vertices turn; the others are aligned with their neighbours
        a = poly - np.roll(poly, 1, axis=0)
        b = np.roll(poly, -1, axis=0) - poly
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        rel = np.abs(cross) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
        assert np.sum(rel > 1e-9) == L
        assert shapely.Polygon(poly).is_valid  # simple (aligned vertices are allowed)


def test_zero_perturbation_gives_regular_polygons():
    params = ShapeParams(
        noise=0.0, angle_jitter=0.0, max_aspect=1.0, max_extra=0, scale_range=(2.0, 2.0), translate=0.0
    )
    xy, off = perturbed_polygons(5, 20, params, rng=3)
    for p in np.split(xy, off[1:-1]):
        np.testing.assert_allclose(np.linalg.norm(p, axis=1), 2.0, rtol=1e-12)
        side = np.linalg.norm(p - np.roll(p, 1, axis=0), axis=1)
        np.testing.assert_allclose(side, 2 * 2.0 * np.sin(np.pi / 5), rtol=1e-12)


def test_anisotropy_is_bounded():
    params = ShapeParams(noise=0.0, angle_jitter=0.0, max_aspect=1.5, max_extra=0, translate=0.0)
    xy, off = perturbed_polygons(4, 200, params, rng=4)
    ratios = []
    for p in np.split(xy, off[1:-1]):
        s = np.linalg.svd(p - p.mean(0), compute_uv=False)  # a stretched square: singular values ratio = stretch
        ratios.append(s[0] / s[1])
    ratios = np.array(ratios)
    assert ratios.min() >= 1 - 1e-9 and ratios.max() <= 1.5 + 1e-9 and ratios.max() > 1.4


def test_is_simple_against_brute_force():
    rng = np.random.default_rng(5)
    polys = rng.uniform(0, 1, (300, 6, 2))
    # the sampler's simplicity test is geometry.is_simple (the one public implementation)
    fast = geometry.is_simple(polys.reshape(-1, 2), np.arange(301) * 6)
    slow = np.array([brute_simple(p) for p in polys])
    assert fast.any() and (~fast).any()
    np.testing.assert_array_equal(fast, slow)
    bowtie = np.array([[[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]])
    assert not geometry.is_simple(bowtie[0], [0, 4])[0]


def test_samples_respect_min_edge_and_min_turn():
    params = ShapeParams(max_extra=0, min_edge=0.3, min_turn=20.0)
    xy, off = perturbed_polygons(5, 300, params, rng=8)
    for p in np.split(xy, off[1:-1]):
        e = np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)
        assert e.min() >= 0.3 * e.max()
        a, b = p - np.roll(p, 1, axis=0), np.roll(p, -1, axis=0) - p
        turn = np.degrees(np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], np.sum(a * b, axis=1)))
        assert turn.min() > 20.0


def test_angle_jitter_makes_cyclic_polygons():
    # without noise and stretch, jittered corners stay on the circumcircle but the sides become uneven
    params = ShapeParams(
        noise=0.0, angle_jitter=0.3, max_aspect=1.0, max_extra=0, scale_range=(1.0, 1.0), translate=0.0
    )
    xy, off = perturbed_polygons(4, 100, params, rng=9)
    np.testing.assert_allclose(np.linalg.norm(xy, axis=1), 1.0, rtol=1e-12)
    sides = np.array([np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1) for p in np.split(xy, off[1:-1])])
    assert (sides.max(1) / sides.min(1)).max() > 1.5


def test_strong_noise_still_valid_samples():
    ds = generate((6,), per_class=200, params=ShapeParams(noise=0.25), rng=6)
    for p in ds.polygons()[:200]:
        assert shapely.Polygon(p).is_valid and signed_area(p) > 0


def test_subset_and_ragged():
    ds = generate((3, 4), per_class=10, rng=0)
    sub = ds.subset([15, 2])
    assert list(sub.labels) == [4, 3]
    np.testing.assert_array_equal(sub.polygons()[0], ds.polygons()[15])
    np.testing.assert_array_equal(sub.polygons()[1], ds.polygons()[2])
    xy, off = ds.ragged()
    assert off[-1] == len(xy)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(noise=-1),
        dict(max_aspect=0.5),
        dict(max_extra=-1),
        dict(margin=0.6),
        dict(scale_range=(0, 1)),
        dict(min_turn=90),
        dict(angle_jitter=0.5),
        dict(min_edge=1.0),
    ],
)
def test_bad_params(kwargs):
    with pytest.raises(ValueError):
        ShapeParams(**kwargs)


def test_bad_labels():
    with pytest.raises(ValueError):
        generate((2, 3), per_class=3)
    with pytest.raises(ValueError):
        generate((3, 3), per_class=3)


def test_regular_polygon_contains_its_centre():
    p = shapes.regular_polygon(7, 0.2)
    assert Path(p).contains_point((0.0, 0.0)) and signed_area(p) > 0
