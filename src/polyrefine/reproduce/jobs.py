"""The independent pieces of work of a reproduction run, and :func:`execute`, which runs them.

Each job is a small frozen dataclass that knows how to run itself
(``job.run()``); a :class:`Task` pairs a job with the key its result is
stored under and an estimate of its cost (the most expensive run first).
Jobs are picklable, so they run unchanged in worker processes.
"""

from __future__ import annotations

import contextlib
import contextvars
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any

from .. import adapt, distributed
from ..io import DEFERRED_SIGNALS, deferred_signals
from ..mesh import PolyMesh
from .records import Curve

__all__ = [
    "Task",
    "SequenceJob",
    "UniformRunJob",
    "AdaptiveRunJob",
    "FigureJob",
    "RunResult",
    "execute",
    "deferred_signals",
]


@dataclass(frozen=True)
class Task:
    """A job with the key of its result and its estimated cost (any unit; only the order matters)."""

    key: Any
    cost: float
    job: Any


@dataclass(frozen=True)
class RunResult:
    """What a convergence run gives: its curve, per-step timings and (adaptive runs) its meshes."""

    curve: Curve
    times: list
    meshes: list | None = None


def _times(hist: adapt.History) -> list:
    return [dict(s.times, n_classified=s.n_classified, n_cells=s.n_cells, ndofs=s.ndofs) for s in hist]


@dataclass(frozen=True)
class SequenceJob:
    """``steps`` uniform refinements of ``mesh``: ``(meshes, costs)`` of :func:`polyrefine.adapt.uniform_meshes`."""

    mesh: PolyMesh
    strategy: str
    steps: int
    classifier: str | None
    order: str

    def run(self):
        return adapt.uniform_meshes(self.mesh, self.strategy, self.steps, self.classifier, self.order)


@dataclass(frozen=True)
class UniformRunJob:
    """Solve on a given sequence of uniformly refined meshes (with the costs of their refinements)."""

    meshes: list
    costs: list
    problem: str
    method: str
    degree: int
    strategy: str
    classifier: str | None
    order: str

    def run(self) -> RunResult:
        hist = adapt.evaluate(
            self.meshes,
            self.problem,
            self.method,
            self.degree,
            costs=self.costs,
            strategy=self.strategy,
            classifier=self.classifier,
            order=self.order,
        )
        return RunResult(Curve.from_history(hist), _times(hist))


@dataclass(frozen=True)
class AdaptiveRunJob:
    """An adaptive run (:func:`polyrefine.adapt.run`) from ``mesh``."""

    mesh: PolyMesh
    problem: str
    method: str
    strategy: str
    steps: int
    fraction: float
    classifier: str | None
    degree: int
    order: str

    def run(self) -> RunResult:
        hist = adapt.run(
            self.mesh,
            self.problem,
            self.method,
            self.strategy,
            self.steps,
            self.fraction,
            self.classifier,
            self.degree,
            self.order,
        )
        return RunResult(Curve.from_history(hist), _times(hist), hist.meshes)


@dataclass(frozen=True)
class FigureJob:
    """Draw one figure: ``draw(*args, path=path, **kwargs)`` with a function of :mod:`.figures`."""

    draw: Callable
    args: tuple
    path: Any
    kwargs: dict = field(default_factory=dict)

    def run(self) -> str:
        self.draw(*self.args, path=self.path, **self.kwargs)
        return str(self.path)


def _run(job):
    return job.run()


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        return os.cpu_count() or 1


_PR_SET_PDEATHSIG = 1


def _die_with_parent(parent: int) -> None:
    """Have the kernel kill this process when its parent dies (Linux ``prctl(PR_SET_PDEATHSIG)``).

    Elsewhere a daemon thread polls the parent's pid once a second instead.
    """
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0:
                if os.getppid() != parent:  # the parent died before prctl took effect
                    os._exit(1)
                return
        except (OSError, AttributeError):  # pragma: no cover (no prctl)
            pass

    def watch():  # pragma: no cover (Linux uses prctl)
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="polyrefine-parent-watch").start()


def _worker_init(threads: int, parent: int) -> None:
    # a worker dies with its parent (SIGKILL of the run, a crash): no orphan keeps computing for minutes
    _die_with_parent(parent)
    # Ctrl-C reaches the whole process group: the parent alone handles it (and ends the workers); SIGTERM
    # ends a worker at once (the CLI's SIGTERM handler, inherited through fork, is for the parent only)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):  # forked inside deferred_signals(): the mask is inherited
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {getattr(signal, n) for n in DEFERRED_SIGNALS})
    # share the cores between the workers: rasterizer and ONNX Runtime threads per process
    os.environ["POLYREFINE_THREADS"] = str(threads)
    # a forked worker builds its own classifier sessions: classify.resolve caches per process id


def _stop(pool) -> None:
    """End a pool's workers now (on an exception in the parent: KeyboardInterrupt, SIGTERM, a failed job)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.terminate()
    for p in procs:
        p.join(5)
    pool.shutdown(wait=True)  # the pool's manager thread sees its workers gone and ends; nothing left at exit


#: The Dask client that :func:`execute` sends the study's jobs to (set by :func:`on_cluster`), or None.
CLIENT = contextvars.ContextVar("polyrefine_reproduce_client", default=None)


@contextlib.contextmanager
def on_cluster(client):
    """Within the block, :func:`execute` runs its jobs on the Dask ``client`` (None: no change)."""
    token = CLIENT.set(client)
    try:
        yield client
    finally:
        CLIENT.reset(token)


def execute(tasks, n_jobs: int, done_callback=None, *, local: bool = False) -> dict:
    """Run every :class:`Task`'s job, the most expensive first; results by key.

    With ``n_jobs > 1`` the jobs go to a pool of worker processes (each
    loads the classifiers it needs by name); the numbers do not depend on
    where a job ran. The workers die with the calling process (even when it
    is killed with SIGKILL) and leave SIGINT to it; an exception in the
    caller (KeyboardInterrupt included) ends them at once. Inside
    :func:`on_cluster` the jobs run on the Dask cluster instead
    (:func:`polyrefine.distributed.run_tasks`), unless ``local`` (jobs that
    write files of this machine, the figures).
    """
    client = None if local else CLIENT.get()
    if client is not None and tasks:
        return distributed.run_tasks(tasks, client, done_callback)
    out = {}
    order = sorted(range(len(tasks)), key=lambda i: -tasks[i].cost)
    if n_jobs <= 1 or len(tasks) <= 1:
        for i in order:
            out[tasks[i].key] = tasks[i].job.run()
            if done_callback:
                done_callback(tasks[i].key)
        return out
    # fork where available: workers need no re-import of the caller's __main__ (spawn would re-run a script
    # without a main guard); they build their own ONNX Runtime sessions, never use the parent's
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    n_workers = min(n_jobs, len(tasks))
    threads = max(1, _cores() // n_workers)
    pool = ProcessPoolExecutor(
        max_workers=n_workers, mp_context=ctx, initializer=_worker_init, initargs=(threads, os.getpid())
    )
    try:
        with deferred_signals():  # the workers are forked in the first submit
            futures = {pool.submit(_run, tasks[i].job): tasks[i].key for i in order}
        for fut in as_completed(futures):
            key = futures[fut]
            out[key] = fut.result()
            if done_callback:
                done_callback(key)
    except BaseException:
        _stop(pool)  # do not wait for the running jobs: an interrupted run ends now
        raise
    pool.shutdown(wait=True)
    return out
