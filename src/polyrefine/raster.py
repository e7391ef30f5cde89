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

``symmetric=True`` makes the image a function of the polygon's shape alone, exactly: the normalized
vertices are snapped to a lattice of ``2^-16`` pixel (far above the round-off of any placement, far below
a pixel), where every test is exact, and a pixel whose centre lies on the boundary is inside (the half-open
rule decides such a pixel by the edge's direction). Then a polygon moved by a similarity gives the same
image, and one turned by 90 degrees or mirrored gives that image turned or mirrored, bit for bit (the
classifiers with a canonical pose read them, docs/design.md#rasterization).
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

#: Lattice of the symmetric rasterization: ``2**SNAP_BITS`` points per pixel.
SNAP_BITS = 16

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


def _snap(xy, size):
    """Normalized coordinates on the lattice of ``2^-SNAP_BITS`` pixel, and the integer lattice coordinates
    ``(X, Y)`` in the pixel frame (X along the columns, Y down the rows: ``Y = N - y N``, N the lattice side)."""
    n_side = size << SNAP_BITS
    X = np.rint(xy[:, 0] * n_side).astype(np.int64)
    Yup = np.rint(xy[:, 1] * n_side).astype(np.int64)
    snapped = np.stack([X, Yup], axis=1).astype(np.float64) / n_side  # exact: integers below 2^53 over 2^k
    return snapped, X, n_side - Yup


def _inverse_mod(a, bits):
    """The inverse of odd integers ``a`` modulo ``2^bits`` (Newton's iteration: each step doubles the bits)."""
    m = (1 << bits) - 1
    a = a & m
    x = a.copy()  # a * a = 1 mod 8 for odd a: three bits right
    for _ in range(3):
        x = (x * ((2 - a * x) & m)) & m
    return x


def _on_boundary(X, Y, rag, size):
    """Pixels whose centre lies on a polygon's boundary, ``(polygon, row, column)``, exactly (integer lattice
    coordinates of :func:`_snap`).

    The lattice points of an edge are ``P0 + t (dx, dy) / g`` for ``t = 0..g``, ``g = gcd(dx, dy)``; a pixel
    centre is one whose coordinates are ``half`` modulo ``unit``. One coordinate's step is odd, so the
    congruence fixes ``t`` modulo ``unit``: an edge has at most ``g / unit + 1`` candidates (0 or 1 unless it
    is longer than a pixel in lattice steps), each checked exactly.
    """
    unit = 1 << SNAP_BITS
    half = unit >> 1
    nxt = rag.next
    X0, Y0 = X, Y
    dx, dy = X[nxt] - X0, Y[nxt] - Y0
    g = np.gcd(dx, dy)
    keep = np.flatnonzero(g > 0)  # snapping may merge two vertices: no edge, no centre
    X0, Y0, dx, dy, g = X0[keep], Y0[keep], dx[keep], dy[keep], g[keep]
    sx, sy = dx // g, dy // g
    by_x = (sx & 1) == 1  # else sy is odd (the steps are coprime)
    step = np.where(by_x, sx, sy)
    base = np.where(by_x, X0, Y0)
    t0 = (((half - base) & (unit - 1)) * _inverse_mod(step, SNAP_BITS)) & (unit - 1)
    count = np.where(t0 <= g, (g - t0) // unit + 1, 0)
    cand = Ragged.from_sizes(count)
    e = cand.owner
    t = t0[e] + cand.local * unit
    px, py = X0[e] + t * sx[e], Y0[e] + t * sy[e]
    hit = ((px - half) & (unit - 1) == 0) & ((py - half) & (unit - 1) == 0)
    col, row = (px - half) >> SNAP_BITS, (py - half) >> SNAP_BITS
    hit &= (col >= 0) & (col < size) & (row >= 0) & (row < size)
    return rag.owner[keep[e[hit]]], row[hit], col[hit]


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


def _rasterize_ragged(xy, offsets, size, out, buf, owner, symmetric=False):
    """Rasterize normalized ragged polygons into ``out`` of shape (n, size, size).

    ``buf`` (uint8) and ``owner`` (int32) are scratch arrays of at least
    ``n * (size + 1) * size`` entries, reused across batches so that their
    pages are touched once. ``symmetric``: the module docstring.
    """
    rag = Ragged(offsets, check=False)
    n = rag.n
    if symmetric:
        xy, X, Y = _snap(xy, size)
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
    if symmetric:
        bp, br, bc = _on_boundary(X, Y, rag, size)
        out[bp, br, bc] = 1


def rasterize(polygons, size=64, symmetric=False):
    """Binary images of polygons, one per polygon.

    Parameters
    ----------
    polygons : sequence of array_like of shape (k_i, 2), ndarray of shape (n, k, 2), \
or object with a ``polygons()`` method (e.g. :class:`~polyrefine.mesh.PolyMesh`)
        Simple polygons (either orientation; the even-odd rule ignores it).
    size : int, default 64
        Image side in pixels.
    symmetric : bool, default False
        Snap to the lattice and count boundary centres inside (module docstring): the image is then exactly
        invariant under similarities and equivariant under the square's eight symmetries.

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
        _rasterize_ragged(
            normalize(sub_xy, sub_off), sub_off, size, out[b0:b1], local.buf, local.owner, symmetric=symmetric
        )

    if workers == 1:
        for b0 in starts:
            work(b0)
    else:
        # NumPy releases the GIL inside its array loops, so batches overlap
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(work, starts))
    return out


def rasterize_rows(polygons, size=64, symmetric=False):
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
    symmetric : bool, default False
        As for :func:`rasterize`.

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
    rag = Ragged(offsets, check=False)
    if symmetric:
        xy, X, Y = _snap(xy, size)
    # the crossings of _rasterize_ragged, each toggling its column from row k down
    poly, k, col = _crossings(xy, rag, size)
    words = np.zeros(n * (size + 1), dtype=np.uint64)
    np.bitwise_xor.at(words, poly * (size + 1) + k, np.left_shift(np.uint64(1), col.astype(np.uint64)))
    words = np.bitwise_xor.accumulate(words.reshape(n, size + 1), axis=1)
    if symmetric:
        bp, br, bc = _on_boundary(X, Y, rag, size)
        np.bitwise_or.at(words.reshape(-1), bp * (size + 1) + br, np.left_shift(np.uint64(1), bc.astype(np.uint64)))
    return np.ascontiguousarray(words[:, :size])
