"""Hard refinement cases: non-convex and many-vertex cells, slivers and needles, meshes far from the origin.

Properties (docs/design.md#every-cell-refines), all derandomized hypothesis tests (no example database),
so that CI cannot flake:

- every cell refines (nothing kept), the result is valid, every input cell's area is conserved
  to :func:`polyrefine.refinement.area_tolerance`;
- after two uniform steps every descendant has at most 0.75 of its ancestor's diameter;
- a child has at most ``2 n + 4`` vertices (``n``: its parent's count in that step's input);
- thin valid cells (heights 1e-9 .. 1e-7) never give a mesh that ``is_valid`` rejects;
- rotated, scaled and shifted meshes refine like the original (same cell counts, nothing kept).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import polyrefine as pr
from polyrefine import geometry
from polyrefine.refinement import SHRINK, area_tolerance, convex_pieces

SETTINGS = dict(deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow])


class Labels:
    """Labels from a fixed seed (3..9): unrelated to the shape, as a classifier out of its distribution."""

    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)

    def predict(self, polygons):
        return self.rng.integers(3, 10, len(polygons))


def _spread(corners, n_vertices):
    """Add vertices along the edges of a polygon (aligned vertices) up to about n_vertices in all."""
    corners = np.asarray(corners, float)
    k = len(corners)
    extra = max(0, n_vertices - k)
    seg = np.roll(corners, -1, axis=0) - corners
    L = np.hypot(*seg.T)
    per = np.floor(extra * L / L.sum()).astype(int)
    per[np.argsort(-L, kind="stable")[: extra - per.sum()]] += 1
    return np.concatenate([corners[i] + (np.arange(per[i] + 1) / (per[i] + 1))[:, None] * seg[i] for i in range(k)])


def comb(teeth, n_vertices, depth=0.8):
    w = 1.0 / (2 * teeth - 1)
    c = [(0.0, 0.0), (1.0, 0.0)]
    for k in range(teeth - 1, -1, -1):
        x0, x1 = 2 * k * w, min(1.0, (2 * k + 1) * w)
        if k < teeth - 1:
            c.append((x1, 1 - depth))
        c += [(x1, 1.0), (x0, 1.0)]
        if k > 0:
            c.append((x0, 1 - depth))
    return _spread(c, n_vertices)


def u_shape(wall, depth, n_vertices):
    c = [(0, 0), (1, 0), (1, 1), (1 - wall, 1), (1 - wall, 1 - depth), (wall, 1 - depth), (wall, 1), (0, 1)]
    return _spread(c, n_vertices)


def chevron(tip, n_vertices):
    c = [(0, 0), (0.5, tip), (1, 0), (1, 1), (0.5, 1 + tip), (0, 1)]
    return _spread(c, n_vertices)


def star(points, inner, n_vertices, rng):
    t = np.linspace(0, 2 * np.pi, 2 * points, endpoint=False) + 0.1
    r = np.where(np.arange(2 * points) % 2 == 0, 1.0, inner) * rng.uniform(0.9, 1.1, 2 * points)
    return _spread(np.stack([r * np.cos(t), r * np.sin(t)], -1), n_vertices)


def spiral(turns, n_vertices):
    t = np.linspace(0, 2 * np.pi * turns, max(12, n_vertices // 2))
    a = 0.2 + 0.15 * t
    outer = np.stack([(a + 0.12) * np.cos(t), (a + 0.12) * np.sin(t)], -1)
    inner = np.stack([a * np.cos(t), a * np.sin(t)], -1)
    return np.concatenate([outer, inner[::-1]])


def _mirrored(xy):
    """The polygon (bottom edge from (0, 0) to (1, 0)) and its mirror image below it: a conforming 2-cell mesh."""
    mir = xy * [1, -1]
    return pr.PolyMesh.from_polygons([xy, mir[::-1]])


SHAPES = ["comb", "u", "chevron", "star", "spiral"]


def _shape_mesh(kind, n_vertices, seed, mirrored):
    rng = np.random.default_rng(seed)
    if kind == "comb":
        xy = comb(int(rng.integers(2, 13)), n_vertices)
    elif kind == "u":
        xy = u_shape(rng.uniform(0.05, 0.4), rng.uniform(0.3, 0.95), n_vertices)
    elif kind == "chevron":
        xy = chevron(rng.uniform(0.1, 0.6), n_vertices)
    elif kind == "star":
        xy = star(int(rng.integers(3, 18)), rng.uniform(0.2, 0.7), n_vertices, rng)
        mirrored = False
    else:
        xy = spiral(rng.uniform(0.8, 1.6), n_vertices)
        mirrored = False
    return _mirrored(xy) if mirrored else pr.PolyMesh(xy, [np.arange(len(xy))])


def _two_steps(mesh, strategy, order, clf, steps=2):
    d0 = geometry.diameter(mesh.xy, mesh.offsets)
    scale = float(np.abs(mesh.points).max())
    cur, origin = mesh, np.arange(mesh.n_cells)
    for _ in range(steps):
        res = pr.refine(cur, strategy, classifier=clf, order=order, result=True)
        new = res.mesh
        new.is_valid(raise_=True)
        assert not res.kept.any()
        assert (np.diff(new.offsets) <= 2 * np.diff(cur.offsets)[new.parent] + 4).all()
        origin = origin[new.parent]
        cur = new
        per = np.bincount(origin, weights=geometry.perimeter(cur.xy, cur.offsets), minlength=mesh.n_cells)
        err = np.abs(np.bincount(origin, weights=cur.areas, minlength=mesh.n_cells) - mesh.areas)
        assert np.all(err <= area_tolerance(mesh.areas, scale, per))
    return cur, origin, geometry.diameter(cur.xy, cur.offsets) / d0[origin]


@settings(max_examples=30, **SETTINGS)
@given(
    kind=st.sampled_from(SHAPES),
    n_vertices=st.sampled_from([8, 16, 40, 120]),
    seed=st.integers(0, 10_000),
    mirrored=st.booleans(),
    strategy=st.sampled_from(["mp", "cnn-mp", "cnn-rp"]),
    order=st.sampled_from(["sequential", "simultaneous"]),
    random_labels=st.booleans(),
)
def test_nonconvex_cells_always_shrink(kind, n_vertices, seed, mirrored, strategy, order, random_labels):
    mesh = _shape_mesh(kind, n_vertices, seed, mirrored)
    if not mesh.is_valid():
        return  # a random star whose radii made it self-touching
    clf = Labels(seed) if random_labels else "corner"
    _, _, ratio = _two_steps(mesh, strategy, order, clf)
    assert ratio.max() <= 0.75


@pytest.mark.parametrize("strategy", ["mp", "cnn-mp", "cnn-rp"])
def test_comb_refines_into_small_children(strategy):
    """The issue's comb (12 teeth, 200 vertices): one step gives children of at most 0.75 of its diameter."""
    xy = comb(12, 200)
    mesh = pr.PolyMesh(xy, [np.arange(len(xy))])
    res = pr.refine(mesh, strategy, classifier="corner", result=True)
    assert res.fallback[0] and not res.kept[0]
    d = geometry.diameter(res.mesh.xy, res.mesh.offsets)
    assert d.max() <= SHRINK * geometry.diameter(xy, np.array([0, len(xy)]))[0]
    assert res.mesh.n_cells > 24  # at least two children per tooth


def test_convex_pieces_bound_and_cover():
    """Hertel-Mehlhorn: at most 2 r + 1 convex pieces for r reflex vertices; they tile the polygon."""
    rng = np.random.default_rng(0)
    for xy in [comb(12, 300), u_shape(0.2, 0.7, 50), star(9, 0.4, 90, rng), spiral(1.5, 200), chevron(0.3, 30)]:
        pieces = convex_pieces(xy)
        offs = np.r_[0, np.cumsum([len(p) for p in pieces])]
        pxy = np.concatenate([xy[p] for p in pieces])
        assert geometry.is_convex(pxy, offs).all()
        assert geometry.signed_area(pxy, offs).sum() == pytest.approx(geometry.signed_area([xy])[0], rel=1e-12)
        ang = geometry.interior_angles(xy, np.array([0, len(xy)]))
        reflex = int((ang > np.pi + 1e-9).sum())
        assert len(pieces) <= 2 * reflex + 1


# ------------------------------------------------------------------ thin cells
@settings(max_examples=40, **SETTINGS)
@given(
    log_h=st.floats(-9, -7),
    apex=st.floats(-0.5, 2.0),
    shape=st.sampled_from(["triangle", "quad", "needle", "pair"]),
    strategy=st.sampled_from(["mp", "cnn-mp", "cnn-rp"]),
    order=st.sampled_from(["sequential", "simultaneous"]),
    steps=st.integers(1, 3),
)
def test_thin_cells_never_give_an_invalid_mesh(log_h, apex, shape, strategy, order, steps):
    h = 10.0**log_h
    if shape == "triangle":
        mesh = pr.PolyMesh([[0, 0], [1, 0], [apex, h]], [[0, 1, 2]])
    elif shape == "quad":
        mesh = pr.PolyMesh([[0, 0], [1, 0], [1 + apex * 0.1, h], [apex * 0.1, h]], [[0, 1, 2, 3]])
    elif shape == "needle":  # a long needle with a tiny base
        mesh = pr.PolyMesh([[0, 0], [h, 0], [0.5 * h, 1 + apex]], [[0, 1, 2]])
    else:  # a sliver next to a normal triangle
        mesh = pr.PolyMesh([[0, 0], [1, 0], [apex, h], [0.5, -0.5]], [[0, 1, 2], [0, 3, 1]])
    if not mesh.is_valid():
        return
    cur = mesh
    for _ in range(steps):
        res = pr.refine(cur, strategy, classifier="corner", order=order, result=True)
        cur = res.mesh
        assert cur.is_valid(), cur.defects()[:1] if hasattr(cur, "defects") else ""


def test_issue_sliver_example():
    """Two MP steps of a 1e-9 sliver used to give a T-junction the mesh check rejects."""
    m = pr.PolyMesh([[0, 0], [1, 0], [0.5, 1e-9]], [[0, 1, 2]])
    pr.refine(pr.refine(m, "mp"), "mp").is_valid(raise_=True)


# ------------------------------------------------------------------ far from the origin
@settings(max_examples=30, **SETTINGS)
@given(
    angle=st.floats(0, 2 * np.pi),
    log_shift=st.floats(0, 7),
    log_scale=st.floats(-3, 3),
    strategy=st.sampled_from(["mp", "cnn-mp", "cnn-rp"]),
    order=st.sampled_from(["sequential", "simultaneous"]),
    kind=st.sampled_from(["triangles", "nonconvex", "voronoi"]),
)
def test_rotated_shifted_scaled_meshes(angle, log_shift, log_scale, strategy, order, kind):
    base = {
        "triangles": lambda: pr.meshes.triangles(2),
        "nonconvex": lambda: pr.meshes.nonconvex(2),
        "voronoi": lambda: pr.meshes.voronoi(8, rng=3),
    }[kind]()
    R = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    pts = (base.points @ R.T) * 10.0**log_scale + 10.0**log_shift * np.array([1.0, 0.7])
    mesh = pr.PolyMesh(pts, (base.connectivity, base.offsets))
    ref = pr.refine(base, strategy, classifier="corner", order=order)
    cur, _, _ = _two_steps(mesh, strategy, order, "corner", steps=1)
    assert cur.n_cells == ref.n_cells  # refined like the original: no cell kept or split differently


def test_issue_far_triangles_refine_and_conserve_area():
    """8 triangles rotated by 0.9 and shifted by 1e7 used to fall back and stay whole."""
    base = pr.meshes.triangles(2)
    R = np.array([[np.cos(0.9), -np.sin(0.9)], [np.sin(0.9), np.cos(0.9)]])
    mesh = pr.PolyMesh(base.points @ R.T + 1e7, (base.connectivity, base.offsets))
    for strategy in ["mp", "cnn-rp"]:
        cur, origin, ratio = _two_steps(mesh, strategy, "sequential", "corner")
        assert (
            cur.n_cells
            == pr.refine(pr.refine(base, strategy, classifier="corner"), strategy, classifier="corner").n_cells
        )
        total = abs(cur.areas.sum() - mesh.areas.sum())
        # 4 ulps of 1e7 times the children's perimeters bounds it; observed 1.9e-11 relative
        assert total <= area_tolerance(mesh.areas.sum(), 1.2e7, geometry.perimeter(cur.xy, cur.offsets).sum())


@pytest.mark.parametrize("n_vertices, label", [(1000, 5), (3000, 6)])
def test_many_vertex_cells_refine_in_near_linear_work(n_vertices, label):
    """One CNN-MP step of a 1000- / 3000-vertex cell (9.5 s / 107 s before the
    near-linear Algorithm 2 heuristic and fallback; ~0.1 / 0.4 s now, benchmarks/refine.py fallback)
    gives a valid mesh whose children all shrink."""

    class Constant:
        labels = (3, 4, 5, 6)

        def predict(self, polygons):
            return np.full(len(polygons), label)

    xy = comb(12, n_vertices)
    mesh = pr.PolyMesh(xy, [np.arange(len(xy))])
    res = pr.refine(mesh, "cnn-mp", classifier=Constant(), result=True)
    assert res.mesh.is_valid()
    d = geometry.diameter(res.mesh.xy, res.mesh.offsets)
    assert d.max() <= SHRINK * geometry.diameter(xy, np.array([0, len(xy)]))[0]
