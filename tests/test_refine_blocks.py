"""The engine's block results and their merge: one block is the refined mesh, and the blocks of a
partition of the cells, each refined on its own sub-mesh, merge into exactly the same mesh."""

import numpy as np
import pytest

import polyrefine as pr
from polyrefine import distributed
from polyrefine.mesh import PolyMesh
from polyrefine.refinement import STRATEGIES, BlockResult, engine, merge_blocks


def horseshoes(k=3):
    cells, pts = [], []
    for i in range(k):
        for j in range(k):
            h = np.array([[0, 0], [4, 0], [4, 4], [3, 4], [3, 1], [1, 1], [1, 4], [0, 4]], float)
            pts.append(h + [5 * i, 5 * j])
            cells.append(np.arange(8) + 8 * (k * i + j))
    return PolyMesh(np.concatenate(pts), cells)


def block_of(mesh, strategy, order, classifier="corner"):
    strategy = pr.refinement.get_strategy(strategy)
    mask = np.ones(mesh.n_cells, dtype=bool)
    clf = pr.classify.resolve(classifier) if strategy.needs_classifier else None
    labels, ranking, labeler = engine.classify_cells(mesh, mask, strategy, clf)
    return engine.run_engine(mesh, strategy, mask, labels, labeler, order, "area", STRATEGIES["mp"], ranking=ranking)


def assert_same(a, b):
    assert np.array_equal(a.points, b.points)
    assert np.array_equal(a.connectivity, b.connectivity)
    assert np.array_equal(a.offsets, b.offsets)
    assert np.array_equal(a.parent, b.parent)


MESHES = {
    "voronoi": lambda: pr.meshes.voronoi(120, rng=3),
    "voronoi600": lambda: pr.meshes.voronoi(600, rng=5),  # cells the guard rebuilds under cnn4 and cnn4-ranked
    # rebuilt cells of one creation key with different first labels in different blocks (cnn4-ranked): the
    # merge orders them by the first label too, as one engine does
    "voronoi1500": lambda: pr.meshes.voronoi(1500, rng=11),
    "nonconvex": lambda: pr.meshes.paper_meshes()["nonconvex"],
    "horseshoes": horseshoes,
}


@pytest.mark.parametrize("name", sorted(MESHES))
@pytest.mark.parametrize("order", ["sequential", "simultaneous"])
@pytest.mark.parametrize("strategy", ["mp", "cnn-mp", "cnn-rp"])
def test_creation_keys_sort_one_block_in_creation_order(name, order, strategy):
    """The creation keys (then the first label and the owner) of a block's interior points are non-decreasing:
    sorting by them, as the merge of several blocks does, is the engine's own creation order."""
    blk = block_of(MESHES[name](), strategy, order)
    assert isinstance(blk, BlockResult)
    assert len(blk.interior) == len(blk.interior_owner) == len(blk.interior_batch) > 0
    b = blk.interior_batch
    l0 = blk.interior_l0
    assert len(l0) == len(b)
    perm = np.lexsort((blk.interior_owner, l0, b[:, 3], b[:, 2], b[:, 1], b[:, 0]))
    assert np.array_equal(perm, np.arange(len(perm)))
    # interior keys run over the block's interior points, each point used
    mesh = MESHES[name]()
    first = mesh.n_points + 4 * mesh.n_edges
    inner = np.unique(blk.keys[blk.keys >= first]) - first
    assert np.array_equal(inner, np.arange(len(blk.interior)))


@pytest.mark.parametrize("name", sorted(MESHES))
@pytest.mark.parametrize(
    "strategy,classifier", [("mp", None), ("cnn-rp", "corner"), ("cnn-rp", "cnn4-ranked"), ("cnn-mp", "cnn4")]
)
def test_partition_merges_into_the_single_process_mesh(name, strategy, classifier):
    """Blocks of a partition (refined on their own sub-meshes, translated to the whole mesh's keys)
    merge into the mesh of one process, in any order of the blocks (the guard's rebuilt cells too)."""
    mesh = MESHES[name]()
    ref = pr.refine(mesh, strategy, classifier=classifier, order="simultaneous", result=True)
    mask = np.ones(mesh.n_cells, dtype=bool)
    scale = engine.mesh_scale(mesh)
    strat = pr.refinement.get_strategy(strategy)
    parts = distributed.blocks(mesh, 4)
    outs = [
        distributed._refine_block(distributed._block_payload(mesh, c, mask, strat, classifier, "area", scale))[0]
        for c in parts
    ]
    for blocks in (outs, outs[::-1]):
        got = merge_blocks(mesh, blocks)
        assert_same(ref.mesh, got.mesh)
        assert np.array_equal(ref.labels, got.labels)
        assert np.array_equal(ref.fallback, got.fallback) and np.array_equal(ref.kept, got.kept)
    np.testing.assert_array_equal(ref.guarded, got.guarded)
    if name == "voronoi600" and classifier in ("cnn4", "cnn4-ranked"):
        assert ref.guarded.sum() >= 5
    if name == "horseshoes":
        assert ref.fallback.all()  # the private points of the fallback come from several blocks
