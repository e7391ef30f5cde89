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


def _d4(poly, t):
    """The cell turned by t x 90 degrees counter-clockwise, mirrored (x -> -x) first for t >= 4."""
    q = np.array(poly, float)
    if t >= 4:
        q[:, 0] = -q[:, 0]
    for _ in range(t % 4):
        q = np.stack([-q[:, 1], q[:, 0]], axis=1)
    return q


def _d4_image(im, t):
    """The image of ``_d4(poly, t)`` from the image of ``poly`` (row 0 at the top)."""
    if t >= 4:
        im = im[..., ::-1]
    return np.rot90(im, t % 4, axes=(-2, -1))


def _structured_cells():
    """Cells with edges through pixel centres or vertices on them once normalized: the triangles of a square
    split by its diagonals, squares, a regular hexagon, a 2:1 rectangle, lattice polygons; and Voronoi cells."""
    import polyrefine as pr

    s3 = np.sqrt(3.0)
    cells = [
        np.array([[0, 0], [1, 0], [0, 1.0]]),
        np.array([[0, 0], [1, 0], [0.5, 0.5]]),
        np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]),
        np.array([[0, 0], [2, 0], [3, s3], [2, 2 * s3], [0, 2 * s3], [-1, s3]]),
        np.array([[0, 0], [2, 0], [2, 1], [0, 1.0]]),
        np.array([[0, 0], [3, 0], [3, 1], [1, 3], [0, 2.0]]) / 3,
        np.array([[0, 0], [4, 1], [5, 5], [1, 3.0]]),
    ]
    cells += pr.meshes.triangles(3).polygons()[:12] + pr.meshes.voronoi(40, rng=2).polygons()
    return cells


def test_symmetric_images_follow_the_squares_symmetries_and_similarities_exactly():
    """symmetric=True: the image of a turned or mirrored cell is the turned or mirrored image, and a cell
    moved by a similarity (scale 1e-6..1e6, shift up to 1e7 of its size) has the same image, bit for bit;
    the plain rule misses on the structured cells (so the test can fail)."""
    cells = _structured_cells()
    for symmetric in (True, False):
        base = rasterize(cells, symmetric=symmetric)
        miss = 0
        for t in range(8):
            got = rasterize([_d4(c, t) for c in cells], symmetric=symmetric)
            miss += int(np.sum(np.any(got != _d4_image(base, t), axis=(1, 2))))
        for scale, shift in ((1e-6, 0.3), (1e6, -2e5), (np.pi, 1e7), (1e-3, 1e4 * np.e)):
            got = rasterize([scale * c + shift for c in cells], symmetric=symmetric)
            miss += int(np.sum(np.any(got != base, axis=(1, 2))))
        if symmetric:
            assert miss == 0
        else:
            assert miss > 0


def test_symmetric_rule_counts_boundary_centres_inside_and_matches_the_rows():
    """The right triangle x + y <= 1 covers the centres with c <= r, its hypotenuse's included: n (n + 1) / 2;
    every pixel where the plain and symmetric images differ has its centre within 2^-16 pixel of an edge;
    rasterize_rows gives the same bits."""
    for n in (8, 13, 64):
        im = rasterize([np.array([[0, 0], [1, 0], [0, 1.0]])], size=n, symmetric=True)[0]
        assert im.sum() == n * (n + 1) // 2
    cells = _structured_cells()
    sym, plain = rasterize(cells, symmetric=True), rasterize(cells)
    xy, rag = ragged.polygons(cells, check=True)
    norm = normalize(xy, rag.offsets)
    centres = pixel_centres(64)
    for i in np.flatnonzero(np.any(sym != plain, axis=(1, 2))):
        p = norm[rag.offsets[i] : rag.offsets[i + 1]]
        a, b = p, np.roll(p, -1, axis=0)
        for k in np.flatnonzero((sym[i] != plain[i]).ravel()):
            q = centres[k]
            t = np.clip(np.sum((q - a) * (b - a), axis=1) / np.sum((b - a) ** 2, axis=1), 0, 1)
            dist = np.min(np.linalg.norm(a + t[:, None] * (b - a) - q, axis=1)) * 64
            assert dist < 2.0**-15
    rows = raster.rasterize_rows(cells, symmetric=True)
    bits = ((rows[:, :, None] >> np.arange(64, dtype=np.uint64)) & np.uint64(1)).astype(np.uint8)
    np.testing.assert_array_equal(bits, sym)


def _exact_closed_image(poly, size):
    """Independent reference of symmetric=True: vertices snapped to the 2^-16-pixel lattice, every pixel centre
    tested in integers: on an edge (zero cross product, inside the edge's box) or inside by even-odd."""
    xy, rag = ragged.polygons([poly], check=True)
    p = normalize(xy, rag.offsets)
    n_side = size * 2**raster.SNAP_BITS
    P = [(int(round(x * n_side)), int(round(y * n_side))) for x, y in p]
    half, unit = 2 ** (raster.SNAP_BITS - 1), 2**raster.SNAP_BITS
    im = np.zeros((size, size), dtype=np.uint8)
    for r in range(size):
        for c in range(size):
            qx, qy = c * unit + half, n_side - (r * unit + half)
            inside = on = False
            for (ax, ay), (bx, by) in zip(P, P[1:] + P[:1]):
                if (bx - ax) * (qy - ay) - (by - ay) * (qx - ax) == 0 and min(ax, bx) <= qx <= max(ax, bx):
                    if min(ay, by) <= qy <= max(ay, by):
                        on = True
                if (ay > qy) != (by > qy):  # half-open crossing of the horizontal ray to the right
                    x_cross = Fraction(bx - ax) * (qy - ay) / (by - ay) + ax
                    if x_cross > qx:
                        inside = not inside
            im[r, c] = on or inside
    return im


def test_symmetric_rule_matches_an_exact_integer_reference():
    cells = _structured_cells()[:7] + _structured_cells()[-3:]
    rng = np.random.default_rng(5)
    cells.append(regular(7, 0.2) + rng.normal(0, 0.05, (7, 2)))
    got = rasterize(cells, size=16, symmetric=True)
    for c, im in zip(cells, got):
        np.testing.assert_array_equal(im, _exact_closed_image(c, 16))
