"""The paper's CNN at inference time (no PyTorch on this path).

Three backends compute the same function: ``"native"``, the compiled kernel
of :mod:`polyrefine.classify.native` (C, vectorized, one image at a time in
cache, batches on worker threads without the GIL); ``"fast"``, the NumPy +
BLAS kernel of :mod:`polyrefine.classify.kernel` (first block as a lookup
table, GEMMs in float32); and ``"onnx"``, the ONNX graph run by ONNX Runtime
(an optional dependency, extra ``onnx``: the shipped models need only the
first two).
They agree to float32 round-off (about 2e-5 in logits, 3e-6 in probability).
docs/design.md#compiled-kernel.
"""

from __future__ import annotations

import functools
import logging
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from scipy.special import softmax

from .. import raster
from ..errors import InputError, ModelError
from . import native, trust
from .base import DECISIONS, check_labels, decide, ragged_input, rank_rules
from .kernel import CNNKernel, pack_rows
from .trust import FORMAT, sha256_file  # noqa: F401 (train.py imports sha256_file from here)

__all__ = ["CNNClassifier", "read_metadata", "sha256_file", "BACKENDS"]

#: Backends of :class:`CNNClassifier`.
BACKENDS = ("auto", "native", "fast", "onnx")

#: Polygons rasterized and classified per step of the fast and native
#: backends: the intermediate maps of 256 images (about 2 MB) stay in cache.
FAST_BATCH = 256

log = logging.getLogger(__name__)


@functools.cache
def _blas_controller():
    """One :class:`threadpoolctl.ThreadpoolController` for the process: building one scans every loaded
    shared library (1.7-5 ms, more than classifying the few cells of an adaptive step); its ``limit``
    context then costs microseconds. The BLAS it limits is NumPy's, loaded before any classifier runs."""
    from threadpoolctl import ThreadpoolController  # deferred: only where BLAS threads are limited

    return ThreadpoolController()


def read_metadata(json_path):
    """Metadata of a trained model, with its ONNX file verified (:func:`polyrefine.classify.trust.read_metadata`).

    Returns
    -------
    meta : dict
    onnx_path : Path

    Raises
    ------
    ModelError
        If the metadata is malformed, the ONNX file is missing or outside the
        model's folder, or its sha256 differs (the pinned one for a shipped model).
    """
    return trust.read_metadata(json_path)[:2]


class CNNClassifier:
    """Shape classifier running a trained CNN.

    Usually obtained with :func:`polyrefine.classify.load`.

    Parameters
    ----------
    json_path : str or Path
        Metadata file of the model (its ONNX file lies beside it).
    threads : int, optional
        Worker threads. Native and fast backends: batches are rasterized and
        classified on this many threads at once (BLAS itself single-threaded).
        ONNX backend: ONNX Runtime intra-op threads. Default
        (None): :func:`polyrefine.raster.default_threads`, i.e.
        ``POLYREFINE_THREADS`` or the usable cores (at most 4); the study's
        worker processes set ``POLYREFINE_THREADS`` so that they do not
        oversubscribe the cores (before 0.3 the default was 1).
    batch_size : int, optional
        Polygons rasterized and classified per step; bounds memory at about
        ``batch_size * image_size**2`` bytes of images. Default
        ``FAST_BATCH`` (256) for the native and fast backends, 2048 for ONNX Runtime.
    pipeline : bool, default False
        ONNX backend only: rasterize the next batch in a background thread
        while the current one is classified (measured about 10% slower on the
        shared 2-core machine, hence off by default).
    packed : bool, default True
        Native and fast backends at ``image_size`` 64: rasterize with
        :func:`polyrefine.raster.rasterize_rows` (bit-packed rows, the same
        pixels as the training's :func:`~polyrefine.raster.rasterize`, tested
        bit for bit in ``tests/test_classify_fast.py``; about 4x faster) and
        read the codes from the bits, never making uint8 images (end to end
        1.47x against 1.32x the ONNX path unpacked, 2e4 Voronoi cells, load 3.5).
        ``False`` rasterizes with :func:`~polyrefine.raster.rasterize`.
    decision : {"label", "rule", "guarded"}, optional
        How :meth:`predict` picks a label from the probabilities (:func:`polyrefine.classify.base.decide`):
        ``"label"``, the most probable label (the paper's argmax); ``"rule"``, the most probable refinement
        rule: for an n-gon the labels >= n are one rule and their probabilities are summed
        (:func:`polyrefine.classify.base.merge_equivalent`, docs/design.md#corners-first); ``"guarded"``, as
        ``"rule"``, the refinement engine guarding each cell: it takes a cell's next rule
        (:meth:`predict_ranked`) where the first is not a real refinement of the cell in the mesh (docs/design.md#rule-guard;
        the engine does that for every classifier). Default: the model's metadata ``"decision"``, else
        ``"label"`` (cnn4-ranked records ``"guarded"``; the paper's models ``"label"``).
    backend : {"auto", "native", "fast", "onnx"}, default "auto"
        ``"native"``: :class:`polyrefine.classify.native.NativeCNN`, the
        compiled kernel (64x64 images of the paper's architecture);
        ``"fast"``: :class:`polyrefine.classify.kernel.CNNKernel`, NumPy +
        BLAS; ``"onnx"``: ONNX Runtime on the shipped graph (the path before
        the fast kernels existed, kept as the reference; needs the optional
        ``onnxruntime``, extra ``onnx``); ``"auto"``: native
        when the graph has the paper's architecture and the compiled kernel is
        built and vectorized here (:func:`polyrefine.classify.native.available`),
        else fast for the paper's architecture, else ONNX Runtime (a
        :class:`~polyrefine.errors.ModelError` naming the extra when it is
        not installed).

    Attributes
    ----------
    labels : tuple of int
    image_size : int
    metadata : dict
        Everything recorded at training time (accuracy, confusion matrix, ...).
    decision : str
        ``"label"`` or ``"rule"`` (see the parameter).
    backend : str
        The backend in use, ``"native"``, ``"fast"`` or ``"onnx"``.
    trusted : bool
        True for a shipped model whose files match the sha256, labels and
        image size pinned in :data:`polyrefine.classify.trust.PINNED`; False
        for any other model (loaded by path: checked against its own
        metadata only). The command line says so when it uses one.

    Notes
    -----
    Inference is deterministic: the same polygons give the same output,
    whatever the threads; with the native and ONNX backends also whatever
    the batches. The fast backend's products go through the BLAS, which may
    sum a row in an order that depends on the matrix's shape and the row's
    place in it, so another ``batch_size`` can change its probabilities at
    float32 round-off (measured up to 1.3e-6, no label changed;
    docs/design.md#cnn-backends). The images come from
    :func:`polyrefine.raster.rasterize`, the function the training used (or,
    with ``packed=True``, the same pixels bit-packed).
    """

    def __init__(
        self, json_path, threads=None, batch_size=None, pipeline=False, backend="auto", packed=True, decision=None
    ):
        self.metadata, self.onnx_path, self.trusted = trust.read_metadata(json_path)
        self.name = self.metadata.get("name", Path(json_path).stem)
        self.labels = check_labels(self.metadata["labels"])
        self.decision = self.metadata.get("decision", "label") if decision is None else decision
        if self.decision not in DECISIONS:
            raise (InputError if decision is not None else ModelError)(
                f"{self.name}: unknown decision {self.decision!r}: use one of {', '.join(DECISIONS)}"
            )
        self.image_size = int(self.metadata["image_size"])
        # the rasterization the model was trained with (metadata "raster"; before it: "plain")
        self.symmetric_raster = self.metadata.get("raster", "plain") == "symmetric"
        self.pipeline = bool(pipeline)
        self.packed = bool(packed)
        if backend not in BACKENDS:
            raise InputError(f"unknown backend {backend!r}: use one of {', '.join(BACKENDS)}")
        self.threads = raster.default_threads() if threads is None else int(threads)
        if self.threads < 1:
            raise InputError(f"threads must be >= 1, got {threads}")
        self._kernel = None
        self._native = None
        self._session = None
        if backend != "onnx":
            try:
                self._kernel = CNNKernel(self.onnx_path, self.image_size)
            except ModelError as exc:
                if backend != "auto":
                    raise
                if not trust.has_onnxruntime():
                    detail = str(exc).replace(f"{self.onnx_path}", "").strip(" :")
                    raise ModelError(
                        f"model file {self.onnx_path} is not a loadable ONNX model for polyrefine's kernels "
                        f"at its metadata's image_size {self.image_size} ({detail}), and ONNX Runtime, which runs any graph, is not installed "
                        "(pip install 'polyrefine[onnx]')"
                    ) from None
                log.info("%s: ONNX Runtime backend (%s)", self.name, exc)
        if self._kernel is not None:  # one score per label, whichever backend runs the graph
            trust.check_outputs(len(self._kernel.fc[1]), self.metadata, self.onnx_path)
            if backend == "native" or (backend == "auto" and self.image_size == 64 and native.available()):
                if self.image_size != 64:
                    raise ModelError(f"{self.name}: the native backend classifies 64x64 images, not {self.image_size}")
                self._native = native.NativeCNN(*self._kernel.weights, keys=self._kernel.canonical_keys)
        self.backend = "native" if self._native is not None else "fast" if self._kernel is not None else "onnx"
        if batch_size is None:
            batch_size = 2048 if self.backend == "onnx" else FAST_BATCH
        self.batch_size = int(batch_size)
        if self.batch_size < 1:
            raise InputError(f"batch_size must be >= 1, got {batch_size}")
        if self.backend == "onnx":
            self._session, self._input = self._onnx_session()

    def _onnx_session(self):
        ort = trust.import_onnxruntime(self.onnx_path, f"backend 'onnx' of {self.name}")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = self.threads
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        # EXTENDED, not ALL: the NCHWc layout that ALL adds pads the 1- and 2-channel
        # maps of the first blocks to 8 channels, which measured 30% slower
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
        session = trust.open_session(self.onnx_path, opts)
        return session, trust.check_session(session, self.metadata, self.onnx_path)

    def __repr__(self):
        acc = self.metadata.get("test_accuracy")
        acc = f", test_accuracy={acc:.3f}" if acc is not None else ""
        return f"CNNClassifier({self.name!r}, labels={self.labels}{acc}, backend={self.backend!r})"

    def _classify(self, images):
        if self._native is not None:
            rows = pack_rows(images)
            return softmax(self._native.logits_rows(rows), axis=1).astype(np.float32, copy=False)
        if self._kernel is not None:
            return self._kernel.proba(images)
        return self._session.run(None, {self._input: images})[0]

    def _map(self, fn, chunks):
        """``fn`` over chunks, on ``threads`` workers for the native and fast backends (BLAS single-threaded)."""
        if self._kernel is None:
            return map(fn, chunks)
        with _blas_controller().limit(limits=1, user_api="blas"):
            if self.threads == 1 or len(chunks) <= 1:
                return list(map(fn, chunks))
            # NumPy and BLAS release the GIL, so the workers overlap
            with ThreadPoolExecutor(min(self.threads, len(chunks))) as pool:
                return list(pool.map(fn, chunks))

    def proba_images(self, images):
        """Class probabilities of images, shape (n, len(labels)).

        Parameters
        ----------
        images : ndarray of shape (n, image_size, image_size), uint8
        """
        images = np.ascontiguousarray(images, dtype=np.uint8)
        if images.ndim != 3 or images.shape[1:] != (self.image_size, self.image_size):
            raise InputError(f"images must have shape (n, {self.image_size}, {self.image_size}), got {images.shape}")
        if len(images) == 0:
            return np.zeros((0, len(self.labels)), dtype=np.float32)
        chunks = range(0, len(images), self.batch_size)
        return np.concatenate(list(self._map(lambda b0: self._classify(images[b0 : b0 + self.batch_size]), chunks)))

    def predict_proba(self, polygons):
        """Class probabilities, ndarray of shape (n, len(labels)), float32.

        Parameters
        ----------
        polygons : list of ndarray of shape (k_i, 2), PolyMesh, or anything
            :func:`polyrefine.ragged.polygons` accepts.
        """
        xy, offsets = ragged_input(polygons)
        n = len(offsets) - 1
        out = np.empty((n, len(self.labels)), dtype=np.float32)
        chunks = [(b0, min(n, b0 + self.batch_size)) for b0 in range(0, n, self.batch_size)]

        def images(chunk):
            b0, b1 = chunk
            sub = (xy[offsets[b0] : offsets[b1]], offsets[b0 : b1 + 1] - offsets[b0])
            return raster.rasterize(sub, size=self.image_size, symmetric=self.symmetric_raster)

        def run(chunk):
            if self.packed and self._kernel is not None and self.image_size == 64:
                # bit-packed rows straight from the scan lines: no uint8 images at all
                b0, b1 = chunk
                rows = raster.rasterize_rows(
                    (xy[offsets[b0] : offsets[b1]], offsets[b0 : b1 + 1] - offsets[b0]),
                    size=64,
                    symmetric=self.symmetric_raster,
                )
                if self._native is not None:
                    out[b0:b1] = softmax(self._native.logits_rows(rows), axis=1)
                else:
                    out[b0:b1] = self._kernel.proba_rows(rows)
            else:
                out[chunk[0] : chunk[1]] = self._classify(images(chunk))

        if self._kernel is not None or len(chunks) <= 1 or not self.pipeline:
            for _ in self._map(run, chunks):
                pass
            return out
        # rasterize the next chunk while ONNX Runtime classifies this one (both release the GIL)
        with ThreadPoolExecutor(1) as pool:
            nxt = pool.submit(images, chunks[0])
            for i, (b0, b1) in enumerate(chunks):
                imgs = nxt.result()
                if i + 1 < len(chunks):
                    nxt = pool.submit(images, chunks[i + 1])
                out[b0:b1] = self._session.run(None, {self._input: imgs})[0]
        return out

    @property
    def reads_nonconvex(self) -> bool:
        """Whether the refinement engine reads this classifier's labels of non-convex cells (the network reads
        convex cells): with the paper's decision ``"label"`` it does, as the paper did (Table 1); with ``"rule"``
        and ``"guarded"`` a non-convex cell is refined as MP refines it (docs/design.md#out-of-distribution)."""
        return self.decision == "label"

    def predict(self, polygons):
        """Labels (numbers of sides), ndarray of shape (n,), int64: the argmax of :meth:`predict_proba`, over
        the labels or over the distinct rules of each polygon (``decision``)."""
        xy, offsets = ragged_input(polygons)
        return decide(self.predict_proba((xy, offsets)), self.labels, (xy, offsets), self.decision)

    def predict_ranked(self, polygons):
        """``(labels, ranking)`` from one :meth:`predict_proba`: the labels of :meth:`predict`, shape (n,), and
        each polygon's rules from the most probable down, shape (n, len(labels)), -1 padded
        (:func:`polyrefine.classify.base.rank_rules`): what the refinement engine's guard tries next."""
        xy, offsets = ragged_input(polygons)
        p = self.predict_proba((xy, offsets))
        return (decide(p, self.labels, (xy, offsets), self.decision), rank_rules(p, self.labels, np.diff(offsets)))
