"""The paper's CNN evaluated by NumPy + BLAS, with the first block as a lookup table.

The shipped graphs (``polyrefine.train`` exports them) are, in order::

    uint8 images (n, S, S) -> float
    5 x [Conv3x3 (pad 1, BatchNorm folded in) -> ReLU -> MaxPool 2x2]
    Conv3x3 -> ReLU -> Flatten -> Gemm -> Softmax

This module reads their weights straight from the ``.onnx`` file (a minimal
protobuf reader: the ``onnx`` package is only a training dependency) and
evaluates the same function in float32 with exact reformulations:

1. **First block = a table.** The input is binary, so the first block's two
   outputs at a pooled pixel are a function of the 4x4 binary input patch
   under it (zero padding included): ``table[code]`` with the 16-bit code
   ``sum(patch[r, c] << (4 r + c))`` holds conv + bias + ReLU + max-pool for
   every one of the 65536 patches (built once per model in milliseconds).
   The codes come from uint8 images (:func:`patch_codes`) or, eight at a
   time, from bit-packed rows (:func:`row_codes` of
   :func:`polyrefine.raster.rasterize_rows`).
2. **Pooled blocks as one GEMM.** A 2x2 pooling window of conv outputs reads
   a 4x4xC input patch; one GEMM of a (4 C_out, 16 C) matrix with the patches
   gives the four conv outputs of every window, and bias + ReLU after the max
   equals max-pool after ReLU (one bias per window, ReLU monotone). The maps
   are stored channel-first and split by row and column parity (the
   "phase layout" of :func:`_windows`), so each row of the patch matrix is
   one contiguous slice and the GEMM output rows are contiguous maps.
3. **The small last blocks as dense matrices.** At S / 16 = 4 the fifth
   convolution is a (256, 512) linear map of the whole 4x4x16 input, and at
   S / 32 = 2 the sixth a (128, 256) one: one efficient GEMM each.

The result equals the ONNX Runtime graph to float32 round-off (the sums run
in another order; about 3e-6 in probability for the shipped models).
"""

from __future__ import annotations

import numpy as np
from scipy.special import softmax

from ..errors import ModelError

__all__ = ["read_onnx", "CNNKernel", "first_block_table", "patch_codes", "row_codes"]

#: op types of the graph polyrefine.train exports, for 6 conv blocks
_EXPECTED_OPS = (
    ["Constant", "Unsqueeze", "Cast"] + ["Conv", "Relu", "MaxPool"] * 5 + ["Conv", "Relu", "Flatten", "Gemm", "Softmax"]
)
#: the ops torch 2.13 exports for :class:`polyrefine.train.Canonical` (between Cast and the first Conv)
_CANONICAL_OPS = (
    ["Shape", "Constant", "Gather", "Constant", "Unsqueeze", "Constant", "Concat", "Reshape", "MatMul"]
    + ["Constant"] * 4
    + ["Slice"]
    + ["Constant"] * 4
    + [
        "Slice",
        "ReduceMax",
        "Equal",
        "Shape",
        "ConstantOfShape",
        "Where",
        "ArgMax",
        "Gather",
        "GatherElements",
        "Constant",
        "Unsqueeze",
        "Constant",
        "Constant",
        "Constant",
        "Concat",
        "Reshape",
    ]
)


# --------------------------------------------------------------------------- protobuf


def _varint(buf, i):
    shift = result = 0
    while True:
        b = buf[i]
        i += 1
        result |= (b & 0x7F) << shift
        if b < 0x80:
            return result, i
        shift += 7


def _fields(buf):
    """(field number, wire type, value) of one protobuf message; value is int or bytes."""
    i, n = 0, len(buf)
    while i < n:
        key, i = _varint(buf, i)
        field, wire = key >> 3, key & 7
        if wire == 0:
            val, i = _varint(buf, i)
        elif wire == 1:
            val, i = buf[i : i + 8], i + 8
        elif wire == 2:
            size, i = _varint(buf, i)
            val, i = buf[i : i + size], i + size
        elif wire == 5:
            val, i = buf[i : i + 4], i + 4
        else:
            raise ModelError(f"unsupported protobuf wire type {wire}")
        yield field, wire, val


def _ints(wire, val):
    """A repeated int64 field entry, packed (wire 2) or not."""
    if wire == 0:
        return [val]
    out, i = [], 0
    while i < len(val):
        v, i = _varint(val, i)
        out.append(v)
    return out


def _tensor(buf):
    dims, dtype, raw, floats, name = [], None, None, [], None
    for f, w, v in _fields(buf):
        if f == 1:
            dims += _ints(w, v)
        elif f == 2:
            dtype = v
        elif f == 4:
            floats.append(np.frombuffer(v, dtype="<f4"))
        elif f == 8:
            name = bytes(v).decode()
        elif f == 9:
            raw = v
    if dtype == 7 and raw is not None:  # INT64 (the canonical layer's permutations)
        return name, np.frombuffer(raw, dtype="<i8").astype(np.int64).reshape(dims)
    if dtype != 1:  # FLOAT
        return name, None
    data = np.frombuffer(raw, dtype="<f4") if raw is not None else np.concatenate(floats or [np.zeros(0, "<f4")])
    return name, data.astype(np.float32).reshape(dims)


def _attribute(buf):
    name, value = None, None
    for f, w, v in _fields(buf):
        if f == 1:
            name = bytes(v).decode()
        elif f == 2:
            value = float(np.frombuffer(v, dtype="<f4")[0])
        elif f == 3:
            value = v - (1 << 64) if v >= 1 << 63 else v
        elif f == 8:
            value = (value or []) + _ints(w, v)
    return name, value


def read_onnx(path):
    """Nodes and float initializers of an ONNX model, without the ``onnx`` package.

    Returns
    -------
    nodes : list of (op_type, inputs, attributes)
    weights : dict name -> ndarray (float32; int64 for INT64 tensors)

    Raises
    ------
    ModelError
        If the file is not a readable ONNX protobuf.
    """
    try:
        return _read_onnx(path)
    except (IndexError, ValueError, UnicodeDecodeError, TypeError) as exc:
        if isinstance(exc, ModelError):
            raise
        raise ModelError(f"{path} is not a readable ONNX model: {type(exc).__name__}: {exc}") from None


def _read_onnx(path):
    with open(path, "rb") as f:
        model = f.read()
    graph = next((v for f, w, v in _fields(model) if f == 7), None)
    if graph is None:
        raise ModelError(f"{path} holds no ONNX graph")
    nodes, weights = [], {}
    for f, _w, v in _fields(graph):
        if f == 1:
            inputs, op, attrs = [], None, {}
            for nf, _nw, nv in _fields(v):
                if nf == 1:
                    inputs.append(bytes(nv).decode())
                elif nf == 4:
                    op = bytes(nv).decode()
                elif nf == 5:
                    k, a = _attribute(nv)
                    attrs[k] = a
            nodes.append((op, inputs, attrs))
        elif f == 5:
            name, arr = _tensor(v)
            if arr is not None:
                weights[name] = arr
    return nodes, weights


def d4_permutations(size):
    """(8, size * size) pixel permutations of the square's symmetries, as :class:`polyrefine.train.Canonical` builds them.

    Transform ``t`` maps an image ``x`` to ``x.flat[perm[t]]``, which is
    ``np.rot90(x if t < 4 else x.T, t % 4)``.
    """
    idx = np.arange(size * size).reshape(size, size)
    return np.stack([np.rot90(idx if t < 4 else idx.T, t % 4).reshape(-1) for t in range(8)])


def _canonical_weights(path, nodes, weights, size):
    """The (size^2, 16) key matrix of the canonical-pose layer, checked against the transforms it assumes."""
    matmul = next(i for op, i, _ in nodes if op == "MatMul")
    gather = [i for op, i, _ in nodes if op == "Gather"]
    keys = weights.get(matmul[1])
    perm = weights.get(gather[-1][0]) if gather else None
    if keys is None or keys.shape != (size * size, 16) or perm is None or perm.shape != (8, size * size):
        raise ModelError(f"{path}: canonical-pose layer without its key matrix and permutations")
    if not np.array_equal(perm, d4_permutations(size)):
        raise ModelError(f"{path}: canonical-pose permutations are not the square's eight symmetries")
    if not np.array_equal(keys, np.round(keys)) or keys.min() < 0 or keys.max() >= 2**11:
        raise ModelError(f"{path}: canonical-pose keys are not integers below 2**11 (exact float32 sums)")
    return np.ascontiguousarray(keys, dtype=np.float32)


def _paper_cnn_weights(path, size, canonical=False):
    """``[(W, b) x 6], (Wfc, bfc)`` of a graph of the shipped architecture, else ModelError.

    With ``canonical=True`` also the canonical-pose key matrix (or None when
    the graph has no such layer) as a third value.
    """
    nodes, weights = read_onnx(path)
    ops = [op for op, _, _ in nodes]
    keys = None
    if ops[3 : -len(_EXPECTED_OPS) + 3] == _CANONICAL_OPS and ops[:3] + ops[-len(_EXPECTED_OPS) + 3 :] == _EXPECTED_OPS:
        keys = _canonical_weights(path, nodes[3 : 3 + len(_CANONICAL_OPS)], weights, size)
        nodes = nodes[:3] + nodes[3 + len(_CANONICAL_OPS) :]
        ops = [op for op, _, _ in nodes]
    if ops != _EXPECTED_OPS:
        raise ModelError(f"{path}: graph {ops} is not the architecture the fast kernel implements")
    for op, inputs, a in nodes:
        ok = True
        if op == "Conv":
            ok = (
                a.get("kernel_shape") == [3, 3]
                and a.get("pads") == [1, 1, 1, 1]
                and a.get("strides", [1, 1]) == [1, 1]
                and a.get("dilations", [1, 1]) == [1, 1]
                and a.get("group", 1) == 1
                and len(inputs) == 3
            )
        elif op == "MaxPool":
            ok = (
                a.get("kernel_shape") == [2, 2]
                and a.get("strides") == [2, 2]
                and a.get("pads", [0] * 4) == [0] * 4
                and a.get("ceil_mode", 0) == 0
                and a.get("dilations", [1, 1]) == [1, 1]
            )
        elif op == "Gemm":
            ok = (
                a.get("transB") == 1
                and a.get("transA", 0) == 0
                and a.get("alpha", 1.0) == 1.0
                and a.get("beta", 1.0) == 1.0
            )
        elif op in ("Softmax", "Flatten"):
            ok = a.get("axis", 1) == 1
        elif op == "Cast":
            ok = a.get("to") == 1
        if not ok:
            raise ModelError(f"{path}: {op} node with attributes {a} is not what the fast kernel implements")
    try:
        convs = [(weights[i[1]], weights[i[2]]) for op, i, _ in nodes if op == "Conv"]
        gemm = next(i for op, i, _ in nodes if op == "Gemm")
        fc = (weights[gemm[1]], weights[gemm[2]])
    except KeyError as exc:
        raise ModelError(f"{path}: initializer {exc} missing") from None
    c_in = 1
    for w, b in convs:
        if w.shape[1:] != (c_in, 3, 3) or b.shape != (w.shape[0],):
            raise ModelError(f"{path}: convolution weights of shape {w.shape} do not chain")
        c_in = w.shape[0]
    if size % 32 or fc[0].shape[1] != c_in * (size // 32) ** 2:
        raise ModelError(f"{path}: Gemm weights {fc[0].shape} do not fit {size}x{size} images")
    return (convs, fc, keys) if canonical else (convs, fc)


# --------------------------------------------------------------------------- block 1


def first_block_table(w, b):
    """Output of conv3x3 + bias + ReLU + max-pool 2x2 for every 4x4 binary patch.

    Parameters
    ----------
    w : ndarray of shape (C, 1, 3, 3)
    b : ndarray of shape (C,)

    Returns
    -------
    ndarray of shape (65536, C), float32
        Row ``code`` for the patch ``p[r, c] = (code >> (4 r + c)) & 1``.
    """
    code = np.arange(1 << 16)
    patch = ((code[:, None] >> np.arange(16)) & 1).astype(np.float32).reshape(-1, 4, 4)
    best = None
    for a in range(2):
        for c in range(2):
            win = patch[:, a : a + 3, c : c + 3].reshape(-1, 9)
            z = win @ w.reshape(len(b), 9).T.astype(np.float32)
            best = z if best is None else np.maximum(best, z)
    return np.maximum(best + b.astype(np.float32), 0.0).astype(np.float32)


def patch_codes(images, out=None):
    """16-bit codes of the 4x4 patches under each 2x2 pooling window of the first block.

    Parameters
    ----------
    images : ndarray of shape (n, S, S), uint8 of 0 and 1
    out : ndarray of shape (n, S // 2, S // 2), optional
        Where to write the codes (any integer dtype of at least 16 bits, may be
        a strided view, e.g. the inside of a padded array).

    Returns
    -------
    ndarray of shape (n, S // 2, S // 2)
        ``code[i, j]`` has bit ``4 r + c`` set when pixel ``(2 i - 1 + r, 2 j - 1 + c)``
        is 1 (pixels outside the image are 0, the convolution's padding).
    """
    n, s = images.shape[:2]
    h = s // 2
    # one zero row and column of padding before the image, and enough after it
    # that every 4-pixel run of a row is a (possibly unaligned) 4-byte word
    xp = np.zeros((n, s + 2, s + 4), dtype=np.uint8)
    xp[:, 1 : s + 1, 1 : s + 1] = images
    words = np.empty((n, s + 2, h), dtype=np.uint32)
    # window column j reads padded columns 2j .. 2j + 3: for even j an aligned word,
    # for odd j the word two bytes further
    words[:, :, 0::2] = xp.view("<u4")[:, :, : (h + 1) // 2]
    words[:, :, 1::2] = xp[:, :, 2 : s + 2].copy().view("<u4")[:, :, : h // 2]
    # bytes b0..b3 (each 0 or 1) -> b0 + 2 b1 + 4 b2 + 8 b3 at bit 24: the other products
    # of the multiplication land on distinct bits below 24 or at 28 and above
    words *= np.uint32((1 << 24) + (1 << 17) + (1 << 10) + (1 << 3))
    words >>= np.uint32(24)
    words &= np.uint32(0xF)
    nib = words.astype(np.uint16)
    # pooled row i reads padded rows 2i .. 2i + 3, i.e. the row pairs i and i + 1
    pair = nib[:, 0::2] | (nib[:, 1::2] << 4)
    if out is None:
        out = np.empty((n, h, h), dtype=np.uint16)
    np.bitwise_or(pair[:, :-1], pair[:, 1:] << 8, out=out, casting="unsafe")
    return out


_M16 = np.uint64(0x0000FFFF0000FFFF)
_M8 = np.uint64(0x00FF00FF00FF00FF)
_M4 = np.uint64(0x0F0F0F0F0F0F0F0F)


def _spread(x, nibbles):
    """Byte ``i`` of 32-bit ``x`` to byte ``2 i`` (``nibbles``: also nibble ``i`` to nibble ``2 i``)."""
    x = (x | (x << np.uint64(16))) & _M16
    x = (x | (x << np.uint64(8))) & _M8
    if nibbles:
        x = (x | (x << np.uint64(4))) & _M4
    return x


def row_codes(rows, size=64):
    """The codes of :func:`patch_codes` from 64-bit rows (:func:`polyrefine.raster.rasterize_rows`).

    Word-parallel: the nibble of window column j in a row is a 4-bit field of
    the row shifted by one (even j) or the other way (odd j); spreading and
    OR-ing the fields of two rows, then of two row pairs, builds eight codes
    per 64-bit operation.

    Parameters
    ----------
    rows : ndarray of shape (n, 64), uint64
        Bit ``c`` of ``rows[i, r]`` is pixel ``(r, c)`` of image ``i``.
    size : int, default 64
        Only 64 (one word per row) is implemented.

    Returns
    -------
    ndarray of shape (n, 32, 32), uint16
    """
    if size != 64 or rows.shape[1:] != (64,):
        raise ValueError(f"row_codes needs (n, 64) rows of 64-pixel images, got {rows.shape} for size {size}")
    n = len(rows)
    r = np.zeros((n, 66), dtype=np.uint64)
    r[:, 1:-1] = rows
    lo = np.uint64(0xFFFFFFFF)
    # nibble m of (row << 1): columns 4m - 1 .. 4m + 2, window 2m; of (row >> 1): window 2m + 1
    even, odd = r << np.uint64(1), r >> np.uint64(1)
    words = []
    for w in (even, odd):
        a, b = w[:, 0::2], w[:, 1::2]  # padded rows 2k and 2k + 1: nibbles 0..3 and 4..7 of the byte
        words.append(
            [
                _spread(a & lo, True) | (_spread(b & lo, True) << np.uint64(4)),
                _spread(a >> np.uint64(32), True) | (_spread(b >> np.uint64(32), True) << np.uint64(4)),
            ]
        )
    # byte m of words[0][h] is window 2 (8 h + m), of words[1][h] window 2 (8 h + m) + 1: interleave
    pair = np.empty((n, 33, 4), dtype=np.uint64)
    for h in range(2):
        e, o = words[0][h], words[1][h]
        pair[:, :, 2 * h] = _spread(e & lo, False) | (_spread(o & lo, False) << np.uint64(8))
        pair[:, :, 2 * h + 1] = _spread(e >> np.uint64(32), False) | (
            _spread(o >> np.uint64(32), False) << np.uint64(8)
        )
    # pair[k] byte j: rows 2k - 1, 2k of window column j; code row i = pair i (low byte) and i + 1 (high byte)
    p32 = pair.view(np.uint32).astype(np.uint64)  # (n, 33, 8), four bytes each
    spread = _spread(p32, False)
    return (spread[:, :-1] | (spread[:, 1:] << np.uint64(8))).view(np.uint16).reshape(n, 32, 32)


# --------------------------------------------------------------------------- pooled blocks


def _pooled_matrix(w):
    """(4 C_out, 16 C) matrix: 4x4xC patch -> conv outputs (a, b, co) of its 2x2 window.

    The patch is ordered (c, pr, pc, dI, dJ) for patch row ``2 dI + pr`` and
    column ``2 dJ + pc``, the order of :func:`_windows`.
    """
    c_out, c_in = w.shape[:2]
    m = np.zeros((2, 2, c_out, c_in, 4, 4), dtype=np.float32)
    for a in range(2):
        for b in range(2):
            # output (a, b) of the window reads patch rows a..a+2, columns b..b+2
            m[a, b, :, :, a : a + 3, b : b + 3] = w
    m = m.reshape(2, 2, c_out, c_in, 2, 2, 2, 2).transpose(
        0, 1, 2, 3, 5, 7, 4, 6
    )  # (.., dI, pr, dJ, pc) -> (.., pr, pc, dI, dJ)
    return np.ascontiguousarray(m).reshape(4 * c_out, 16 * c_in)


def _dense_matrix(w, s):
    """(C s s, C_out s s) matrix of a zero-padded 3x3 convolution on an s x s map, (channel, row, col) order."""
    c_out, c_in = w.shape[:2]
    m = np.zeros((c_in, s, s, c_out, s, s), dtype=np.float32)
    for i in range(s):
        for j in range(s):
            for di in range(3):
                for dj in range(3):
                    r, c = i + di - 1, j + dj - 1
                    if 0 <= r < s and 0 <= c < s:
                        m[:, r, c, :, i, j] = w[:, :, di, dj].T
    return m.reshape(c_in * s * s, c_out * s * s)


def _windows(flat, c, n, h):
    """(16 C, n H H) patches (H = h + 1) of the 2x2/2 pooling windows of a map in phase layout.

    ``flat[: 4 C n H H]`` holds, as (C, 2, 2, n, H, H), the zero-padded
    (2 H)-square map ``P`` as ``x[c, pr, pc, k, I, J] = P[c, k, 2 I + pr, 2 J + pc]``;
    ``flat`` has ``H + 1`` more entries. Column ``k H H + i H + j`` is the
    window (i, j) of image k; the columns with i = h or j = h are garbage.
    Every row of the patch matrix is then one contiguous slice of ``flat``
    (the phase ``(c, pr, pc)`` shifted by ``dI H + dJ``), so building it is a
    memcpy per row, where a 4x4-window view copies value by value.
    """
    hh = h + 1
    L = n * hh * hh
    e = flat.itemsize
    view = np.lib.stride_tricks.as_strided(
        flat, (c, 2, 2, 2, 2, L), (4 * L * e, 2 * L * e, L * e, hh * e, e, e), writeable=False
    )
    return view.reshape(16 * c, L)


def _windows_exact(x, h):
    """As :func:`_windows` without the garbage columns, from the (C, 2, 2, n, H, H) view (a strided copy)."""
    c, _, _, n = x.shape[:4]
    s0, s1, s2, s3, s4, s5 = x.strides
    view = np.lib.stride_tricks.as_strided(
        x, (c, 2, 2, 2, 2, n, h, h), (s0, s1, s2, s4, s5, s3, s4, s5), writeable=False
    )
    return view.reshape(16 * c, n * h * h)


def _phase_buffer(c, n, hh, dtype, fill):
    """``flat`` for :func:`_windows` and its (C, 2, 2, n, H, H) view, filled with ``fill``."""
    flat = np.full(4 * c * n * hh * hh + hh + 1, fill, dtype=dtype)
    return flat, flat[: 4 * c * n * hh * hh].reshape(c, 2, 2, n, hh, hh)


def _to_phases(m, out):
    """Write the map ``m`` (..., n, h, h) padded by one on each side into ``out`` (..., 2, 2, n, h/2 + 1, h/2 + 1).

    ``out`` holds the padding value already (see :func:`_windows` for the layout).
    """
    # padded row 2 I + pr is row 2 I + pr - 1 of m
    out[..., 0, 0, :, 1:, 1:] = m[..., 1::2, 1::2]
    out[..., 0, 1, :, 1:, :-1] = m[..., 1::2, 0::2]
    out[..., 1, 0, :, :-1, 1:] = m[..., 0::2, 1::2]
    out[..., 1, 1, :, :-1, :-1] = m[..., 0::2, 0::2]
    return out


# --------------------------------------------------------------------------- canonical pose


def canonical_images(images, keys):
    """Each uint8 image in the pose :class:`polyrefine.train.Canonical` picks, shape (n, S, S).

    The keys of the eight transforms are ``image.flat @ keys`` (integers below
    2**24: exact in float32 in any summation order, so the choice is the
    graph's bit for bit); the transform with the largest first key wins, ties
    broken by the second key, then by the lower index (ONNX ArgMax).
    """
    n, s = images.shape[:2]
    k = images.reshape(n, s * s).astype(np.float32) @ keys
    k1, k2 = k[:, :8], k[:, 8:]
    t = np.where(k1 == k1.max(axis=1, keepdims=True), k2, -1.0).argmax(axis=1)
    out = images.copy()
    for tt in np.unique(t[t > 0]):
        sel = t == tt
        x = images[sel]
        out[sel] = np.rot90(x if tt < 4 else x.transpose(0, 2, 1), tt % 4, axes=(1, 2))
    return out


def pack_rows(images):
    """Bit-packed rows (n, S) uint64 of uint8 images (n, S, S), S <= 64 (bit c = column c)."""
    n, s = images.shape[:2]
    padded = images if s == 64 else np.pad(images, ((0, 0), (0, 0), (0, 64 - s)))
    return np.packbits(padded, axis=2, bitorder="little").view("<u8")[:, :, 0]


def unpack_rows(rows, size=64):
    """uint8 images (n, size, size) of bit-packed rows, the inverse of :func:`pack_rows`."""
    n = len(rows)
    bits = np.unpackbits(
        np.ascontiguousarray(rows, dtype="<u8").view(np.uint8).reshape(n, size, 8), axis=2, bitorder="little"
    )
    return bits[:, :, :size]


class CNNKernel:
    """The shipped CNN as NumPy + BLAS; see the module docstring.

    Parameters
    ----------
    onnx_path : str or Path
        A model exported by :func:`polyrefine.train.train` (already verified
        against its metadata's sha256).
    size : int
        Image side (divisible by 32).

    Raises
    ------
    ModelError
        If the graph is not the paper's architecture (optionally behind the
        canonical-pose layer of :class:`polyrefine.train.Canonical`, which
        :meth:`canonical_images` evaluates exactly).
    """

    def __init__(self, onnx_path, size):
        convs, (wfc, bfc), self.canonical_keys = _paper_cnn_weights(onnx_path, size, canonical=True)
        #: the graph's weights as read: ``([(W, b)] * 6, (Wfc, bfc))`` (for :mod:`.native`)
        self.weights = (convs, (wfc, bfc))
        self.size = int(size)
        w1, b1 = convs[0]
        # (C, 65537): the extra last entry is block 2's zero padding (a pixel outside the map)
        self.table = np.ascontiguousarray(np.vstack([first_block_table(w1, b1), np.zeros((1, len(b1)), np.float32)]).T)
        self.blocks = [(_pooled_matrix(w), b.astype(np.float32)[:, None]) for w, b in convs[1:-2]]
        # the last pooled block (on an S/16-square map) as one dense matrix, its columns
        # ordered (a, b, channel, i, j) for conv output (2 i + a, 2 j + b): the max over
        # (a, b) leaves the (channel, row, col) order of the dense last block
        w5, b5 = convs[-2]
        s5 = self.size // 16
        d5 = _dense_matrix(w5, s5).reshape(-1, len(b5), s5 // 2, 2, s5 // 2, 2).transpose(0, 3, 5, 1, 2, 4)
        self.pooled_dense = (
            np.ascontiguousarray(d5).reshape(-1, 4 * len(b5) * (s5 // 2) ** 2),
            np.repeat(b5.astype(np.float32), (s5 // 2) ** 2),
        )
        w6, b6 = convs[-1]
        s = self.size // 32
        self.last = (_dense_matrix(w6, s), np.repeat(b6.astype(np.float32), s * s))
        self.fc = (np.ascontiguousarray(wfc.T), bfc.astype(np.float32))

    def canonical_images(self, images):
        """The images in the graph's canonical pose (:func:`canonical_images`); unchanged without that layer."""
        return images if self.canonical_keys is None else canonical_images(images, self.canonical_keys)

    def canonical_rows(self, rows):
        """:meth:`canonical_images` of bit-packed rows (n, S) uint64, as rows."""
        if self.canonical_keys is None:
            return rows
        return pack_rows(canonical_images(unpack_rows(rows, self.size), self.canonical_keys))

    def logits(self, images):
        """Pre-softmax outputs, ndarray of shape (n, n_classes), float32, of uint8 images (n, S, S)."""
        return self.logits_codes(patch_codes(self.canonical_images(images)))

    def logits_codes(self, codes):
        """:meth:`logits` from the first block's patch codes (n, S / 2, S / 2) (:func:`patch_codes`, :func:`row_codes`)."""
        n = len(codes)
        h = self.size // 2
        c1 = self.table.shape[0]
        _, cp = _phase_buffer(1, n, h // 2 + 1, np.int32, self.table.shape[1] - 1)
        _to_phases(codes, cp[0])
        # layout (channel, phase, image, row, col): every GEMM output row is a contiguous
        # map, so pooling, bias and ReLU run on long contiguous arrays
        flat, x = _phase_buffer(c1, n, h // 2 + 1, np.float32, 0.0)
        np.take(self.table, cp[0], axis=1, out=x)
        c_in = c1
        for k, (matrix, bias) in enumerate(self.blocks):
            h //= 2
            c_out = len(bias)
            if (
                h >= 4
            ):  # contiguous row copies; the garbage columns cost (h + 1)^2 / h^2 - 1 <= 56%, measured faster than a strided copy
                hh = h + 1
                z = (matrix @ _windows(flat, c_in, n, h)).reshape(4, c_out, n, hh, hh)
            else:
                z = (matrix @ _windows_exact(x, h)).reshape(4, c_out, n, h, h)
            m = np.maximum(z[0], z[1])
            np.maximum(m, z[2], out=m)
            np.maximum(m, z[3], out=m)
            # bias and ReLU on the contiguous array (garbage columns included), then cut
            m += bias.reshape(c_out, 1, 1, 1)
            np.maximum(m, 0.0, out=m)
            m = m[:, :, :h, :h]
            if k + 1 < len(self.blocks):
                flat, x = _phase_buffer(c_out, n, h // 2 + 1, np.float32, 0.0)
                _to_phases(m, x)
            c_in = c_out
        dense, bias = self.pooled_dense
        y = (m.transpose(1, 0, 2, 3).reshape(n, -1) @ dense).reshape(n, 4, -1)
        x = np.maximum(y[:, 0], y[:, 1])
        np.maximum(x, y[:, 2], out=x)
        np.maximum(x, y[:, 3], out=x)
        x += bias
        np.maximum(x, 0.0, out=x)
        dense, bias = self.last
        y = x @ dense
        y += bias
        np.maximum(y, 0.0, out=y)
        out = y @ self.fc[0]
        out += self.fc[1]
        return out

    def proba(self, images):
        """Softmax of :meth:`logits`, shape (n, n_classes), float32."""
        return softmax(self.logits(images), axis=1).astype(np.float32, copy=False)

    def proba_rows(self, rows):
        """Softmax of the logits of bit-packed images (n, S) uint64 (S <= 64), shape (n, n_classes)."""
        return softmax(self.logits_codes(row_codes(self.canonical_rows(rows), self.size)), axis=1).astype(
            np.float32, copy=False
        )
