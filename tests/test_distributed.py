"""polyrefine.distributed on a two-process LocalCluster: partitioned refinement and quality metrics are
exactly the single-process results; reproduce's jobs run on the cluster with the results of job.run()."""

import numpy as np
import pytest

import polyrefine as pr
from polyrefine import distributed, quality
from polyrefine.errors import InputError
from polyrefine.mesh import PolyMesh

pytest.importorskip("distributed", reason="the optional extra 'distributed' (dask[distributed]) is not installed")


@pytest.fixture(scope="module")
def client():
    # processes=True: the workers are separate processes that load their own classifiers by name
    # (start-up measured at 3-7 s on the shared 2-core machine)
    c = distributed.local_cluster(n_workers=2, threads_per_worker=1, processes=True)
    yield c
    c.close()
    c.cluster.close()


def assert_same(a, b):
    """Cell for cell and bitwise the same mesh."""
    assert a.n_cells == b.n_cells and a.n_points == b.n_points
    assert np.array_equal(a.points, b.points)  # bitwise: equal float64 arrays
    assert np.array_equal(a.connectivity, b.connectivity)
    assert np.array_equal(a.offsets, b.offsets)
    assert np.array_equal(a.parent, b.parent)
    assert set(a.cell_data) == set(b.cell_data)
    for k in a.cell_data:
        assert np.array_equal(a.cell_data[k], b.cell_data[k])


def test_morton_blocks_partition_and_are_coherent():
    m = pr.meshes.voronoi(400, rng=3)
    parts = distributed.blocks(m, 4)
    allc = np.concatenate(parts)
    assert sorted(allc.tolist()) == list(range(m.n_cells))
    assert all(np.all(np.diff(p) > 0) for p in parts)
    # spatial coherence: each block's centroids span much less than the unit square
    ext = [np.ptp(m.centroids[p], axis=0).prod() for p in parts]
    assert max(ext) < 0.6
    # Morton order of a 2x2 grid of points: (0,0), (1,0), (0,1), (1,1)
    pts = np.array([[1, 1], [0, 1], [1, 0], [0, 0]], float)
    assert distributed.morton_order(pts).tolist() == [3, 2, 1, 0]
    with pytest.raises(InputError, match="n_blocks"):
        distributed.blocks(m, 0)


@pytest.mark.parametrize("n_blocks", [1, 2, 7])
def test_cnn_rp_equals_single_process(client, n_blocks):
    m = pr.meshes.voronoi(1500, rng=11).with_data(cell_data={"tag": np.arange(1500) % 5})
    ref = pr.refine(m, "cnn-rp", order="simultaneous", result=True)
    got = distributed.refine(m, "cnn-rp", client=client, n_blocks=n_blocks, result=True)
    assert_same(ref.mesh, got.mesh)
    assert np.array_equal(ref.labels, got.labels)
    assert np.array_equal(ref.fallback, got.fallback) and np.array_equal(ref.kept, got.kept)
    assert got.n_classified == ref.n_classified == m.n_cells
    # shared-edge midpoints exist once: the merged mesh is valid and conforming
    assert got.mesh.is_valid()
    assert distributed.refine(m, "cnn-rp", client=client, n_blocks=n_blocks).n_cells == ref.mesh.n_cells


@pytest.mark.parametrize("strategy", ["mp", "cnn-mp", "cnn-rp"])
def test_marked_subset_and_other_strategies(client, strategy):
    m = pr.meshes.voronoi(600, rng=2)
    marked = np.random.default_rng(0).random(m.n_cells) < 0.4  # unmarked neighbours receive midpoints
    ref = pr.refine(m, strategy, marked=marked, classifier="corner", order="simultaneous", result=True)
    got = distributed.refine(m, strategy, client=client, n_blocks=3, marked=marked, classifier="corner", result=True)
    assert_same(ref.mesh, got.mesh)
    assert np.array_equal(ref.labels, got.labels)
    # hanging midpoints were inserted into unmarked cells across block boundaries
    assert np.any(np.diff(got.mesh.offsets)[~marked[got.mesh.parent]] > np.diff(m.offsets)[~marked])


def test_fallback_cells_across_blocks(client):
    """Non-convex cells that need the diagonal-split fallback (private points created in the worker)."""
    m = pr.meshes.paper_meshes()["nonconvex"]
    for strategy in ["mp", "cnn-rp"]:
        ref = pr.refine(m, strategy, classifier="corner", order="simultaneous", center="vertex-mean", result=True)
        assert ref.n_fallback >= 1
        got = distributed.refine(
            m, strategy, client=client, n_blocks=3, classifier="corner", center="vertex-mean", result=True
        )
        assert_same(ref.mesh, got.mesh)
        assert np.array_equal(ref.fallback, got.fallback)


def test_horseshoes_in_several_blocks(client):
    """Fallback parents in different blocks and chunks: interior points come out in the single-process order."""
    cells, pts = [], []
    for i in range(3):
        for j in range(3):
            h = np.array([[0, 0], [4, 0], [4, 4], [3, 4], [3, 1], [1, 1], [1, 4], [0, 4]], float)
            pts.append(h + [5 * i, 5 * j])
            cells.append(np.arange(8) + 8 * (3 * i + j))
    m = PolyMesh(np.concatenate(pts), cells)
    for strategy in ["mp", "cnn-rp"]:
        ref = pr.refine(m, strategy, classifier="corner", order="simultaneous", result=True)
        assert ref.fallback.all()
        got = distributed.refine(m, strategy, client=client, n_blocks=4, classifier="corner", result=True)
        assert_same(ref.mesh, got.mesh)


def test_quality_equals_single_process(client):
    m = pr.refine(pr.meshes.voronoi(800, rng=4), "mp")
    ref = quality.metrics(m)
    got = distributed.quality(m, client=client, n_blocks=5)
    assert list(got) == list(ref)
    for k in ref:
        assert np.array_equal(ref[k], got[k]), k
    # UF is relative to the largest diameter of the whole mesh, not of a block
    assert got["UF"].max() == 1.0 and np.sum(got["UF"] == 1.0) == np.sum(ref["UF"] == 1.0)


def test_run_tasks_runs_reproduce_jobs(client):
    from polyrefine.reproduce.jobs import SequenceJob, Task

    m = pr.meshes.voronoi(60, rng=0)
    tasks = [
        Task(("seq", "mp"), 1.0, SequenceJob(m, "mp", 2, None, "simultaneous")),
        Task(("seq", "cnn-rp"), 5.0, SequenceJob(m, "cnn-rp", 1, "cnn4", "sequential")),
    ]
    out = distributed.run_tasks(tasks, client)
    assert set(out) == {("seq", "mp"), ("seq", "cnn-rp")}
    for t in tasks:
        meshes, costs = out[t.key]
        want, _ = t.job.run()
        assert len(meshes) == len(want)
        for a, b in zip(meshes, want):
            assert_same(a, b)
    assert distributed.run_tasks([], client) == {}


def test_bad_input(client):
    m = pr.meshes.voronoi(50, rng=0)
    with pytest.raises(InputError, match="simultaneous"):
        distributed.refine(m, "cnn-rp", client=client, order="sequential")
    with pytest.raises(InputError, match="name or path"):
        distributed.refine(m, "cnn-rp", client=client, classifier=object())
    with pytest.raises(InputError, match="client"):
        distributed.refine(m, "cnn-rp", client=None)
    with pytest.raises(InputError, match="unknown"):
        distributed.refine(m, "nope", client=client)
    with pytest.raises(InputError, match="client"):
        distributed.quality(m, client=None)


def test_reproduce_jobs_go_to_the_cluster_inside_on_cluster(client, monkeypatch):
    """``reproduce --scheduler``: jobs.execute sends the study's jobs to the Dask client (same results as
    in this process), figures (local=True) stay here."""
    from polyrefine.reproduce import jobs
    from polyrefine.reproduce.jobs import SequenceJob, Task

    m = pr.meshes.voronoi(40, rng=2)
    tasks = [
        Task(("seq", s), c, SequenceJob(m, s, 2, None if s == "mp" else "cnn4", "simultaneous"))
        for s, c in (("mp", 1.0), ("cnn-rp", 4.0))
    ]
    here = jobs.execute(tasks, 1)
    sent = []
    real = distributed.run_tasks
    monkeypatch.setattr(distributed, "run_tasks", lambda t, c, cb=None: sent.append(len(t)) or real(t, c, cb))
    with jobs.on_cluster(client):
        there = jobs.execute(tasks, 1)
        assert jobs.execute(tasks[:1], 1, local=True).keys() == {("seq", "mp")}
    assert sent == [2]  # the local=True call did not go to the cluster
    assert jobs.CLIENT.get() is None
    for key, (meshes, _) in here.items():
        for a, b in zip(meshes, there[key][0]):
            np.testing.assert_array_equal(a.points, b.points)
            np.testing.assert_array_equal(a.connectivity, b.connectivity)
