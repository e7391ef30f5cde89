"""Polygons to binary images (paper section 2, docs/design.md#rasterization).

Each polygon is scaled and translated into the unit box keeping its aspect
ratio (the longest side of its bounding box becomes 1 and the box is centred),
and the centres of a ``size x size`` pixel grid are tested with the even-odd
rule. The same function serves training (:mod:`polyrefine.train`) and
inference (:mod:`polyrefine.classify`), so both see identical images.

Image convention (the only place in polyrefine that uses (row, col)): pixel
``image[r, c]`` has its centre at ``x = (c + 0.5) / size`` and
``y = 1 - (r + 0.5) / size`` in the normalized unit box, i.e. row 0 is the top
of the picture, as in every image library.

Algorithm: scan-line parity, batched over polygons. For every edge the rows
whose centre line it crosses follow from its y-range (half-open rule
``min(y0, y1) <= y_c < max(y0, y1)``, so horizontal edges and vertices on a
scan line are counted consistently). Each crossing toggles every pixel of its
row to the left of it; the toggles are gathered with one ``np.bincount`` per
batch and turned into the image by a cumulative XOR along the rows. The work
is proportional to the number of crossings plus the number of pixels, with no
Python loop per polygon.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from . import ragged
from .errors import InputError
from .ragged import Ragged

__all__ = ["rasterize", "rasterize_rows", "normalize"]

#: Polygons rasterized per internal batch; bounds the temporary memory to
#: about ``_BATCH * size * (size + 1) * 8`` bytes (35 MB at size 64).
_BATCH = 1024


def default_threads():
    """Worker threads: ``POLYREFINE_THREADS`` if set, else the usable CPU count (at most 4)."""
    env = os.environ.get("POLYREFINE_THREADS")
    if env:
        return max(1, int(env))
    try:
        return max(1, min(4, len(os.sched_getaffinity(0))))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, min(4, os.cpu_count() or 1))


def normalize(xy, offsets):
    """Map each polygon into the unit box, keeping its aspect ratio.

    The longest side of the bounding box becomes 1 and the box is centred in
    ``[0, 1]^2``.

    Parameters
    ----------
    xy : ndarray of shape (n_idx, 2)
    offsets : ndarray of shape (n + 1,)

    Returns
    -------
    ndarray of shape (n_idx, 2)
        Normalized coordinates.

    Raises
    ------
    InputError
        If a polygon has a bounding box of zero extent.
    """
    n = len(offsets) - 1
    if n == 0:
        return xy.copy()
    starts = offsets[:-1]
    lo = np.minimum.reduceat(xy, starts, axis=0)
    hi = np.maximum.reduceat(xy, starts, axis=0)
    ext = hi - lo
    longest = ext.max(axis=1)
    if np.any(longest <= 0):
        raise InputError(f"polygon {int(np.argmin(longest))} is degenerate (zero-size bounding box)")
    scale = 1.0 / longest
    shift = 0.5 * (1.0 - ext * scale[:, None]) - lo * scale[:, None]
    owner = Ragged(offsets, check=False).owner
    return xy * scale[owner][:, None] + shift[owner]


def _toggle(buf, flat, owner):
    """XOR 1 into ``buf[flat]`` counting repeated indices (parity of their count).

    Plain fancy assignment keeps one write per repeated index; a scatter of
    entry numbers tells which entries "won", and the losers (rare: two scan
    crossings in the same pixel) are toggled again, level by level.
    """
    while flat.size:
        ar = np.arange(flat.size, dtype=np.int32)
        owner[flat] = ar
        won = owner[flat] == ar
        buf[flat[won]] ^= 1
        flat = flat[~won]


def _crossings(xy, rag, size):
    """Scan-line crossings of normalized polygons: ``(polygon, row k, column)`` per crossing.

    Pixel units: X along columns, Y along rows (row 0 at the top). Vertical scan
    lines through the column centres ``c + 0.5`` with the half-open rule
    ``xlo <= c + 0.5 < xhi`` (vertical edges cross none); a crossing toggles every
    pixel of its column whose centre lies at or below it, rows ``r >= k``, so
    inside = odd number of toggles.
    """
    nxt = rag.next
    X0 = xy[:, 0] * size
    Y0 = (1.0 - xy[:, 1]) * size
    X1 = X0[nxt]
    Y1 = Y0[nxt]
    c0 = np.clip(np.ceil(np.minimum(X0, X1) - 0.5), 0, size).astype(np.int64)
    c1 = np.clip(np.ceil(np.maximum(X0, X1) - 0.5), 0, size).astype(np.int64)
    count = c1 - c0
    crossings = Ragged.from_sizes(count)  # the columns each edge crosses, edge after edge
    edge = crossings.owner
    col = crossings.local + c0[edge]
    # count > 0 implies X1 != X0 for that edge
    yc = Y0[edge] + (col + 0.5 - X0[edge]) * ((Y1 - Y0) / np.where(count > 0, X1 - X0, 1.0))[edge]
    k = np.clip(np.ceil(yc - 0.5), 0, size).astype(np.int64)
    return rag.owner[edge], k, col


def _rasterize_ragged(xy, offsets, size, out, buf, owner):
    """Rasterize normalized ragged polygons into ``out`` of shape (n, size, size).

    ``buf`` (uint8) and ``owner`` (int32) are scratch arrays of at least
    ``n * (size + 1) * size`` entries, reused across batches so that their
    pages are touched once.
    """
    rag = Ragged(offsets, check=False)
    n = rag.n
    poly, k, col = _crossings(xy, rag, size)
    buf = buf[: n * (size + 1) * size]
    buf[:] = 0
    _toggle(buf, (poly * (size + 1) + k) * size + col, owner)
    buf = buf.reshape(n, size + 1, size)[:, :size, :]
    if size % 8 == 0:
        # XOR is bytewise, so eight pixels of a row accumulate at once as one uint64
        np.bitwise_xor.accumulate(buf.view(np.uint64), axis=1, out=out.view(np.uint64))
    else:
        np.bitwise_xor.accumulate(buf, axis=1, out=out)


def rasterize(polygons, size=64):
    """Binary images of polygons, one per polygon.

    Parameters
    ----------
    polygons : sequence of array_like of shape (k_i, 2), ndarray of shape (n, k, 2), \
or object with a ``polygons()`` method (e.g. :class:`~polyrefine.mesh.PolyMesh`)
        Simple polygons (either orientation; the even-odd rule ignores it).
    size : int, default 64
        Image side in pixels.

    Returns
    -------
    ndarray of shape (n, size, size), uint8
        1 where the pixel centre lies inside the polygon, else 0; see the
        module docstring for the (row, col) convention.

    Raises
    ------
    InputError
        On malformed polygons (fewer than 3 vertices, non-finite values, zero
        extent) or ``size < 1``.

    Examples
    --------
    >>> import numpy as np
    >>> from polyrefine.raster import rasterize
    >>> square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    >>> int(rasterize([square], size=8).sum())
    64
    """
    size = int(size)
    if size < 1:
        raise InputError(f"size must be a positive integer, got {size}")
    xy, rag = ragged.polygons(polygons, check=True)
    offsets = rag.offsets
    n = len(offsets) - 1
    out = np.empty((n, size, size), dtype=np.uint8)
    starts = list(range(0, n, _BATCH))
    workers = max(1, min(default_threads(), len(starts)))
    scratch = min(n, _BATCH) * (size + 1) * size
    local = threading.local()

    def work(b0):
        if not hasattr(local, "buf"):
            local.buf = np.empty(scratch, dtype=np.uint8)
            local.owner = np.empty(scratch, dtype=np.int32)
        b1 = min(n, b0 + _BATCH)
        sub_off = offsets[b0 : b1 + 1] - offsets[b0]
        sub_xy = xy[offsets[b0] : offsets[b1]]
        _rasterize_ragged(normalize(sub_xy, sub_off), sub_off, size, out[b0:b1], local.buf, local.owner)

    if workers == 1:
        for b0 in starts:
            work(b0)
    else:
        # NumPy releases the GIL inside its array loops, so batches overlap
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(work, starts))
    return out


def rasterize_rows(polygons, size=64):
    """The images of :func:`rasterize`, bit-packed: one 64-bit word per pixel row.

    Same pixels, same rules (scan-line parity, half-open crossings); the
    toggles are XORed into one word per row (``np.bitwise_xor.at``) and the
    parity accumulates down the rows on ``size + 1`` words per polygon instead
    of ``size * (size + 1)`` bytes, so it is several times faster and a
    classifier that reads bits (:mod:`polyrefine.classify.kernel`) never
    materializes the uint8 images.

    Parameters
    ----------
    polygons : as for :func:`rasterize`
    size : int, default 64
        Image side, at most 64.

    Returns
    -------
    ndarray of shape (n, size), uint64
        Bit ``c`` of ``rows[i, r]`` is ``rasterize(polygons, size)[i, r, c]``.

    Raises
    ------
    InputError
        As :func:`rasterize`, or ``size`` outside 1..64.
    """
    size = int(size)
    if not 1 <= size <= 64:
        raise InputError(f"rasterize_rows needs 1 <= size <= 64, got {size}")
    xy, rag = ragged.polygons(polygons, check=True)
    offsets = rag.offsets
    n = len(offsets) - 1
    if n == 0:
        return np.zeros((0, size), dtype=np.uint64)
    xy = normalize(xy, offsets)
    # the crossings of _rasterize_ragged, each toggling its column from row k down
    poly, k, col = _crossings(xy, Ragged(offsets, check=False), size)
    words = np.zeros(n * (size + 1), dtype=np.uint64)
    np.bitwise_xor.at(words, poly * (size + 1) + k, np.left_shift(np.uint64(1), col.astype(np.uint64)))
    words = np.bitwise_xor.accumulate(words.reshape(n, size + 1), axis=1)
    return np.ascontiguousarray(words[:, :size])
