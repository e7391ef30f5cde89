"""Progress display for the reproduction run.

The protocol :func:`polyrefine.reproduce.compute` and the sections expect:
``add(description, total) -> task``, ``advance(task, n=1)``,
``describe(task, description)``. :class:`RichProgress` shows rich progress
bars on stderr; :class:`NullProgress` shows nothing.
"""

from __future__ import annotations

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

__all__ = ["RichProgress", "NullProgress"]


class NullProgress:
    """The progress protocol, doing nothing."""

    def add(self, description, total):
        return None

    def advance(self, task, n=1):
        pass

    def describe(self, task, description):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return None


class RichProgress:
    """One bar per section; use as a context manager."""

    def __init__(self, console=None):
        self._progress = Progress(
            TextColumn("[progress.description]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=console or Console(stderr=True),
        )
        self._base = {}
        self._left = {}

    def __enter__(self):
        self._progress.__enter__()
        return self

    def __exit__(self, *exc):
        return self._progress.__exit__(*exc)

    def add(self, description, total):
        task = self._progress.add_task(description, total=total)
        self._base[task] = description.split(":")[0]
        self._left[task] = total
        return task

    def advance(self, task, n=1):
        self._progress.advance(task, n)
        self._left[task] -= n
        if self._left[task] <= 0:  # a finished bar shows its section name only
            self._progress.update(task, description=self._base[task])

    def describe(self, task, description):
        self._progress.update(task, description=description)
