"""Report section "Sample cells refined by each strategy" (labels 3..6, the paper's figure).

Record: ``results.json["sample_cells"]``: per label, the cell picked, its vertex count, ``cnn4``'s label and
probability, and the children each strategy gives it.
"""

from __future__ import annotations

import numpy as np

from ... import classify
from ...mesh import PolyMesh
from ...refinement import refine as refine_mesh
from .. import figures
from ..constants import SAMPLE_STRATEGIES
from ..jobs import FigureJob, Task
from ..markdown import LABEL, img, table
from ..records import SectionRecord

__all__ = ["NAME", "TITLE", "compute", "draw", "render", "pick_samples"]

NAME = "samples"
TITLE = "Sample cells refined by each strategy"


def _single_cell(polygon) -> PolyMesh:
    poly = np.asarray(polygon, dtype=float)
    return PolyMesh(poly, [list(range(len(poly)))])


def _regular_with_extra(label: int) -> np.ndarray:
    """A regular ``label``-gon with one aligned extra vertex on its first edge (a hanging node)."""
    t = 2 * np.pi * np.arange(label) / label + np.pi / 2
    p = np.c_[0.5 + 0.4 * np.cos(t), 0.5 + 0.4 * np.sin(t)]
    return np.insert(p, 1, 0.5 * (p[0] + p[1]), axis=0)


def pick_samples(pool: list, clf, labels=(3, 4, 5, 6)) -> dict:
    """For each label, the pooled cell the CNN gives that label most confidently.

    Cells with more vertices than their label (aligned vertices, the case the
    paper's figure illustrates) are preferred. Falls back to a regular
    polygon with one hanging node when no cell of the pool has the label.
    """
    polygons = [p for _, p in pool]
    proba = np.asarray(clf.predict_proba(polygons))
    pred = np.asarray(clf.labels)[np.argmax(proba, axis=1)]
    nverts = np.array([len(p) for p in polygons])
    out = {}
    for L in labels:
        idx = np.flatnonzero(pred == L)
        if idx.size:
            col = list(clf.labels).index(L)
            key = np.lexsort((np.arange(idx.size), -proba[idx, col], -(nverts[idx] > L).astype(int)))
            i = int(idx[key[0]])
            out[L] = {"source": pool[i][0], "polygon": polygons[i], "probability": float(proba[i, col])}
        else:
            out[L] = {
                "source": f"regular {L}-gon with one hanging node (no pooled cell was classified {L})",
                "polygon": _regular_with_extra(L),
                "probability": None,
            }
    return out


def compute(study, progress=None, n_jobs=1) -> SectionRecord:
    """ONNX Runtime runs in this process: after every worker pool has forked (see the section order)."""
    cnn4 = classify.load("cnn4")
    pool = []
    for m in study.names:
        pool += [(f"{m} initial cell {i}", p) for i, p in enumerate(study.coarse[m].polygons())]
        once = study.uniform[("cnn4", m, "mp")][1]
        pool += [(f"{m} after one MP step, cell {i}", p) for i, p in enumerate(once.polygons())]
    out, samples = {}, {}
    for L, info in pick_samples(pool, cnn4).items():
        cell = _single_cell(info["polygon"])
        refined = {s: refine_mesh(cell, strategy=s, classifier=None if s == "mp" else cnn4) for s in SAMPLE_STRATEGIES}
        samples[L] = {"polygon": info["polygon"], **refined}
        out[str(L)] = {
            "source": info["source"],
            "n_vertices": int(len(info["polygon"])),
            "cnn4_probability": info["probability"],
            "predicted": int(np.asarray(cnn4.predict([info["polygon"]]))[0]),
            "children": {s: int(r.n_cells) for s, r in refined.items()},
        }
    return SectionRecord(results={"sample_cells": out}, data={"samples": samples})


def draw(record, folder) -> list:
    return [
        Task(
            "sample_cells",
            1,
            FigureJob(figures.sample_cells, (record.data["samples"],), folder / "figures" / "sample_cells.png"),
        )
    ]


def render(results: dict) -> list:
    rows = [
        [L_, c["source"], c["n_vertices"], c["predicted"]] + [c["children"][s] for s in SAMPLE_STRATEGIES]
        for L_, c in results["sample_cells"].items()
    ]
    return [
        "For each label L = 3..6, the cell of the coarse meshes (or of their first MP refinement, which adds "
        "aligned vertices) that `cnn4` gives label L most confidently, preferring cells with more vertices "
        "than L; black dots are the cell's vertices. Rows: " + ", ".join(LABEL[s] for s in SAMPLE_STRATEGIES) + ".\n",
        img(results.get("figures", {}), "sample_cells", "sample cells") + "\n",
        table(["label", "cell", "vertices", "cnn4 label"] + [f"{LABEL[s]} children" for s in SAMPLE_STRATEGIES], rows)
        + "\n",
    ]
