"""The community's real polygonal meshes (../shared/meshes/real) through every strategy x order, two steps.

Every step must give a valid mesh (``is_valid``), conserve the area of
every input cell, and after two uniform steps every descendant has at most
0.75 of its ancestor's diameter (docs/design.md#shrink-rule); a child never has
more than ``2 n + 4`` vertices, ``n`` being its parent's vertex count in the
step's input mesh (P* may hold one more point per edge in sequential order),
and no cell has more than ``n_input + 8`` after two steps (docs/design.md#child-vertex-counts).

The files are third-party data read from ``../shared`` (never copied into
the repository); the module is skipped only when that folder is absent.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import polyrefine as pr
from polyrefine import geometry, io

# ../shared relative to the repository root (CI's layout); POLYREFINE_REAL_MESHES overrides it for a checkout elsewhere
REAL = Path(
    os.environ.get("POLYREFINE_REAL_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes" / "real")
)
FILES = sorted(REAL.glob("*.npz")) if REAL.is_dir() else []

pytestmark = pytest.mark.skipif(not FILES, reason=f"real-mesh folder {REAL} absent (it lives in ../shared)")

# sequential order on the meshes above LARGE cells (hexa1_2, non_conforming_3, jenga3, star3) runs with cnn-rp only,
# simultaneous order with every strategy (CI time: the module stays near a minute on 2 cores)
LARGE = 400


@pytest.fixture(scope="module")
def meshes():
    return {f.stem: io.read(f) for f in FILES}


@pytest.fixture(scope="module")
def cnn4():
    return pr.classify.resolve("cnn4")


def _step(mesh, strategy, order, clf):
    res = pr.refine(mesh, strategy, classifier=clf, order=order, validate=False, result=True)
    new = res.mesh
    new.is_valid(raise_=True, allow_holes=True)
    return res, new


def _area_tol(mesh):
    """docs/design.md#area-tolerance: 1e-12 relative, or the coordinates' resolution times the perimeter."""
    scale = float(np.abs(mesh.points).max())
    per = geometry.perimeter(mesh.xy, mesh.offsets)
    return np.maximum(1e-12 * mesh.areas, 8 * np.finfo(float).eps * scale * per)


@pytest.mark.parametrize("order", ["sequential", "simultaneous"])
@pytest.mark.parametrize("strategy", ["mp", "cnn-mp", "cnn-rp"])
@pytest.mark.parametrize("name", [f.stem for f in FILES])
def test_two_steps(meshes, cnn4, name, strategy, order):
    mesh = meshes[name]
    if order == "sequential" and mesh.n_cells > LARGE and strategy != "cnn-rp":
        pytest.skip(f"{name}: {mesh.n_cells} cells; sequential order is covered by cnn-rp on it (CI time)")
    d0 = geometry.diameter(mesh.xy, mesh.offsets)
    n_in = int(np.diff(mesh.offsets).max())
    tol = _area_tol(mesh)
    cur, origin = mesh, np.arange(mesh.n_cells)
    for _ in range(2):
        res, new = _step(cur, strategy, order, cnn4)
        # docs/design.md#child-vertex-counts: a child has at most 2 n + 4 vertices, n its parent's count in this step's input
        n_par = np.diff(cur.offsets)[new.parent]
        assert (np.diff(new.offsets) <= 2 * n_par + 4).all()
        assert not res.kept.any(), f"{name}: cells left unrefined {np.flatnonzero(res.kept)[:10]}"
        origin = origin[new.parent]
        cur = new
        areas = np.bincount(origin, weights=cur.areas, minlength=mesh.n_cells)
        err = np.abs(areas - mesh.areas)
        assert np.all(err <= tol), (
            f"{name}: area of cell {err.argmax()} off by {err.max():.3g} (tolerance {tol[err.argmax()]:.3g})"
        )
    ratio = geometry.diameter(cur.xy, cur.offsets) / d0[origin]
    assert ratio.max() <= 0.75, f"{name} {strategy} {order}: a descendant keeps {ratio.max():.3f} of its diameter"
    assert int(np.diff(cur.offsets).max()) <= n_in + 8
