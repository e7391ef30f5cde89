"""Corner counting: the number of vertices whose turning angle exceeds a threshold."""

from __future__ import annotations

import numpy as np

from .base import check_labels, ragged_input

__all__ = ["CornerClassifier", "turning_angles"]


def turning_angles(xy, offsets):
    """Turning angle at every vertex, in degrees, shape (n_idx,).

    The angle between the incoming and the outgoing edge, positive for a
    left turn; ``180 - interior angle`` at a convex corner of a
    counter-clockwise polygon, 0 at an aligned (hanging) vertex, negative at
    a reflex corner.
    """
    nxt = np.arange(1, len(xy) + 1)
    nxt[offsets[1:] - 1] = offsets[:-1]
    prv = np.arange(-1, len(xy) - 1)
    prv[offsets[:-1]] = offsets[1:] - 1
    a = xy - xy[prv]
    b = xy[nxt] - xy
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    dot = np.sum(a * b, axis=1)
    return np.degrees(np.arctan2(cross, dot))


class CornerClassifier:
    """Label = number of corners, clipped to the label range.

    A vertex is a corner when the absolute turning angle of the boundary at it
    exceeds ``threshold`` degrees; aligned (hanging) vertices turn by 0 and
    are never corners. The count is clipped to ``[min(labels), max(labels)]``.

    Parameters
    ----------
    labels : sequence of int, default (3, 4, 5, 6)
    threshold : float, optional
        Turning angle in degrees. Default: half the turning angle of the
        regular polygon with the most sides, ``180 / max(labels)`` (30 degrees
        for labels 3..6): the corners of every class turn at least twice
        that, a perturbed straight boundary much less.

    Notes
    -----
    ``predict_proba`` is the one-hot encoding of ``predict`` (the method has
    no notion of confidence).
    """

    def __init__(self, labels=(3, 4, 5, 6), threshold=None):
        self.labels = check_labels(labels)
        self.threshold = 180.0 / max(self.labels) if threshold is None else float(threshold)
        if not 0 < self.threshold < 180:
            raise ValueError(f"threshold must lie in (0, 180) degrees, got {threshold}")

    def __repr__(self):
        return f"CornerClassifier(labels={self.labels}, threshold={self.threshold:g})"

    def count(self, polygons):
        """Number of corners of each polygon, shape (n,), int64 (not clipped)."""
        xy, offsets = ragged_input(polygons)
        if len(offsets) == 1:
            return np.zeros(0, dtype=np.int64)
        corner = np.abs(turning_angles(xy, offsets)) > self.threshold
        return np.add.reduceat(corner.astype(np.int64), offsets[:-1])

    def predict(self, polygons):
        """Clipped corner counts, shape (n,), int64 (each one of ``labels`` if they are consecutive)."""
        c = np.clip(self.count(polygons), self.labels[0], self.labels[-1])
        labels = np.asarray(self.labels)
        # labels need not be consecutive: take the nearest one (ties to the smaller)
        return labels[np.abs(c[:, None] - labels[None, :]).argmin(axis=1)]

    def predict_proba(self, polygons):
        """One-hot rows, shape (n, len(labels))."""
        pred = self.predict(polygons)
        return (pred[:, None] == np.asarray(self.labels)[None, :]).astype(np.float64)
