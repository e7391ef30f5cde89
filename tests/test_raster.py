from fractions import Fraction

import numpy as np
import pytest
from matplotlib.path import Path

from polyrefine import ragged, raster
from polyrefine.raster import normalize, rasterize


def regular(n, angle=0.0, radius=1.0, center=(0.0, 0.0)):
    t = angle + 2 * np.pi * np.arange(n) / n
    return np.c_[center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)]


def pixel_centres(size):
    c = (np.arange(size) + 0.5) / size
    X, Y = np.meshgrid(c, 1.0 - c)
    return np.c_[X.ravel(), Y.ravel()]


def reference_image(poly, size):
    """Independent even-odd test of every pixel centre (matplotlib)."""
    xy, rag = ragged.polygons([poly], check=True)
    off = rag.offsets
    return Path(normalize(xy, off)).contains_points(pixel_centres(size)).reshape(size, size).astype(np.uint8)


def test_square_fills_every_pixel():
    sq = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.0]])
    img = rasterize([sq])
    assert img.shape == (1, 64, 64) and img.dtype == np.uint8
    assert img.sum() == 64 * 64


def test_rectangle_two_to_one_is_centred():
    # height 1/2 centred: rows whose centre (r + 1/2)/64 lies in (1/4, 3/4) -> r = 16..47
    rect = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])
    img = rasterize([rect])[0]
    assert img.sum() == 32 * 64
    assert np.all(img[16:48] == 1) and img[:16].sum() == 0 and img[48:].sum() == 0


def test_isoceles_triangle_exact_count():
    # vertices (0,0), (1,0), (1/2,1): no pixel centre lies on an edge, exact count with rationals
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 1.0]])
    size = 64
    expected = 0
    for rb in range(size):  # row counted from the bottom
        y = Fraction(2 * rb + 1, 2 * size)
        for c in range(size):
            x = Fraction(2 * c + 1, 2 * size)
            expected += (y / 2 < x < 1 - y / 2) and y < 1
    img = rasterize([tri])[0]
    assert img.sum() == expected == 2048
    # apex at the top: the top row holds the fewest pixels, the bottom row the most
    assert img[0].sum() < img[-1].sum()


def test_rotated_hexagon_matches_independent_even_odd():
    rng = np.random.default_rng(1)
    for angle in rng.uniform(0, 2 * np.pi, 8):
        hexagon = regular(6, angle)
        np.testing.assert_array_equal(rasterize([hexagon])[0], reference_image(hexagon, 64))
    # a hexagon with a vertex on top fills the box horizontally to sqrt(3)/2
    img = rasterize([regular(6, np.pi / 2)])[0]
    area = 3 * np.sqrt(3) / 2 / 4  # regular hexagon of circumradius 1 scaled by 1/2 (height 2 -> 1)
    assert abs(img.sum() / 64**2 - area) < 4 * 4 * 64 / 64**2


def test_random_polygons_match_reference_and_non_convex():
    rng = np.random.default_rng(2)
    polys = []
    for _ in range(60):
        k = rng.integers(4, 13)
        t = np.sort(rng.uniform(0, 2 * np.pi, k))
        r = rng.uniform(0.3, 1.0, k)  # star-shaped, usually non-convex
        polys.append(np.c_[r * np.cos(t), r * np.sin(t)])
    imgs = rasterize(polys, size=32)
    for p, img in zip(polys, imgs, strict=True):
        np.testing.assert_array_equal(img, reference_image(p, 32))


def test_invariance_translation_scale_orientation_start():
    rng = np.random.default_rng(3)
    p = regular(5, 0.3) + rng.normal(0, 0.05, (5, 2))
    base = rasterize([p])[0]
    # power-of-two scale and dyadic shift are exact in floating point
    np.testing.assert_array_equal(rasterize([4.0 * p + [3.25, -7.5]])[0], base)
    np.testing.assert_array_equal(rasterize([p[::-1]])[0], base)  # clockwise
    np.testing.assert_array_equal(rasterize([np.roll(p, 2, axis=0)])[0], base)
    # a general scale and shift may flip pixels whose centre is within round-off of an edge
    moved = rasterize([1e3 * np.pi * p + [1e4, -5e3]])[0]
    assert np.sum(moved != base) <= 2


def test_aligned_vertices_do_not_change_the_image():
    rng = np.random.default_rng(4)
    diffs = 0
    for _ in range(50):
        p = regular(rng.integers(3, 7), rng.uniform(0, 6.3), rng.uniform(0.1, 10))
        t = rng.uniform(0.1, 0.9)
        with_node = np.insert(p, 1, (1 - t) * p[0] + t * p[1], axis=0)
        diffs += np.sum(rasterize([p])[0] != rasterize([with_node])[0])
    assert diffs <= 2  # only round-off at pixel centres on an edge


def test_batches_threads_and_input_forms_agree(monkeypatch):
    rng = np.random.default_rng(5)
    polys = [
        regular(int(k), a, s)
        for k, a, s in zip(rng.integers(3, 12, 300), rng.uniform(0, 6, 300), rng.uniform(0.1, 5, 300), strict=True)
    ]
    monkeypatch.setattr(raster, "_BATCH", 64)
    monkeypatch.setenv("POLYREFINE_THREADS", "2")
    many = rasterize(polys, size=16)
    monkeypatch.setenv("POLYREFINE_THREADS", "1")
    one_by_one = np.concatenate([rasterize([p], size=16) for p in polys])
    np.testing.assert_array_equal(many, one_by_one)
    np.testing.assert_array_equal(rasterize(ragged.polygons(polys), size=16), many)

    class Mesh:
        def polygons(self):
            return polys

    np.testing.assert_array_equal(rasterize(Mesh(), size=16), many)

    from polyrefine import PolyMesh

    pts = np.array([[0, 0], [1, 0], [2, 0], [2, 1], [1, 1], [0, 1]], dtype=float)
    mesh = PolyMesh(pts, [[0, 1, 4, 5], [1, 2, 3], [1, 3, 4]])
    np.testing.assert_array_equal(rasterize(mesh, size=16), rasterize(mesh.polygons(), size=16))
    same_k = np.stack([regular(6, a) for a in (0.1, 0.2)])
    np.testing.assert_array_equal(rasterize(same_k), rasterize(list(same_k)))


def test_odd_sizes_and_empty():
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 1.0]])
    img = rasterize([tri], size=7)[0]
    np.testing.assert_array_equal(img, reference_image(tri, 7))
    assert rasterize([], size=8).shape == (0, 8, 8)


@pytest.mark.parametrize(
    "bad",
    [
        [np.zeros((2, 2))],
        [np.zeros((4, 3))],
        [np.array([[0.0, 0.0], [1.0, np.nan], [0.0, 1.0]])],
        [np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]])],
    ],
)
def test_bad_input_raises(bad):
    with pytest.raises(ValueError):
        rasterize(bad)


def test_bad_size_raises():
    with pytest.raises(ValueError, match="size"):
        rasterize([regular(3)], size=0)
