"""Training of the paper's CNN with PyTorch, export to ONNX (extra ``train``).

This is the only module of polyrefine that imports torch; inference
(:mod:`polyrefine.classify`) runs the exported ONNX file on ONNX Runtime.

Pipeline of :func:`train` (paper section 4, docs/design.md#cnn-training):

1. dataset: :func:`polyrefine.shapes.generate` (``per_class`` samples of each
   label), rasterized with :func:`polyrefine.raster.rasterize` -- the very
   function the classifier uses at inference;
2. stratified 60/20/20 split into training, validation and test sets;
3. Adam on the cross-entropy, mini-batches, early stopping when the
   validation loss has not improved for ``patience`` evaluations (the best
   weights are kept); each training batch is turned by a random multiple of
   90 degrees and mirrored at random, which maps the image of a polygon to
   the image of a rotated or reflected polygon exactly;
4. export to ONNX (input: ``uint8`` images ``(batch, size, size)``, output:
   class probabilities ``(batch, n_classes)``, dynamic batch axis) and test
   accuracy / confusion matrix measured *with ONNX Runtime* on the test split,
   i.e. with the file that is shipped;
5. files in ``out``: ``<name>.onnx``, ``<name>.json`` (metadata: labels, image
   size, dataset parameters, seed, test accuracy, confusion matrix, sha256 of
   the ONNX file, timings) and ``<name>.png`` (confusion matrix).

Everything is seeded: the same arguments give the same weights.
"""

from __future__ import annotations

import json
import logging
import time
import warnings
from pathlib import Path

import numpy as np
import onnxruntime as ort
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from . import labeling, raster, shapes
from .classify.base import DECISIONS, decide
from .classify.cnn import sha256_file
from .shapes import split_indices

__all__ = ["PaperCNN", "Canonical", "train", "RECIPES", "split_indices", "confusion_matrix", "plot_confusion"]

log = logging.getLogger(__name__)

try:
    # optional dependency (extra 'train')
    import torch
    from torch import nn
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise ImportError("polyrefine.train needs PyTorch: pip install 'polyrefine[train]'") from exc


#: Feature maps of the six convolution blocks (paper section 4).
FEATURES = (2, 4, 8, 16, 32, 64)


#: How the shipped models were trained: ``train(out, name=name, **RECIPES[name])``
#: (``benchmarks/train.py`` runs them, one torch thread). ``cnn4-weak`` is the
#: paper's second, weaker network: exactly the first 125 Adam steps (a third
#: of an epoch) of the ``cnn4`` run -- same seed, data and batch order --
#: stopped at its first validation, which lands near 80% accuracy.
RECIPES = {
    "cnn4": dict(labels=(3, 4, 5, 6), per_class=20000, seed=0, max_epochs=4, patience=3, eval_every=125),
    "cnn6": dict(labels=(3, 4, 5, 6, 7, 8), per_class=20000, seed=0, max_epochs=3, patience=3, eval_every=125),
    "cnn4-weak": dict(
        labels=(3, 4, 5, 6), per_class=20000, seed=0, max_epochs=4, max_steps=125, eval_every=125, patience=1
    ),
    # outcome-ranked labels on real cells (polyrefine.labeling); canonical pose layer: exactly invariant
    # under the eight symmetries of the square; soft targets from the ranking scores (docs/design.md#error-per-unknown).
    # About 21 minutes on 2 idle cores (dataset 18, training 3).
    "cnn4-ranked": dict(
        labels=(3, 4, 5, 6),
        source="ranked",
        per_class=20000,
        seed=0,
        max_epochs=20,
        patience=5,
        eval_every=120,
        canonical=True,
        temperature=0.05,
        # thin parallelograms of 8-20 degrees as a source, and the grid sources again turned by a random angle:
        # trained on axis-aligned grids only, the network read turned thin cells (FVCA5 mesh4_1's rhombi) as
        # triangles (docs/notes/2026-12-25-turned-thin-cells.md)
        ranked_params={
            "max_per_source": 8000,
            "thin_angles": (8.0, 10.0, 12.5, 15.0, 20.0),
            "turned": ("quads", "skewed_quads", "sheared_quads", "rectangles", "thin_parallelograms"),
        },
        decision="guarded",
    ),
}


class PaperCNN(nn.Module):
    """The paper's network: six blocks Conv3x3 -> BatchNorm -> ReLU, 2x2/2 max-pooling
    after the first five, feature maps 2, 4, 8, 16, 32, 64, then Linear (logits).

    Parameters
    ----------
    n_classes : int
    size : int, default 64
        Image side; must be divisible by 32 (five poolings).

    Notes
    -----
    ``forward`` takes float images of shape (batch, 1, size, size) and returns
    logits of shape (batch, n_classes); the softmax of the paper is applied by
    the cross-entropy in training and inside the exported ONNX graph.
    """

    def __init__(self, n_classes, size=64):
        super().__init__()
        if size % 32:
            raise ValueError(f"image size must be divisible by 32 (five 2x2 poolings), got {size}")
        layers = []
        c_in = 1
        for i, c_out in enumerate(FEATURES):
            layers += [nn.Conv2d(c_in, c_out, 3, padding=1), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True)]
            if i < len(FEATURES) - 1:
                layers.append(nn.MaxPool2d(2, 2))
            c_in = c_out
        self.features = nn.Sequential(*layers)
        self.classifier = nn.Linear(FEATURES[-1] * (size // 32) ** 2, n_classes)

    def forward(self, x):
        return self.classifier(torch.flatten(self.features(x), 1))


class Canonical(nn.Module):
    """Parameter-free canonical pose: maps each image to one fixed member of its orbit under the eight
    symmetries of the square (rotations by multiples of 90 degrees, mirrors), so that any network after it
    gives exactly the same output for the eight images of a polygon's symmetries.

    The member chosen is the one whose key ``sum_p w1[p] image[p]`` is largest, ties broken by a second key
    ``w2``: ``w1``, ``w2`` are fixed pseudo-random integers below 2**11 (seeded), so every key of a 0/1 image
    is an integer below 2**24, exact in float32 whatever the summation order -- the keys of the eight
    transforms of a rotated image are exactly the keys of the eight transforms of the original. Two different
    images of one orbit tie on both keys with probability about 2**-22 per pair; equal images (a symmetric
    polygon) tie harmlessly. Cost: one (batch, size^2) x (size^2, 16) product and one gather per image, about
    15% of the paper CNN's multiply-adds.

    Input and output: float images of shape (batch, 1, size, size).
    """

    def __init__(self, size=64, seed=1234):
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        idx = torch.arange(size * size).reshape(size, size)
        perms = []
        for t in range(8):
            m = idx if t < 4 else idx.t()
            perms.append(torch.rot90(m, t % 4, dims=(0, 1)).reshape(-1))
        perm = torch.stack(perms)  # perm[t][p]: pixel of the input seen at p by transform t
        w = torch.randint(0, 2**11, (2, size * size), generator=g).to(torch.float32)
        # key_t(x) = sum_p w[p] x[perm[t][p]] = x . W_t with W_t[perm[t][p]] = w[p]
        wt = torch.zeros((2, 8, size * size))
        for t in range(8):
            wt[:, t, perm[t]] = w
        self.size = size
        self.register_buffer("perm", perm)
        self.register_buffer("weights", wt.reshape(16, size * size).t().contiguous())

    def forward(self, x):
        b = x.shape[0]
        flat = x.reshape(b, self.size * self.size)
        keys = flat @ self.weights  # (b, 16): first key of the 8 transforms, then the second
        k1, k2 = keys[:, :8], keys[:, 8:]
        top = k1.max(dim=1, keepdim=True).values
        k2 = torch.where(k1 == top, k2, torch.full_like(k2, -1.0))
        t = k2.argmax(dim=1)
        return torch.gather(flat, 1, self.perm[t]).reshape(b, 1, self.size, self.size)


class _Exported(nn.Module):
    """uint8 images (batch, size, size) -> probabilities, the graph that ships."""

    def __init__(self, net, canonical=None):
        super().__init__()
        self.net = net
        self.canonical = canonical

    def forward(self, images):
        x = images.unsqueeze(1).to(torch.float32)
        if self.canonical is not None:
            x = self.canonical(x)
        return torch.softmax(self.net(x), dim=1)


def confusion_matrix(true, pred, labels):
    """Counts ``C[i, j]`` of samples of class ``labels[i]`` predicted as ``labels[j]``."""
    labels = np.asarray(sorted(labels))
    true, pred = np.asarray(true), np.asarray(pred)
    for what, v in (("true", true), ("predicted", pred)):
        if not np.all(np.isin(v, labels)):
            extra = sorted(set(v.tolist()) - set(labels.tolist()))
            raise ValueError(f"{what} labels {extra} are not in {labels.tolist()}")
    t = np.searchsorted(labels, true)
    p = np.searchsorted(labels, pred)
    return np.bincount(t * len(labels) + p, minlength=len(labels) ** 2).reshape(len(labels), len(labels))


def plot_confusion(cm, labels, title=""):
    """Figure of a confusion matrix, rows = true class, columns = predicted, in percent of the row."""
    import matplotlib  # lazy: 0.5-1 s to import, and pyplot must come after the backend choice

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt  # lazy, as matplotlib above

    cm = np.asarray(cm, dtype=np.float64)
    pct = 100 * cm / np.maximum(cm.sum(axis=1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(1.1 * len(labels) + 1.5, 1.1 * len(labels) + 1))
    ax.imshow(pct, cmap="Blues", vmin=0, vmax=100)
    for i in range(len(labels)):
        for j in range(len(labels)):
            ax.text(
                j,
                i,
                f"{pct[i, j]:.1f}%\n{int(cm[i, j])}",
                ha="center",
                va="center",
                color="white" if pct[i, j] > 60 else "black",
                fontsize=8,
            )
    ax.set_xticks(range(len(labels)), labels)
    ax.set_yticks(range(len(labels)), labels)
    ax.set_xlabel("predicted label")
    ax.set_ylabel("true label")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def _augment(x, gen):
    """Random multiple-of-90-degree turn and mirror of a batch (same for the whole batch)."""
    k = int(torch.randint(0, 4, (1,), generator=gen))
    if k:
        x = torch.rot90(x, k, dims=(2, 3))
    if int(torch.randint(0, 2, (1,), generator=gen)):
        x = torch.flip(x, dims=(3,))
    return x.contiguous()  # a rotated view has strides that slow the convolutions down


def _evaluate(net, images, labels_idx, batch=4096):
    net.eval()
    loss, correct = 0.0, 0
    with torch.no_grad():
        for b0 in range(0, len(images), batch):
            x = images[b0 : b0 + batch].unsqueeze(1).float()
            y = labels_idx[b0 : b0 + batch]
            out = net(x)
            loss += float(nn.functional.cross_entropy(out, y, reduction="sum"))
            correct += int((out.argmax(1) == (y.argmax(1) if y.ndim == 2 else y)).sum())  # soft targets: best
    net.train()
    return loss / max(len(images), 1), correct / max(len(images), 1)


def train(
    out,
    labels=(3, 4, 5, 6),
    per_class=20000,
    name="model",
    size=64,
    params=None,
    seed=0,
    batch_size=128,
    lr=3e-3,
    max_epochs=30,
    patience=4,
    eval_every=None,
    max_steps=None,
    augment=True,
    threads=2,
    progress=False,
    notes="",
    source="synthetic",
    canonical=False,
    ranked_params=None,
    rank_kwargs=None,
    temperature=None,
    decision="label",
    symmetric_raster=None,
):
    """Generate the dataset, train the paper's CNN, export and test it.

    Parameters
    ----------
    out : str or Path
        Output directory (created); receives ``<name>.onnx``, ``<name>.json``,
        ``<name>.png``.
    labels : sequence of int, default (3, 4, 5, 6)
    per_class : int, default 20000
        Samples per class before the 60/20/20 split.
    name : str, default "model"
    size : int, default 64
    params : polyrefine.shapes.ShapeParams, optional
    seed : int, default 0
        Seeds the dataset, the split, the initialization and the batch order.
    batch_size : int, default 128
    lr : float, default 3e-3
        Adam learning rate.
    max_epochs : int, default 30
    patience : int, default 4
        Early stopping: evaluations without improvement of the validation loss.
    eval_every : int, optional
        Training steps between validations (default: once per epoch).
    max_steps : int, optional
        Stop after this many training steps (used for the deliberately
        undertrained ``cnn4-weak``).
    augment : bool, default True
        Random 90-degree turns and mirrors of each batch.
    threads : int, default 2
        ``torch.set_num_threads``.
    progress : bool, default False
        Show a progress bar (rich).
    notes : str
        Free text stored in the metadata.
    source : {"synthetic", "ranked"}, default "synthetic"
        ``"synthetic"``: perturbed regular polygons labelled by their corner count
        (:func:`polyrefine.shapes.generate`, the paper's dataset); ``"ranked"``: real cells of the
        project's meshes and their refinements labelled by the refinement that serves them best
        (:func:`polyrefine.labeling.dataset`; ``per_class`` is then an upper bound, the rarest label
        may have fewer cells: its training cells are repeated so that every class weighs the same).
    canonical : bool, default False
        Put the parameter-free :class:`Canonical` pose layer before the network (and in the exported
        graph): the output is then exactly invariant under rotations by multiples of 90 degrees and
        mirrors of the image, and the random turns of ``augment`` are a no-op (every turned copy of an
        image has the same canonical image), so they are skipped.
    symmetric_raster : bool, optional
        Rasterize with ``symmetric=True`` (:func:`polyrefine.raster.rasterize`: the image exactly a
        function of the cell's shape, turned and mirrored with it), recorded in the metadata as
        ``"raster": "symmetric"`` so that the classifier rasterizes the same way. Default: ``canonical``.
    ranked_params : dict, optional
        Overrides of :data:`polyrefine.labeling.DATASET_DEFAULTS` (``source="ranked"``).
    rank_kwargs : dict, optional
        Arguments of :func:`polyrefine.labeling.rank_cells` (``source="ranked"``).
    temperature : float, optional
        ``source="ranked"`` only: train on soft targets ``softmax(score / temperature)`` over the distinct
        candidate labels of each cell (:attr:`polyrefine.labeling.Ranking.candidates`) instead of the best
        label alone, so that a near-tie costs little and a label whose rule refines the cell badly is
        pushed down in proportion to how badly (docs/design.md#error-per-unknown). None: cross-entropy on the best
        label.
    decision : {"label", "rule", "guarded"}, default "label"
        Recorded in the metadata: how the shipped classifier picks a label
        (:func:`polyrefine.classify.base.decide`); ``"rule"`` sums the probabilities of the labels
        that are one refinement rule for the polygon (labels >= its vertex count, docs/design.md#corners-first);
        ``"guarded"`` picks as ``"rule"`` does and records that the refinement engine guards the rule (it takes the
        next most probable rule of a cell that it does not shrink, docs/design.md#rule-guard). The test accuracy and
        confusion matrix are measured with the classifier's own pick.

    Returns
    -------
    dict
        The metadata written to ``<name>.json``.
    """
    labels = sorted(int(L) for L in labels)
    if decision not in DECISIONS:
        raise ValueError(f"decision must be one of {', '.join(DECISIONS)}, got {decision!r}")
    if len(labels) < 2:
        raise ValueError(f"need at least two labels, got {labels}")
    if per_class < 5:
        raise ValueError(f"per_class must be >= 5 so that every split is non-empty, got {per_class}")
    params = shapes.ShapeParams() if params is None else params
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(int(threads))
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng(seed)
    symmetric_raster = bool(canonical) if symmetric_raster is None else bool(symmetric_raster)
    t_start = time.perf_counter()
    cpu_start = time.process_time()

    if source == "synthetic":
        data = shapes.generate(labels, per_class, params=params, rng=rng)
        dataset_meta = {
            "generator": "polyrefine.shapes.generate",
            "per_class": int(per_class),
            "params": params.to_dict(),
        }
    elif source == "ranked":
        data, dataset_meta = labeling.dataset(
            labels,
            per_class,
            params=ranked_params,
            rng=rng,
            size=size,
            rank_kwargs=rank_kwargs,
            balance="repeat",
            symmetric=symmetric_raster,
        )
        missing = sorted(set(labels) - set(np.unique(data.labels).tolist()))
        if missing or min(dataset_meta["label_counts"].values()) < 5:
            raise ValueError(
                f"the ranked dataset has too few cells of labels {missing or labels}: "
                f"{dataset_meta['label_counts_unique']}"
            )
    else:
        raise ValueError(f"source must be 'synthetic' or 'ranked', got {source!r}")
    images = torch.from_numpy(raster.rasterize(data.ragged(), size=size, symmetric=symmetric_raster))
    y = torch.from_numpy(np.searchsorted(labels, data.labels))
    tr, va, te = (torch.from_numpy(i) for i in split_indices(data.labels, rng=rng))
    canon = Canonical(size) if canonical else None
    net_in = images
    if canon is not None:
        with torch.no_grad():
            net_in = (
                torch.cat(
                    [
                        canon(images[b0 : b0 + 4096].unsqueeze(1).float()).squeeze(1).to(torch.uint8)
                        for b0 in range(0, len(images), 4096)
                    ]
                )
                if len(images)
                else images
            )
        augment = False
    counts = np.bincount(y[tr].numpy(), minlength=len(labels))
    if source == "ranked" and counts.min() < counts.max():
        # repeat the training cells of the rarer labels (seeded) so that every class weighs the same
        extra = [
            torch.from_numpy(rng.choice(tr.numpy()[y[tr].numpy() == c], size=int(counts.max() - counts[c])))
            for c in range(len(labels))
            if counts[c] < counts.max()
        ]
        tr_used = torch.cat([tr] + extra)
    else:
        tr_used = tr
    x_tr, y_tr, x_va, y_va = net_in[tr_used], y[tr_used], net_in[va], y[va]
    if temperature is not None:
        if source != "ranked" or data.scores is None:
            raise ValueError("temperature needs the scores of the ranked dataset (source='ranked')")
        if not temperature > 0:
            raise ValueError(f"temperature must be > 0, got {temperature}")
        # soft targets: softmax of the distinct candidates' scores; -inf (not a candidate) gets 0
        sc = torch.from_numpy(data.scores / float(temperature))
        soft = torch.softmax(sc - sc.max(dim=1, keepdim=True).values, dim=1).float()
        y_tr, y_va = soft[tr_used], soft[va]
    t_data = time.perf_counter() - t_start
    log.info(
        "dataset: %d images in %.1f s (%s)",
        len(images),
        t_data,
        {
            k: dataset_meta[k]
            for k in ("label_counts", "label_counts_unique", "n_unique", "n_ranked")
            if k in dataset_meta
        },
    )

    net = PaperCNN(len(labels), size)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    steps_per_epoch = (len(x_tr) + batch_size - 1) // batch_size
    eval_every = steps_per_epoch if eval_every is None else int(eval_every)
    total_steps = (
        max_epochs * steps_per_epoch if max_steps is None else min(int(max_steps), max_epochs * steps_per_epoch)
    )
    best = (np.inf, None, 0)
    history = []
    bad = 0
    step = 0
    stopped = "max_epochs" if max_steps is None else "max_steps"
    bar = None
    if progress:
        bar = Progress(
            TextColumn("training"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total} steps {task.fields[info]}"),
            TimeElapsedColumn(),
        )
        bar.start()
        task = bar.add_task("train", total=total_steps, info="")
    t0 = time.perf_counter()
    net.train()
    try:
        while step < total_steps and stopped != "early":
            perm = torch.randperm(len(x_tr), generator=gen)
            for b0 in range(0, len(perm), batch_size):
                idx = perm[b0 : b0 + batch_size]
                xb = x_tr[idx].unsqueeze(1).float()
                if augment:
                    xb = _augment(xb, gen)
                loss = nn.functional.cross_entropy(net(xb), y_tr[idx])
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                step += 1
                if bar is not None:
                    bar.update(task, advance=1)
                if step % eval_every == 0 or step == total_steps:
                    v_loss, v_acc = _evaluate(net, x_va, y_va)
                    history.append({"step": step, "val_loss": v_loss, "val_accuracy": v_acc})
                    log.info("step %d: validation loss %.4f accuracy %.4f", step, v_loss, v_acc)
                    if bar is not None:
                        bar.update(task, info=f"val acc {v_acc:.3f}")
                    if v_loss < best[0]:
                        best = (v_loss, {k: v.clone() for k, v in net.state_dict().items()}, step)
                        bad = 0
                    else:
                        bad += 1
                        if bad >= patience:
                            stopped = "early"
                            break
                if step >= total_steps:
                    break
    finally:
        if bar is not None:
            bar.stop()
    if best[1] is not None:
        net.load_state_dict(best[1])
    net.eval()
    t_train = time.perf_counter() - t0

    onnx_path = out / f"{name}.onnx"
    example = torch.zeros((2, size, size), dtype=torch.uint8)
    with warnings.catch_warnings():
        # the TorchScript exporter is deprecated in favour of dynamo, which needs onnxscript;
        # it still produces a plain opset-17 graph with a dynamic batch axis
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            _Exported(net, canon).eval(),
            (example,),
            str(onnx_path),
            input_names=["images"],
            output_names=["probabilities"],
            dynamic_axes={"images": {0: "batch"}, "probabilities": {0: "batch"}},
            opset_version=17,
            dynamo=False,
        )

    # test with the exported file on ONNX Runtime: the numbers describe what ships
    t1 = time.perf_counter()
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    x_te = images[te].numpy()
    proba = np.concatenate([sess.run(None, {"images": x_te[b0 : b0 + 4096]})[0] for b0 in range(0, len(x_te), 4096)])
    pred = decide(proba, labels, data.subset(te.numpy()).ragged(), decision)
    true = data.labels[te.numpy()]
    cm = confusion_matrix(true, pred, labels)
    acc = float(np.trace(cm) / cm.sum())
    with torch.no_grad():
        ref = torch.softmax(net(net_in[te[:256]].unsqueeze(1).float()), 1).numpy()
    max_dev = float(np.abs(ref - proba[:256]).max())
    t_test = time.perf_counter() - t1
    total = time.perf_counter() - t_start

    fig = plot_confusion(cm, labels, f"{name}: test accuracy {100 * acc:.1f}% ({len(te)} images)")
    fig.savefig(out / f"{name}.png", dpi=110)
    import matplotlib.pyplot as plt  # lazy, as in plot_confusion

    plt.close(fig)

    meta = {
        "name": name,
        "format": "polyrefine-cnn/1",
        "onnx_file": onnx_path.name,
        "sha256": sha256_file(onnx_path),
        "labels": labels,
        "image_size": size,
        "input": {
            "name": "images",
            "dtype": "uint8",
            "shape": ["batch", size, size],
            "meaning": "polyrefine.raster.rasterize images, 1 inside",
        },
        "raster": "symmetric" if symmetric_raster else "plain",
        "output": {"name": "probabilities", "shape": ["batch", len(labels)]},
        "architecture": "paper CNN: 6 x (Conv3x3-BatchNorm-ReLU), MaxPool2x2 after blocks 1-5, "
        "features 2-4-8-16-32-64, Linear, Softmax",
        "dataset": {
            **dataset_meta,
            "split": [0.6, 0.2, 0.2],
            "n_train": len(tr),
            "n_val": len(va),
            "n_test": len(te),
            **({"n_train_balanced": len(tr_used)} if len(tr_used) != len(tr) else {}),
        },
        "canonical_pose": None
        if canon is None
        else "polyrefine.train.Canonical: each image mapped to the member of its 8-symmetry orbit with the largest "
        "integer key (exactly invariant under 90-degree turns and mirrors)",
        "seed": int(seed),
        "training": {
            "optimizer": "Adam",
            "lr": lr,
            "batch_size": batch_size,
            "augment": bool(augment),
            "loss": "cross-entropy on the best label"
            if temperature is None
            else f"cross-entropy on softmax(candidate scores / {temperature})",
            "temperature": temperature,
            "max_epochs": max_epochs,
            "patience": patience,
            "eval_every": eval_every,
            "max_steps": max_steps,
            "steps": step,
            "best_step": best[2],
            "stopped": stopped,
            "history": history,
            "threads": int(threads),
            "torch": torch.__version__,
        },
        "decision": decision,
        "test_accuracy": acc,
        "confusion_matrix": cm.tolist(),
        "onnx_vs_torch_max_abs_diff": max_dev,
        "time_s": {
            "dataset": round(t_data, 2),
            "train": round(t_train, 2),
            "test": round(t_test, 2),
            "total": round(total, 2),
            "cpu": round(time.process_time() - cpu_start, 2),
        },
        "notes": notes,
    }
    with open(out / f"{name}.json", "w") as f:
        json.dump(meta, f, indent=1)
    log.info("%s: test accuracy %.4f, total %.1f s", name, acc, total)
    return meta
