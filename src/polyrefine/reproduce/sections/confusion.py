"""Report section "Confusion matrices" of the shipped models, from their metadata.

Record: ``results.json["confusion"][model]``: labels, matrix, test accuracy (and the one the matrix
gives), test images. Its claims are ``cnn4_accuracy``, ``more_classes_less_accurate`` and ``weak_accuracy``.
"""

from __future__ import annotations

import numpy as np

from ... import classify
from ...errors import ModelError
from .. import figures
from ..constants import CONFUSION_MODELS
from ..jobs import FigureJob, Task
from ..markdown import ReportInput, img, table
from ..records import SectionRecord

__all__ = ["NAME", "TITLE", "compute", "draw", "render", "confusion"]

NAME = "confusion"
TITLE = "Confusion matrices"


def confusion(name: str) -> dict:
    """Confusion matrix, labels and accuracy of a shipped model, from its metadata."""
    clf = classify.load(name)
    meta = getattr(clf, "metadata", None)
    if meta is None:
        raise ModelError(f"classifier {name!r} carries no metadata with a confusion matrix")
    cm = meta.get("confusion_matrix", meta.get("confusion"))
    if cm is None:
        raise ModelError(f"the metadata of {name!r} has no confusion matrix")
    cm = np.asarray(cm, dtype=float)
    labels = [int(x) for x in meta.get("labels", getattr(clf, "labels", range(3, 3 + len(cm))))]
    acc = meta.get("test_accuracy", meta.get("accuracy"))
    if acc is None:
        acc = float(np.trace(cm) / cm.sum())
    acc = float(acc)
    if acc > 1.0:  # given in percent
        acc /= 100.0
    return {
        "labels": labels,
        "matrix": cm.tolist(),
        "accuracy": acc,
        "accuracy_from_matrix": float(np.trace(cm) / cm.sum()),
        "n_test": int(cm.sum()),
    }


def compute(study, progress=None, n_jobs=1) -> SectionRecord:
    """Loads the models in this process: after every worker pool has forked (see the section order)."""
    return SectionRecord(results={"confusion": {name: confusion(name) for name in CONFUSION_MODELS}})


def draw(record, folder) -> list:
    return [
        Task(f"confusion_{n}", 0.5, FigureJob(figures.confusion, (c, n), folder / "figures" / f"confusion_{n}.png"))
        for n, c in record.results["confusion"].items()
    ]


def render(results: dict) -> list:
    r = ReportInput.from_results(results)
    conf = r.results["confusion"]
    L = ["From the shipped models' metadata (their test splits: 20% of the synthetic dataset).\n"]
    for name in conf:
        L.append(img(r.figs, f"confusion_{name}", f"confusion {name}") + "\n")
    L.append(
        table(
            ["model", "labels", "test accuracy", "test images"],
            [[n, f"{c['labels'][0]}..{c['labels'][-1]}", f"{c['accuracy']:.1%}", c["n_test"]] for n, c in conf.items()],
        )
        + "\n"
    )
    for key in ("cnn4_accuracy", "more_classes_less_accurate", "weak_accuracy"):
        if key in r.claims:
            v = r.claims[key]
            L.append(f"- *{v.claim}* — rule: {v.rule}: **{v.verdict}**.")
    L.append("")
    return L
