"""The compiled CNN kernel (``_cnn.c``), loaded with ctypes.

docs/design.md#compiled-kernel. ``pip install`` compiles ``_cnn.c`` into a shared
library beside this module (an optional extension: without a C compiler the
install still succeeds and the NumPy kernel of :mod:`.kernel` is used). The
library has no Python C API, so it does not depend on the interpreter's ABI,
and ctypes releases the GIL during the call: worker threads classify batches
in parallel. It evaluates the same network as :class:`.kernel.CNNKernel`
(first block as the same lookup table, blocks 2-6 as direct convolutions,
vectorized for AVX2 + FMA or AVX-512 chosen at run time), in float32, from
bit-packed rows (:func:`polyrefine.raster.rasterize_rows`).

``POLYREFINE_NATIVE=0`` turns it off (the NumPy kernel is used).
"""

from __future__ import annotations

import ctypes
import functools
import importlib.machinery
import importlib.util
import logging
import os
import platform
from pathlib import Path

import numpy as np

from ..errors import InputError, ModelError
from .kernel import first_block_table

__all__ = ["available", "variant", "VARIANTS", "library_path", "NativeCNN", "pack_params", "canonical_rows"]

#: names of the code paths of ``pr_cnn_logits``, by number
VARIANTS = ("generic", "avx2", "avx512")

#: ``pr_cnn_abi_version()`` of the ``_cnn.c`` this module was written for
ABI_VERSION = 2

log = logging.getLogger(__name__)


def library_path():
    """Path of the compiled library, or None when it was not built."""
    here = Path(__file__).resolve().parent
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = here / f"_cnn{suffix}"
        if path.is_file():
            return path
    # editable installs may place build outputs elsewhere; the import system knows where
    try:
        spec = importlib.util.find_spec(f"{__package__}._cnn")
    except (ImportError, ValueError):  # pragma: no cover - unusual import hooks
        spec = None
    if spec is not None and spec.origin and spec.origin.endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES)):
        return Path(spec.origin)
    return None


@functools.lru_cache(maxsize=1)
def _library():
    if os.environ.get("POLYREFINE_NATIVE", "1").strip().lower() in ("0", "false", "no", "off"):
        return None
    path = library_path()
    if path is None:
        return None
    try:
        lib = ctypes.CDLL(str(path))
    except OSError as exc:  # a damaged or foreign file: fall back, say why
        log.warning("%s cannot be loaded (%s): using the NumPy kernel (reinstall polyrefine)", path, exc)
        return None
    try:
        version = lib.pr_cnn_abi_version()
    except AttributeError:
        version = None
    if version != ABI_VERSION:  # a library left from another version of polyrefine: not used, not guessed at
        log.warning(
            "%s is of ABI version %s, polyrefine needs %s: using the NumPy kernel (reinstall polyrefine)",
            path,
            version,
            ABI_VERSION,
        )
        return None
    lib.pr_cnn_param_count.restype = ctypes.c_int64
    lib.pr_cnn_param_count.argtypes = [ctypes.c_int]
    lib.pr_cnn_variant.restype = ctypes.c_int
    lib.pr_cnn_variant.argtypes = []
    lib.pr_cnn_logits.restype = ctypes.c_int
    lib.pr_cnn_logits.argtypes = [
        ctypes.c_void_p,
        ctypes.c_int64,
        ctypes.c_void_p,
        ctypes.c_int64,
        ctypes.c_int,
        ctypes.c_int,
        ctypes.c_void_p,
        ctypes.c_void_p,
    ]
    lib.pr_cnn_canonical.restype = ctypes.c_int
    lib.pr_cnn_canonical.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_void_p, ctypes.c_void_p]
    return lib


def variant():
    """The code path this processor gets (one of :data:`VARIANTS`), or None without the library."""
    lib = _library()
    return None if lib is None else VARIANTS[lib.pr_cnn_variant()]


def available():
    """Whether the compiled kernel is loaded and worth using here.

    On x86-64 without AVX2 + FMA the generic C path is slower than the NumPy
    kernel (measured 204 vs 36 us per image), so it is not used there.
    """
    v = variant()
    if v is None:
        return False
    return v != "generic" or platform.machine().lower() not in ("x86_64", "amd64", "i386", "i686")


#: channels of the architecture the C code implements (the paper's network)
_CHANNELS = (2, 4, 8, 16, 32, 64)


def pack_params(convs, fc):
    """The parameter array of ``pr_cnn_logits`` from the graph's weights.

    Parameters
    ----------
    convs : list of 6 (W (C_out, C_in, 3, 3), b (C_out,))
        The six convolutions, BatchNorm folded in (as in the ONNX file).
    fc : (W (n_classes, 256), b (n_classes,))

    Returns
    -------
    ndarray, float32
        Block 1's table (65536, 2); blocks 2 and 3 in the graph's (C_out, C_in, 3, 3)
        order, blocks 4-6 as (3, 3, C_in, C_out), each followed by its bias; the
        dense layer and its bias (the layout ``_cnn.c`` documents).
    """

    if tuple(w.shape[0] for w, _ in convs) != _CHANNELS or fc[0].shape[1] != 256:
        raise ModelError(
            f"the compiled kernel implements channels {_CHANNELS}, got "
            f"{tuple(w.shape[0] for w, _ in convs)} and a dense layer of {fc[0].shape}"
        )
    w1, b1 = convs[0]
    parts = [first_block_table(w1, b1).reshape(-1)]
    for k, (w, b) in enumerate(convs[1:]):
        parts += [(w if k < 2 else w.transpose(2, 3, 1, 0)).reshape(-1), b.reshape(-1)]
    parts += [fc[0].reshape(-1), fc[1].reshape(-1)]
    return np.ascontiguousarray(np.concatenate(parts), dtype=np.float32)


def _check_keys(keys):
    keys = np.ascontiguousarray(keys, dtype=np.float32)
    if keys.shape != (4096, 16):
        raise ModelError(f"canonical-pose keys must have shape (4096, 16), got {keys.shape}")
    return keys


def _check_rows(rows):
    rows = np.ascontiguousarray(rows, dtype=np.uint64)
    if rows.ndim != 2 or rows.shape[1] != 64:
        raise ValueError(f"rows must have shape (n, 64), got {rows.shape}")
    return rows


def canonical_rows(rows, keys):
    """Bit-packed 64x64 images (n, 64) in the canonical pose of :func:`polyrefine.classify.kernel.canonical_images`."""
    lib = _library()
    if lib is None:
        raise ModelError("the compiled CNN kernel is not built (reinstall with a C compiler) or POLYREFINE_NATIVE=0")
    rows, keys = _check_rows(rows), _check_keys(keys)
    out = np.empty_like(rows)
    if lib.pr_cnn_canonical(rows.ctypes.data, len(rows), keys.ctypes.data, out.ctypes.data):  # pragma: no cover
        raise ModelError("compiled canonical pose failed")
    return out


class NativeCNN:
    """The paper's CNN evaluated by the compiled kernel.

    Parameters
    ----------
    convs, fc
        As for :func:`pack_params`.
    keys : ndarray of shape (4096, 16), optional
        The canonical-pose key matrix of a graph with that layer
        (:attr:`polyrefine.classify.kernel.CNNKernel.canonical_keys`): each
        image is put in its pose before the network, inside the same call.
    force : str, optional
        One of :data:`VARIANTS` instead of the processor's best (tests).

    Raises
    ------
    ModelError
        If the library is not loaded, the architecture is another one, or the
        forced variant is not supported here.
    InputError
        If ``force`` is not a name of :data:`VARIANTS`.
    """

    def __init__(self, convs, fc, keys=None, force=None):
        self._lib = _library()
        if self._lib is None:
            raise ModelError(
                "the compiled CNN kernel is not built (reinstall with a C compiler) or POLYREFINE_NATIVE=0"
            )
        self.params = pack_params(convs, fc)
        self.keys = None if keys is None else _check_keys(keys)
        self.n_classes = int(fc[0].shape[0])
        if len(self.params) != self._lib.pr_cnn_param_count(self.n_classes):
            raise ModelError("compiled kernel and parameter layout disagree; rebuild polyrefine")
        best = self._lib.pr_cnn_variant()
        if force is not None and force not in VARIANTS:
            raise InputError(f"unknown kernel variant {force!r}: use one of {', '.join(VARIANTS)}")
        self.variant_index = best if force is None else VARIANTS.index(force)
        if self.variant_index > best:
            raise ModelError(f"kernel variant {force!r} is not supported on this processor (best: {VARIANTS[best]!r})")
        self.variant = VARIANTS[self.variant_index]

    def logits_rows(self, rows):
        """Pre-softmax outputs (n, n_classes), float32, of bit-packed 64x64 images (n, 64) uint64."""
        rows = _check_rows(rows)
        out = np.empty((len(rows), self.n_classes), dtype=np.float32)
        keys = None if self.keys is None else self.keys.ctypes.data
        status = self._lib.pr_cnn_logits(
            rows.ctypes.data,
            len(rows),
            self.params.ctypes.data,
            len(self.params),
            self.n_classes,
            self.variant_index,
            keys,
            out.ctypes.data,
        )
        if status:  # pragma: no cover - guarded by the checks above
            raise ModelError(f"compiled CNN kernel failed with status {status}")
        return out
