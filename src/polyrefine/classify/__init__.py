"""Shape classifiers: which regular polygon does a cell look like? (docs/design.md#classifiers)

Every classifier follows :class:`Classifier`: ``predict(polygons)`` returns
one label per polygon, the number of sides of the class (3 = triangle, ...),
``predict_proba(polygons)`` an ``(n, len(labels))`` array of scores, and
``labels`` the classes. ``polygons`` is a list of ``(k, 2)`` arrays
(counter-clockwise), a :class:`~polyrefine.mesh.PolyMesh`, or anything with a
``polygons()`` method.

- :class:`CNNClassifier`: the paper's CNN on rasterized images, run by ONNX
  Runtime; :func:`load` gives the shipped models ``"cnn4-ranked"`` (labels
  3..6, trained on outcome-ranked labels of real cells; its labels do not
  change under the square's eight symmetries: the library's :data:`DEFAULT`),
  the paper's ``"cnn4"`` (labels 3..6), ``"cnn6"`` (3..8) and ``"cnn4-weak"``
  (3..6, deliberately undertrained, about 80% test accuracy), or a model
  directory trained by the user (``polyrefine train --out DIR``). Importing
  this package never imports PyTorch.
- :class:`ProcrustesClassifier`: shape analysis, nearest regular polygon in
  full Procrustes distance.
- :class:`CornerClassifier`: count of corners whose turning angle exceeds a
  threshold.

:func:`resolve` is the one place that turns what a user passes as
``classifier=`` (None, a name, a path, an object) into a classifier; refine,
adapt and the command line all use it, and it keeps one process-wide cache
of the classifiers it loaded by name.

Examples
--------
>>> import numpy as np
>>> from polyrefine import classify
>>> clf = classify.load("cnn4")
>>> t = np.linspace(0, 2 * np.pi, 5)[:-1]
>>> square = np.c_[np.cos(t), np.sin(t)]
>>> clf.predict([square]).tolist()
[4]
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputError
from .base import Classifier
from .cnn import CNNClassifier, read_metadata
from .corner import CornerClassifier
from .procrustes import ProcrustesClassifier

__all__ = [
    "Classifier",
    "CNNClassifier",
    "ProcrustesClassifier",
    "CornerClassifier",
    "load",
    "resolve",
    "DEFAULT",
    "available",
    "MODELS_DIR",
    "CLASSICAL",
    "read_metadata",
]

#: Folder of the shipped models (``<name>.onnx`` + ``<name>.json`` + ``<name>.png``).
MODELS_DIR = Path(__file__).resolve().parent / "models"

#: Classical classifiers reachable by name through :func:`load` (default labels 3..6).
CLASSICAL = {"procrustes": ProcrustesClassifier, "corner": CornerClassifier}


#: The classifier that ``resolve(None)`` gives: ``cnn4-ranked``, whose labels are invariant under the square's
#: symmetries, so that a refined mesh turns and mirrors with its mesh (the engine's guard checks every rule it
#: picks). The paper's classifier ``cnn4`` stays loadable by name; ``polyrefine reproduce`` uses it for the
#: paper's claims.
DEFAULT = "cnn4-ranked"

# (process id, name) -> classifier loaded by resolve(). The process id keeps a forked worker (reproduce's
# process pool) from using its parent's ONNX Runtime session, which is not fork-safe: the child loads its
# own, and the parent's entry is never released in the child (no session destructor runs after the fork).
_CACHE: dict = {}


def resolve(classifier=None):
    """The classifier meant by a ``classifier=`` argument.

    Parameters
    ----------
    classifier : None, str, os.PathLike or object with ``predict(polygons)``
        None: the shipped :data:`DEFAULT` ("cnn4-ranked"); a name accepted by
        :func:`load` (a shipped model or a classical classifier); the path of
        a model directory, ``.json`` or ``.onnx``; an object with a
        ``predict`` method, returned as it is.

    Returns
    -------
    Classifier
        Loaded by name at most once per process (one cache for the whole
        library; a forked process loads its own); a model loaded from a path is loaded afresh on every call.
        A loaded model has made one tiny prediction, so that its runtime's
        lazy start-up is not counted as classification time.

    Raises
    ------
    InputError
        An unknown name or a missing path (the message lists the valid
        names), or an object without ``predict``.
    """
    if classifier is None:
        classifier = DEFAULT
    if isinstance(classifier, (str, os.PathLike)):
        key = (os.getpid(), classifier) if isinstance(classifier, str) and classifier in available() else None
        if key is not None and key in _CACHE:
            return _CACHE[key]
        clf = load(classifier)
        # one tiny prediction so that lazy runtime initialisation is not timed as classification
        clf.predict([np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])])
        if key is not None:
            _CACHE[key] = clf
        return clf
    if not callable(getattr(classifier, "predict", None)):
        raise InputError(
            f"classifier must be None, a model name ({', '.join(available())}), a model path or an object with "
            f"a predict(polygons) method, got {type(classifier).__name__}"
        )
    return classifier


def available():
    """Names accepted by :func:`load`: the shipped CNN models, then the classical classifiers."""
    shipped = sorted(p.stem for p in MODELS_DIR.glob("*.json"))
    return shipped + sorted(CLASSICAL)


def _model_json(path):
    path = Path(path)
    if path.is_dir():
        found = sorted(path.glob("*.json"))
        if len(found) != 1:
            what = "no" if not found else f"{len(found)}"
            raise InputError(
                f"model directory {path} holds {what} metadata files (*.json); pass the one to use"
                + (f": {', '.join(p.name for p in found)}" if found else "")
            )
        return found[0]
    if path.suffix == ".onnx":
        return path.with_suffix(".json")
    return path


def load(name_or_path, **kwargs):
    """A ready classifier by name or from a trained model's files.

    Parameters
    ----------
    name_or_path : str or Path
        ``"cnn4-ranked"``, ``"cnn4"``, ``"cnn6"``, ``"cnn4-weak"`` (shipped CNNs),
        ``"procrustes"`` or ``"corner"`` (classical, labels 3..6 unless
        ``labels=`` is given), or the path of a model directory (holding one
        ``*.json``), of its ``.json`` or of its ``.onnx`` file.
    **kwargs
        Passed to the classifier (e.g. ``threads=``, ``batch_size=`` for a
        CNN, ``labels=`` for a classical one).

    Returns
    -------
    Classifier

    Raises
    ------
    InputError
        Unknown name (the message lists the valid ones), missing files, or an
        ONNX file whose sha256 does not match its metadata.
    """
    if isinstance(name_or_path, str) and name_or_path in CLASSICAL:
        return CLASSICAL[name_or_path](**kwargs)
    if isinstance(name_or_path, str) and (MODELS_DIR / f"{name_or_path}.json").is_file():
        return CNNClassifier(MODELS_DIR / f"{name_or_path}.json", **kwargs)
    path = Path(name_or_path)
    if path.exists():
        return CNNClassifier(_model_json(path), **kwargs)
    raise InputError(
        f"unknown classifier {str(name_or_path)!r}: use one of {', '.join(available())} or a model directory"
    )
