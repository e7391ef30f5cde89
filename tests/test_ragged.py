"""polyrefine.ragged: the derived index arrays against brute-force loops, and the coercer."""

import numpy as np
import pytest

from polyrefine import ragged
from polyrefine.errors import InputError
from polyrefine.mesh import PolyMesh
from polyrefine.ragged import Ragged

SIZES = [3, 0, 5, 1, 4, 3, 0]


def brute(sizes):
    """owner, local, next, prev by explicit loops over segments and entries."""
    owner, local, nxt, prv = [], [], [], []
    start = 0
    for s, k in enumerate(sizes):
        for j in range(k):
            owner.append(s)
            local.append(j)
            nxt.append(start + (j + 1) % k)
            prv.append(start + (j - 1) % k)
        start += k
    return owner, local, nxt, prv


def test_index_arrays_match_brute_force():
    r = Ragged.from_sizes(SIZES)
    owner, local, nxt, prv = brute(SIZES)
    assert r.n == len(SIZES) and r.n_idx == sum(SIZES) and len(r) == r.n
    assert r.offsets.tolist() == [0, 3, 3, 8, 9, 13, 16, 16]
    assert r.sizes.tolist() == SIZES
    assert r.owner.tolist() == owner and r.local.tolist() == local
    assert r.next.tolist() == nxt and r.prev.tolist() == prv
    assert np.array_equal(r.next[r.prev], np.arange(r.n_idx)) and np.array_equal(r.prev[r.next], np.arange(r.n_idx))
    for a in (r.offsets, r.sizes, r.owner, r.local, r.next, r.prev):
        assert not a.flags.writeable
    assert Ragged.from_owner(r.owner, n=r.n) == r


def test_random_layouts_match_brute_force():
    rng = np.random.default_rng(3)
    for _ in range(20):
        sizes = rng.integers(0, 7, rng.integers(0, 12)).tolist()
        r = Ragged.from_sizes(sizes)
        owner, local, nxt, prv = brute(sizes)
        assert (r.owner.tolist(), r.local.tolist(), r.next.tolist(), r.prev.tolist()) == (owner, local, nxt, prv)


def test_sum_and_reduce_per_segment():
    r = Ragged.from_sizes(SIZES)
    v = np.arange(r.n_idx, dtype=float)
    expect_sum = [sum(v[r.offsets[i] : r.offsets[i + 1]]) for i in range(r.n)]
    expect_max = [max(v[r.offsets[i] : r.offsets[i + 1]], default=-1.0) for i in range(r.n)]
    np.testing.assert_array_equal(r.sum(v), expect_sum)
    np.testing.assert_array_equal(r.reduce(np.maximum, v, -1.0), expect_max)
    np.testing.assert_array_equal(r.sum(np.stack([v, 2 * v], 1))[:, 1], 2 * np.array(expect_sum))


def test_take_selects_segments_in_order():
    r = Ragged.from_sizes(SIZES)
    values = np.arange(r.n_idx) * 10
    segs = [4, 0, 4, 1, 2]
    sub, index = r.take(segs)
    assert sub.sizes.tolist() == [SIZES[s] for s in segs]
    expect = np.concatenate([values[r.offsets[s] : r.offsets[s + 1]] for s in segs])
    np.testing.assert_array_equal(values[index], expect)
    empty, index = r.take([])
    assert empty.n == 0 and len(index) == 0


def test_by_size_batches_cover_every_segment_once():
    r = Ragged.from_sizes(SIZES)
    seen = []
    ks = []
    for k, ids, idx in r.by_size():
        ks.append(k)
        assert idx.shape == (len(ids), k)
        for s, row in zip(ids, idx, strict=True):
            assert SIZES[s] == k
            assert row.tolist() == list(range(r.offsets[s], r.offsets[s + 1]))
        seen.extend(ids.tolist())
    assert ks == sorted(set(SIZES)) and sorted(seen) == list(range(len(SIZES)))
    assert list(Ragged.from_sizes([]).by_size()) == []


@pytest.mark.parametrize("offsets, match", [([1, 3], "start at 0"), ([0, 3, 2], "non-decreasing"), ([], "start at 0")])
def test_bad_offsets_raise_input_error(offsets, match):
    with pytest.raises(InputError, match=match):
        Ragged(offsets)
    with pytest.raises(InputError, match="non-negative"):
        Ragged.from_sizes([2, -1])


def test_polygons_coerces_every_accepted_form():
    tri = [[0, 0], [1, 0], [0, 1]]
    quad = [[1, 0], [1, 1], [0, 1], [0, 0]]
    xy, r = ragged.polygons([tri, np.array(quad)])
    assert xy.dtype == np.float64 and xy.shape == (7, 2) and r.offsets.tolist() == [0, 3, 7]
    xy2, r2 = ragged.polygons((xy, r.offsets))
    assert np.array_equal(xy2, xy) and r2 == r
    xy3, r3 = ragged.polygons((xy, r))
    assert r3 is r
    m = PolyMesh([[0, 0], [1, 0], [1, 1], [0, 1]], [[0, 1, 2], [0, 2, 3]])
    xy4, r4 = ragged.polygons(m)
    assert r4 is m.ragged and np.array_equal(xy4, m.xy)
    with pytest.raises(InputError, match="polygon 1"):
        ragged.polygons([tri, [[0, 0, 0]]])
    with pytest.raises(InputError, match="complex"):
        ragged.polygons([np.array(tri) * 1j])
    with pytest.raises(InputError, match="offsets end at 5"):
        ragged.polygons((xy, [0, 3, 5]))
    # the (xy, offsets) argument pair, a same-size (n, k, 2) batch and an object with polygons()
    xy5, r5 = ragged.polygons(xy, r.offsets)
    assert np.array_equal(xy5, xy) and r5 == r
    quads = np.stack([quad, quad[::-1]]).astype(np.float64)
    xy6, r6 = ragged.polygons(quads)
    xy7, r7 = ragged.polygons(list(quads))
    assert np.array_equal(xy6, xy7) and r6 == r7 and r6.offsets.tolist() == [0, 4, 8]

    class Batch:
        def polygons(self):
            return [tri, quad]

    xy8, r8 = ragged.polygons(Batch())
    assert np.array_equal(xy8, xy) and r8 == r


@pytest.mark.parametrize(
    "bad, match",
    [
        ([[[0, 0], [1, 0]]], "polygon 0 has 2 vertices"),
        ([[[0, 0], [1, 0], [0, 1]], [[0, 0], [1, np.inf], [0, 1]]], "polygon 1 has a non-finite"),
        (np.zeros((3, 2, 2)), "k >= 3"),
    ],
)
def test_polygons_check_needs_three_finite_vertices(bad, match):
    ragged.polygons(bad)  # accepted without the check
    with pytest.raises(InputError, match=match):
        ragged.polygons(bad, check=True)
