"""The runs that several report sections share, without any output.

:func:`prepare` builds a :class:`Study`: the paper's initial meshes, their
uniformly refined sequences (Table 1, the refined-mesh figure, the quality
metrics and the uniform convergence studies all draw on them), the quality
metrics of the Table 1 meshes, and every convergence study of the paper
(:data:`STUDIES`) as :class:`~polyrefine.reproduce.records.ConvergenceStudy`
records. The independent runs are :mod:`.jobs`, spread over worker
processes. Each report section (:mod:`polyrefine.reproduce.sections`) then
computes its own record from the study.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field

import numpy as np

from .. import meshes, quality
from .constants import CNN_STRATEGIES, METRICS, STRATEGIES
from .jobs import AdaptiveRunJob, SequenceJob, Task, UniformRunJob, execute
from .progress import NullProgress
from .records import ConvergenceStudy

log = logging.getLogger(__name__)

__all__ = ["Config", "FULL", "QUICK", "Study", "StudySpec", "STUDIES", "prepare", "convergence_task"]


@dataclass(frozen=True)
class StudySpec:
    """One convergence study of the paper."""

    key: str
    title: str
    problem: str
    methods: tuple
    fraction: float
    initial: str  # "coarse" or "fine"
    norms: dict  # method -> list of error keys plotted
    strategies: tuple = STRATEGIES
    classifier: str = "cnn4"
    section: str = ""


#: The convergence studies, in report order.
STUDIES = (
    StudySpec(
        "poisson_uniform",
        'Poisson, uniform refinement ("sine")',
        "sine",
        ("vem", "dg"),
        1.0,
        "coarse",
        {"vem": ["h1"], "dg": ["dg"]},
        section="6.1",
    ),
    StudySpec(
        "poisson_adaptive",
        'Poisson, adaptive refinement r = 0.3 ("boundary_layer")',
        "boundary_layer",
        ("vem", "dg"),
        0.3,
        "fine",
        {"vem": ["h1"], "dg": ["dg"]},
        section="6.2",
    ),
    StudySpec(
        "weak_network",
        '93% vs 80% network, uniform refinement ("sine")',
        "sine",
        ("vem", "dg"),
        1.0,
        "coarse",
        {"vem": ["h1"], "dg": ["dg"]},
        strategies=CNN_STRATEGIES,
        classifier="cnn4-weak",
        section="6.1",
    ),
    StudySpec(
        "advection_uniform",
        "Advection-diffusion, uniform refinement",
        "advection",
        ("dg",),
        1.0,
        "coarse",
        {"dg": ["dg"]},
        section="6.3",
    ),
    StudySpec(
        "advection_adaptive",
        "Advection-diffusion, adaptive refinement r = 0.3",
        "advection",
        ("dg",),
        0.3,
        "fine",
        {"dg": ["dg"]},
        section="6.3",
    ),
    StudySpec(
        "stokes_uniform",
        "Stokes, uniform refinement",
        "stokes",
        ("dg",),
        1.0,
        "coarse",
        {"dg": ["velocity_h1", "pressure_l2"]},
        section="6.4",
    ),
    StudySpec(
        "stokes_adaptive",
        "Stokes, adaptive refinement r = 0.4",
        "stokes",
        ("dg",),
        0.4,
        "fine",
        {"dg": ["velocity_h1", "pressure_l2"]},
        section="6.4",
    ),
)


@dataclass(frozen=True)
class Config:
    """What a reproduction run computes.

    Attributes
    ----------
    mode : {"full", "quick"}
    table_steps : int
        Uniform refinements for Table 1, the refined-mesh figure and the
        quality metrics (the paper: 3).
    uniform_steps, adaptive_steps : int
        Refinements of the convergence studies (the paper: 3 each).
    adaptive_meshes : {"fine", "coarse"}
        Initial meshes of the adaptive studies: ``paper_adaptive_meshes()``
        (the paper's finer grids) or the coarse ``paper_meshes()``.
    dg_degree, stokes_degree : int
        PolyDG degree for the scalar problems and for Stokes.
    order : str
        Refinement order (the paper's behaviour: "sequential").
    """

    mode: str = "full"
    table_steps: int = 3
    uniform_steps: int = 3
    adaptive_steps: int = 3
    adaptive_meshes: str = "fine"
    dg_degree: int = 1
    stokes_degree: int = 2
    order: str = "sequential"

    def to_dict(self) -> dict:
        return asdict(self)


FULL = Config()
QUICK = Config(mode="quick", table_steps=3, uniform_steps=2, adaptive_steps=2, adaptive_meshes="coarse")


@dataclass
class Study:
    """What :func:`prepare` returns: the shared runs of a reproduction, and the sections' records.

    Attributes
    ----------
    config : Config
    results : dict
        The shared part of ``results.json``: ``config``, ``meshes`` and ``convergence``.
    timings : dict
        Their machine-dependent part: ``uniform_refinement`` and ``convergence`` (per step).
    coarse, fine : dict of str to PolyMesh
        The initial meshes of the uniform and of the adaptive studies.
    uniform : dict
        ``(classifier, mesh, strategy)`` -> list of the uniformly refined meshes (step 0 first).
    costs : dict
        The refinement costs of those sequences (per step), same keys.
    quality_values : dict
        ``mesh -> strategy -> metric ->`` per-cell values, ndarray of shape (n_cells,), on the
        meshes of Table 1.
    convergence : dict of str to ConvergenceStudy
        Every study of :data:`STUDIES`, by key.
    adaptive : dict
        ``(study, method, mesh, strategy)`` -> list of the meshes of an adaptive run.
    records : dict of str to SectionRecord
        What each report section computed, by section name (filled by
        :func:`polyrefine.reproduce.compute`).
    """

    config: Config
    results: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    coarse: dict = field(default_factory=dict)
    fine: dict = field(default_factory=dict)
    uniform: dict = field(default_factory=dict)
    costs: dict = field(default_factory=dict)
    quality_values: dict = field(default_factory=dict)
    convergence: dict = field(default_factory=dict)
    adaptive: dict = field(default_factory=dict)
    records: dict = field(default_factory=dict)

    @property
    def names(self) -> list:
        """The meshes, in table order."""
        return list(self.coarse)

    @property
    def table_meshes(self) -> dict:
        """``{mesh: {strategy: PolyMesh}}``: the meshes after ``config.table_steps`` uniform refinements."""
        k = self.config.table_steps
        return {m: {s: self.uniform[("cnn4", m, s)][k] for s in STRATEGIES} for m in self.names}


def convergence_task(spec, meth, degree, steps, mesh_name, strategy, classifier, uniform, initial, order):
    """The :class:`Task` of one convergence run of ``spec``: a uniform run on the first ``steps + 1`` meshes of
    ``uniform = (meshes, costs)``, or an adaptive run from ``initial``; its cost orders the pool (Stokes systems
    are ~15x larger per cell and their direct solves dominate)."""
    weight = 15.0 if spec.problem == "stokes" else 1.0
    if spec.fraction == 1.0:
        seq, cst = uniform[0][: steps + 1], uniform[1][: steps + 1]
        job = UniformRunJob(seq, cst, spec.problem, meth, degree, strategy, classifier, order)
        cost = weight * seq[-1].n_cells
    else:
        job = AdaptiveRunJob(initial, spec.problem, meth, strategy, steps, spec.fraction, classifier, degree, order)
        cost = weight * initial.n_cells * 3.0**steps
    return Task((spec.key, meth, mesh_name, strategy), cost, job)


def prepare(config: Config = FULL, progress=None, n_jobs: int = 1) -> Study:
    """Run the shared part of ``config``: meshes, uniform sequences, quality metrics, convergence studies.

    Parameters
    ----------
    config : Config
    progress : object, optional
        With ``add(description, total) -> task``, ``advance(task, n=1)`` and
        ``describe(task, description)`` (see :mod:`polyrefine.reproduce.progress`).
    n_jobs : int
        Worker processes for the runs (1: all in this process).
    """
    prog = progress or NullProgress()
    st = Study(config=config)
    R, T = st.results, st.timings
    R["config"] = config.to_dict()

    st.coarse = dict(meshes.paper_meshes())
    st.fine = dict(meshes.paper_adaptive_meshes()) if config.adaptive_meshes == "fine" else dict(st.coarse)
    names = st.names
    R["meshes"] = {
        "coarse": {k: {"n_cells": m.n_cells, "n_points": m.n_points} for k, m in st.coarse.items()},
        "fine": {k: {"n_cells": m.n_cells, "n_points": m.n_points} for k, m in st.fine.items()},
        "adaptive_initial": config.adaptive_meshes,
    }

    # ---- uniform mesh sequences (shared by Table 1, quality and the uniform studies)
    n_uniform = max(config.table_steps, config.uniform_steps)
    keys = [("cnn4", m, s) for m in names for s in STRATEGIES] + [
        ("cnn4-weak", m, s) for m in names for s in CNN_STRATEGIES
    ]
    task = prog.add("uniform refinement", len(keys))
    # MP's sequential refinement of the growing meshes is the slow part: weight it first
    done = execute(
        [
            Task(
                (c, m, s),
                (4.0 if s == "mp" else 1.0) * st.coarse[m].n_cells,
                SequenceJob(st.coarse[m], s, n_uniform, None if s == "mp" else c, config.order),
            )
            for c, m, s in keys
        ],
        n_jobs,
        lambda key: prog.advance(task),
    )
    for key in keys:
        st.uniform[key], st.costs[key] = done[key]
    T["uniform_refinement"] = {f"{c}/{m}/{s}": v for (c, m, s), v in st.costs.items()}

    # ---- quality metrics of the Table 1 meshes (the quality section and the VTU files' cell data)
    task = prog.add("quality metrics", len(names) * len(STRATEGIES))
    for m, by_s in st.table_meshes.items():
        for s, mesh in by_s.items():
            vals = quality.metrics(mesh)
            st.quality_values.setdefault(m, {})[s] = {key: np.asarray(vals[key]) for key in METRICS}
            prog.advance(task)

    # ---- convergence studies: independent runs, spread over worker processes
    T["convergence"] = {}
    tasks, bars = [], {}
    for spec in STUDIES:
        steps = config.uniform_steps if spec.fraction == 1.0 else config.adaptive_steps
        initial = st.coarse if spec.initial == "coarse" else st.fine
        bars[spec.key] = prog.add(spec.title, len(spec.methods) * len(names) * len(spec.strategies))
        study = st.convergence[spec.key] = ConvergenceStudy(
            key=spec.key,
            title=spec.title,
            problem=spec.problem,
            fraction=spec.fraction,
            steps=steps,
            initial=spec.initial if spec.fraction < 1.0 else "coarse",
            classifier=spec.classifier,
            norms=spec.norms,
            paper_section=spec.section,
            degree={
                meth: (1 if meth == "vem" else (config.stokes_degree if spec.problem == "stokes" else config.dg_degree))
                for meth in spec.methods
            },
        )
        T["convergence"][spec.key] = {}
        for meth in spec.methods:
            degree = study.degree[meth]
            for m in names:
                for s in spec.strategies:
                    clf_name = None if s == "mp" else spec.classifier
                    src = spec.classifier if s != "mp" else "cnn4"
                    uniform = (st.uniform[(src, m, s)], st.costs[(src, m, s)]) if spec.fraction == 1.0 else None
                    tasks.append(
                        convergence_task(spec, meth, degree, steps, m, s, clf_name, uniform, initial[m], config.order)
                    )
    done = execute(tasks, n_jobs, lambda key: prog.advance(bars[key[0]]))
    for task_ in tasks:
        key, meth, m, s = task_.key
        run = done[task_.key]
        st.convergence[key].curves[(meth, m, s)] = run.curve
        T["convergence"][key].setdefault(meth, {}).setdefault(m, {})[s] = run.times
        if run.meshes is not None:
            st.adaptive[task_.key] = run.meshes
    R["convergence"] = {key: study.to_json() for key, study in st.convergence.items()}
    return st
