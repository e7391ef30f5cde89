"""Which CNN model files polyrefine trusts, and the checks every model passes when it is loaded.

Shipped models (the files of :data:`MODELS_DIR`, loaded by name or by path)
are trusted only when their ONNX file has the sha256 pinned here in the code
(:data:`PINNED`), and their metadata names the pinned labels and image
size: the sha256 recorded in a model's JSON protects against a damaged copy,
not against an edited one (whoever edits the weights can edit the JSON too).

Any other model (a folder written by ``polyrefine train``) is loaded with
``trusted = False``: its ONNX file is checked against the sha256 of its own
metadata only. Every model, trusted or not, must

- name an ``onnx_file`` inside the metadata file's folder (no ``..``, no
  absolute path, no symbolic link leading out);
- give ``labels`` as at least two strictly increasing integers >= 3 (never
  re-sorted: the order is the order of the network's outputs);
- give a positive integer ``image_size`` equal to the ONNX input's image size,
  and as many outputs as labels;
- name its rasterization, if at all, as one of :data:`RASTERS`;
- be an ONNX file polyrefine's kernels (the paper's architecture) or ONNX
  Runtime (any graph; optional, extra ``onnx``) can load.

Every failure raises :class:`~polyrefine.errors.ModelError` naming the file.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
from pathlib import Path

from ..errors import ModelError

__all__ = [
    "PINNED",
    "RASTERS",
    "MODELS_DIR",
    "FORMAT",
    "read_metadata",
    "open_session",
    "import_onnxruntime",
    "has_onnxruntime",
    "check_session",
    "check_outputs",
    "sha256_file",
]

#: Rasterizations a model may name in its metadata ``"raster"`` (absent: "plain"):
#: :func:`polyrefine.raster.rasterize` with ``symmetric=False`` or True.
RASTERS = ("plain", "symmetric")

#: Folder of the shipped models.
MODELS_DIR = Path(__file__).resolve().parent / "models"

#: Metadata format written by :func:`polyrefine.train.train`.
FORMAT = "polyrefine-cnn/1"

#: The shipped models: name -> (sha256 of NAME.onnx, labels, image_size). A re-trained shipped model needs
#: its new line here (``sha256sum src/polyrefine/classify/models/*.onnx``).
PINNED = {
    "cnn4": ("4df8b0c82bade5c2b54d77e87e6c8ba7e85b3842b8c36e7ab39e3010ebe67368", (3, 4, 5, 6), 64),
    "cnn4-ranked": ("d4a11626e4c025fc66f2af880637b8b37034149384ab3836cf51824b19bef809", (3, 4, 5, 6), 64),
    "cnn4-weak": ("db042c0cb12c68e12124897e3a31e36cb8b05f1f8424da71d1d68cf43721178a", (3, 4, 5, 6), 64),
    "cnn6": ("a3c66ac59e7f79f3ac153a6d30957c19ffd5000571c34764fa7a5a824b539047", (3, 4, 5, 6, 7, 8), 64),
}


def sha256_file(path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _labels(meta, json_path):
    labels = meta["labels"]
    if not isinstance(labels, list) or not all(_is_int(L) for L in labels):
        raise ModelError(f"model metadata {json_path}: labels must be a list of integers, got {labels!r}")
    if len(labels) < 2 or labels[0] < 3 or any(b <= a for a, b in zip(labels, labels[1:])):
        raise ModelError(
            f"model metadata {json_path}: labels must be at least two strictly increasing integers "
            f">= 3 (the order of the network's outputs), got {labels!r}"
        )
    return tuple(labels)


def _onnx_path(meta, json_path: Path) -> Path:
    name = meta["onnx_file"]
    if not isinstance(name, str) or not name:
        raise ModelError(f"model metadata {json_path}: onnx_file must be a file name, got {name!r}")
    folder = json_path.parent.resolve()
    path = json_path.parent / name
    if Path(name).is_absolute() or path.resolve().parent != folder:
        raise ModelError(
            f"model metadata {json_path}: onnx_file {name!r} lies outside the model's folder {folder}; "
            "the ONNX file must sit beside its metadata"
        )
    return path


def _shipped_name(json_path: Path):
    """The shipped model's name if ``json_path`` is a file of :data:`MODELS_DIR`, else None."""
    if json_path.resolve().parent == MODELS_DIR:
        return json_path.stem
    return None


def read_metadata(json_path):
    """A model's metadata, its verified ONNX file, and whether it is a trusted shipped model.

    Parameters
    ----------
    json_path : str or Path
        The ``<name>.json`` written by :func:`polyrefine.train.train`.

    Returns
    -------
    meta : dict
    onnx_path : Path
    trusted : bool
        True for a shipped model whose files match :data:`PINNED`.

    Raises
    ------
    ModelError
        Malformed metadata, an ONNX file missing, outside the model's folder
        or whose sha256 differs (from the pinned one for a shipped model,
        from the metadata's otherwise). The message names the file.
    """
    json_path = Path(json_path)
    try:
        with open(json_path) as f:
            meta = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelError(f"cannot read model metadata {json_path}: {exc}") from None
    if not isinstance(meta, dict):
        raise ModelError(f"model metadata {json_path} is not a JSON object")
    for key in ("onnx_file", "sha256", "labels", "image_size"):
        if key not in meta:
            raise ModelError(f"model metadata {json_path} lacks the key {key!r}")
    if meta.get("format", FORMAT) != FORMAT:
        raise ModelError(f"model metadata {json_path} has format {meta['format']!r}, expected {FORMAT!r}")
    labels = _labels(meta, json_path)
    size = meta["image_size"]
    if not _is_int(size) or size < 1:
        raise ModelError(f"model metadata {json_path}: image_size must be a positive integer, got {size!r}")
    if meta.get("raster", "plain") not in RASTERS:
        raise ModelError(
            f"model metadata {json_path}: raster must be one of {', '.join(RASTERS)}, got {meta['raster']!r}"
        )
    onnx_path = _onnx_path(meta, json_path)
    if not onnx_path.is_file():
        raise ModelError(f"model file {onnx_path} (named in {json_path.name}) does not exist")
    digest = sha256_file(onnx_path)
    shipped = _shipped_name(json_path)
    if shipped is not None:
        if shipped not in PINNED:
            raise ModelError(
                f"model {json_path} lies in polyrefine's own model folder but has no pinned sha256 in "
                "polyrefine.classify.trust.PINNED: refusing a shipped model the code does not know"
            )
        pin, pin_labels, pin_size = PINNED[shipped]
        if digest != pin:
            raise ModelError(
                f"shipped model file {onnx_path} was modified: sha256 {digest} differs from the "
                f"sha256 {pin} pinned in polyrefine (reinstall polyrefine)"
            )
        if labels != pin_labels or size != pin_size:
            raise ModelError(
                f"shipped model metadata {json_path} was modified: labels {list(labels)}, image_size "
                f"{size} differ from the pinned {list(pin_labels)}, {pin_size} (reinstall polyrefine)"
            )
    if digest != meta["sha256"]:
        raise ModelError(
            f"model file {onnx_path} is corrupt or was replaced: sha256 {digest} differs from "
            f"{meta['sha256']} in {json_path.name}"
        )
    return meta, onnx_path, shipped is not None


def import_onnxruntime(onnx_path, why=""):
    """The ``onnxruntime`` module (an optional dependency, extra ``onnx``).

    Raises
    ------
    ModelError
        Naming ``onnx_path``, ``why`` it needs ONNX Runtime and the extra to install, when it is not installed.
    """
    # deferred: an optional dependency, and its import cost, for the reference backend only
    try:
        import onnxruntime as ort
    except ImportError:
        raise ModelError(
            f"model file {onnx_path}: {why or 'the ONNX Runtime backend'} needs ONNX Runtime, which is not "
            "installed (pip install 'polyrefine[onnx]')"
        ) from None
    return ort


def has_onnxruntime() -> bool:
    """Whether the optional ONNX Runtime is installed (without importing it)."""
    try:
        return importlib.util.find_spec("onnxruntime") is not None
    except (ImportError, ValueError):  # an import hook that refuses it, a broken install
        return False


def open_session(onnx_path, options):
    """An ONNX Runtime session of ``onnx_path``; :class:`ModelError` naming the file if it is not a model."""
    ort = import_onnxruntime(onnx_path)
    try:
        return ort.InferenceSession(str(onnx_path), sess_options=options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # ONNX Runtime raises its own Fail/InvalidProtobuf/... types
        detail = " ".join(str(exc).split())[:300] or type(exc).__name__
        raise ModelError(f"model file {onnx_path} is not a loadable ONNX model ({detail})") from None


def check_session(session, meta, onnx_path) -> str:
    """Check a session against its metadata (input type and image size, number of outputs); the input's name."""
    inputs, outputs = session.get_inputs(), session.get_outputs()
    if len(inputs) != 1 or not outputs:
        raise ModelError(
            f"model file {onnx_path} has {len(inputs)} inputs and {len(outputs)} outputs, "
            "expected one image input and one output"
        )
    inp = inputs[0]
    if inp.type != "tensor(uint8)":
        raise ModelError(f"model file {onnx_path} takes {inp.type}, expected tensor(uint8) images")
    size = meta["image_size"]
    shape = list(inp.shape)
    if len(shape) != 3 or any(isinstance(d, int) and d != size for d in shape[1:]):
        raise ModelError(
            f"model file {onnx_path} takes images of shape {shape}, but its metadata says "
            f"image_size {size} (expected [batch, {size}, {size}])"
        )
    out = list(outputs[0].shape)
    if len(out) != 2:
        raise ModelError(f"model file {onnx_path} gives outputs of shape {out}, expected [batch, classes]")
    if isinstance(out[1], int):
        check_outputs(out[1], meta, onnx_path)
    return inp.name


def check_outputs(n_outputs, meta, onnx_path) -> None:
    """The network gives one score per label (any backend: pass the width of its last layer)."""
    n = len(meta["labels"])
    if int(n_outputs) != n:
        raise ModelError(
            f"model file {onnx_path} gives {n_outputs} class scores, but its metadata has {n} labels "
            f"{list(meta['labels'])}"
        )
