"""Quality metrics: known values, exact inscribed circles, invariances, batching."""

import numpy as np
import pytest

from polyrefine import PolyMesh, geometry, quality

SQ = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
TRI = np.array([[0, 0], [1, 0], [0.5, np.sqrt(3) / 2]])
L_SHAPE = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
# unit square with a hanging vertex at (0.5, 0): a 180 degree vertex
ALIGNED = np.array([[0, 0], [0.5, 0], [1, 0], [1, 1], [0, 1]], float)


def regular(n, radius=1.0, phase=0.0):
    t = phase + 2 * np.pi * np.arange(n) / n
    return radius * np.c_[np.cos(t), np.sin(t)]


def one(poly):
    """Metrics of a single polygon as a dict of floats."""
    return {k: float(v[0]) for k, v in quality.metrics([poly]).items()}


@pytest.mark.parametrize(
    "poly, expected",
    [
        (SQ, dict(UF=1, CR=np.sqrt(0.5), APR=np.pi / 4, MA=0.5, ER=1, NPD=np.sqrt(0.5))),
        (TRI, dict(UF=1, CR=1 / np.sqrt(3), APR=np.pi * np.sqrt(3) / 9, MA=1 / 3, ER=1, NPD=1)),
        # regular hexagon of side 1: inradius sqrt(3)/2, diameter 2
        (regular(6), dict(UF=1, CR=np.sqrt(3) / 2, APR=np.pi * np.sqrt(3) / 6, MA=2 / 3, ER=1, NPD=0.5)),
        # L-shape: the inscribed circle touches the two outer sides and the reflex vertex (1, 1):
        # centre (r, r), sqrt(2) (1 - r) = r -> r = 2 - sqrt(2); diameter 2 sqrt(2) (corner to corner)
        (
            L_SHAPE,
            dict(
                UF=1, CR=(2 - np.sqrt(2)) / np.sqrt(2), APR=4 * np.pi * 3 / 64, MA=0.5, ER=0.5, NPD=1 / (2 * np.sqrt(2))
            ),
        ),
        # the aligned vertex halves the bottom edge (ER, NPD) but changes neither CR, APR nor MA
        (ALIGNED, dict(UF=1, CR=np.sqrt(0.5), APR=np.pi / 4, MA=0.5, ER=0.5, NPD=0.5 / np.sqrt(2))),
    ],
    ids=["square", "equilateral", "hexagon", "L-shape", "aligned"],
)
def test_known_values(poly, expected):
    got = one(poly)
    assert set(got) == set(quality.METRICS)
    for k, v in expected.items():
        # CR of a non-convex cell comes from shapely, accurate to 1e-7 of the diameter
        assert got[k] == pytest.approx(v, abs=1e-6 if k == "CR" else 1e-12), k


def test_paper_values_rounded():
    sq, tri = one(SQ), one(TRI)
    assert [round(sq[k], 4) for k in ("CR", "APR", "MA", "ER", "NPD")] == [0.7071, 0.7854, 0.5, 1.0, 0.7071]
    assert [round(tri[k], 4) for k in ("CR", "APR", "MA")] == [0.5774, 0.6046, 0.3333]


@pytest.mark.parametrize("n", [3, 4, 5, 7, 8, 12, 24, 25, 40])
def test_regular_polygons(n):
    # 25 and 40 vertices go through shapely's maximum_inscribed_circle, the others are exact
    diam = 2 * np.sin(np.pi * (n // 2) / n)
    got = one(regular(n, radius=3.0, phase=0.3))
    assert got["CR"] == pytest.approx(2 * np.cos(np.pi / n) / diam, abs=1e-6)
    assert got["APR"] == pytest.approx(np.pi / n / np.tan(np.pi / n), abs=1e-12)
    assert got["MA"] == pytest.approx((n - 2) / n, abs=1e-12)
    assert got["ER"] == pytest.approx(1.0, abs=1e-12)
    assert got["NPD"] == pytest.approx(2 * np.sin(np.pi / n) / diam, abs=1e-12)


def test_rectangles_cr():
    # parallel opposite sides: the inscribed radius is half the short side
    for a in (1.0, 1.5, 4.0, 100.0):
        rect = np.array([[0, 0], [a, 0], [a, 1], [0, 1]])
        assert one(rect)["CR"] == pytest.approx(1 / np.hypot(a, 1), rel=1e-12)


def random_convex(rng, k):
    t = np.sort(rng.random(k)) * 2 * np.pi
    r = 1 + 0.5 * rng.random()
    p = np.c_[np.cos(t) * r, np.sin(t) * (0.2 + rng.random())]
    from scipy.spatial import ConvexHull

    return p[ConvexHull(p).vertices] + rng.normal(size=2)  # CCW hull order


def test_inscribed_radius_exact_against_linprog():
    from scipy.optimize import linprog

    rng = np.random.default_rng(1)
    polys = [random_convex(rng, int(rng.integers(3, 15))) for _ in range(40)]
    got = quality.inscribed_radius(polys)
    for p, r in zip(polys, got, strict=True):
        e = np.roll(p, -1, axis=0) - p
        nrm = np.c_[-e[:, 1], e[:, 0]] / np.hypot(e[:, 0], e[:, 1])[:, None]  # inward
        # max r s.t. n_i . x - r >= n_i . p_i
        res = linprog([0, 0, -1], A_ub=np.c_[-nrm, np.ones(len(p))], b_ub=-(nrm * p).sum(1), bounds=[(None, None)] * 3)
        assert res.status == 0
        assert r == pytest.approx(-res.fun, rel=1e-9)


def test_inscribed_radius_exact_agrees_with_shapely():
    rng = np.random.default_rng(2)
    polys = [random_convex(rng, int(rng.integers(3, 20))) for _ in range(200)]
    xy, off = geometry.ragged(polys)
    exact = quality.inscribed_radius(xy, off)
    approx = quality._inradius_shapely(xy, off, np.arange(len(polys)), 1e-7)
    diam = geometry.diameter(xy, off)
    # shapely's circle lies inside the polygon: never larger than the optimum
    assert np.all(approx <= exact + 1e-12 * diam)
    assert np.all(exact - approx <= 1e-6 * diam)


def star(rng, k):
    t = np.sort(rng.random(k)) * 2 * np.pi
    r = 0.3 + rng.random(k)
    return np.c_[r * np.cos(t), r * np.sin(t)]


def test_nonconvex_inscribed_radius_against_grid():
    import shapely

    rng = np.random.default_rng(3)
    for _ in range(5):
        p = star(rng, 9)
        assert not geometry.is_convex([p])[0]
        r = quality.inscribed_radius([p])[0]
        lo, hi = p.min(0), p.max(0)
        step = (hi - lo).max() / 300
        gx, gy = np.meshgrid(np.arange(lo[0], hi[0], step), np.arange(lo[1], hi[1], step))
        g = np.c_[gx.ravel(), gy.ravel()]
        poly = shapely.Polygon(p)
        inside = shapely.contains_xy(poly, g[:, 0], g[:, 1])
        best = shapely.distance(poly.exterior, shapely.points(g[inside])).max()
        # the grid maximum is a lower bound; the optimum is within half a grid diagonal of it
        assert best - 1e-9 <= r <= best + step * np.sqrt(0.5) + 1e-9


def test_invariances():
    rng = np.random.default_rng(4)
    polys = [random_convex(rng, 7), star(rng, 8), L_SHAPE, ALIGNED]
    base = quality.metrics(polys)
    c, s = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s], [s, c]])
    moved = [3.5 * p @ rot.T + [10.0, -7.0] for p in polys]
    shifted = [np.roll(p, 2, axis=0) for p in polys]  # another starting vertex
    for other in (quality.metrics(moved), quality.metrics(shifted)):
        for k in quality.METRICS:
            np.testing.assert_allclose(other[k], base[k], rtol=1e-6, atol=1e-12, err_msg=k)


def test_mesh_batching_and_order():
    rng = np.random.default_rng(5)
    polys = [random_convex(rng, int(rng.integers(3, 12))) for _ in range(60)] + [star(rng, 7) for _ in range(5)]
    m = quality.metrics(polys)
    per_cell = [quality.metrics([p]) for p in polys]
    h = geometry.diameter(*geometry.ragged(polys)).max()
    for k in quality.METRICS:
        single = np.array([d[k][0] for d in per_cell])
        if k == "UF":  # relative to the largest diameter of the whole set
            single = geometry.diameter(*geometry.ragged(polys)) / h
        np.testing.assert_allclose(m[k], single, rtol=1e-9, err_msg=k)
        assert np.all((m[k] >= 0) & (m[k] <= 1)), k
    perm = rng.permutation(len(polys))
    mp = quality.metrics([polys[i] for i in perm])
    for k in quality.METRICS:
        np.testing.assert_allclose(mp[k], m[k][perm], rtol=1e-12, err_msg=k)


def test_polymesh_input_and_uniformity_factor():
    # unit square split into a square [0, .5]^2, a rectangle and an L-shape
    pts = [[0, 0], [0.5, 0], [1, 0], [0, 0.5], [0.5, 0.5], [1, 0.5], [0, 1], [1, 1], [0.5, 1]]
    cells = [[0, 1, 4, 3], [1, 2, 5, 4], [3, 4, 5, 7, 8, 6]]
    mesh = PolyMesh(pts, cells)
    assert mesh.is_valid()
    m = quality.metrics(mesh)
    diam = np.array([np.sqrt(0.5), np.sqrt(0.5), np.hypot(1, 0.5)])
    np.testing.assert_allclose(m["UF"], diam / diam.max(), rtol=1e-12)
    ref = quality.metrics(mesh.polygons())
    for k in quality.METRICS:
        np.testing.assert_array_equal(m[k], ref[k])


def test_summary():
    s = quality.summary({"CR": np.array([0.2, 0.4, 0.9]), "MA": np.array([]), "ER": np.array([1.0, 0.5])})
    assert s["CR"] == pytest.approx({"min": 0.2, "mean": 0.5, "median": 0.4, "max": 0.9})
    assert s["ER"]["median"] == pytest.approx(0.75)
    assert np.isnan(s["MA"]["mean"])


def test_bad_input():
    with pytest.raises(ValueError, match="cell 1 has 2 vertices"):
        quality.metrics([SQ, SQ[:2]])
    assert all(len(v) == 0 for v in quality.metrics([]).values())


def test_certified_and_full_enumeration_agree():
    # the fast path (duality + certificate) and the fallback (every candidate centre) give the same radii
    rng = np.random.default_rng(6)
    polys = [random_convex(rng, int(rng.integers(3, 16))) for _ in range(300)]
    polys += [np.array([[0, 0], [a, 0], [a, 1], [0, 1]]) for a in (1.0, 2.0, 30.0)]
    polys += [regular(n) for n in range(3, 13)]
    polys += [np.array([[0, 0], [0.5, 0], [1, 0], [1, 0.5], [1, 1], [0.5, 1], [0, 1], [0, 0.5]])]
    xy, off = geometry.ragged(polys)
    sizes = np.diff(off)
    fast = quality.inscribed_radius(xy, off)
    full = np.empty(len(polys))
    for k in np.unique(sizes):
        ids = np.flatnonzero(sizes == k)
        full[ids] = quality._inradius_convex_full(xy, off, ids, int(k))
    np.testing.assert_allclose(fast, full, rtol=1e-12, atol=1e-15)
    assert fast[-1] == pytest.approx(0.5, rel=1e-14)
