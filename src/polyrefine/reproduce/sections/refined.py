"""Report section "Refined meshes": the paper's figures of uniformly and adaptively refined grids.

Record: ``results.json["mesh_files"]`` (``"uniform/<mesh>/<strategy>"`` and
``"adaptive/<mesh>/<strategy>"`` -> path of a VTU file in the report); :func:`draw` writes those files (the
uniform meshes with their six quality metrics as cell data) and plans the two figures.
"""

from __future__ import annotations

from pathlib import Path

from ... import io
from .. import figures
from ..constants import STRATEGIES, STRATEGY_LABEL
from ..jobs import FigureJob, Task
from ..markdown import img
from ..records import SectionRecord

__all__ = ["NAME", "TITLE", "compute", "draw", "render"]

NAME = "refined"
TITLE = "Refined meshes"
#: The adaptive study whose final meshes are drawn and written (PolyDG runs).
ADAPTIVE = ("poisson_adaptive", "dg")


def compute(study, progress=None, n_jobs=1) -> SectionRecord:
    files, write = {}, {}
    final = study.table_meshes
    for m in study.names:
        for s in STRATEGIES:
            name = f"uniform_{m}_{s}.vtu"
            write[name] = (final[m][s], study.quality_values[m][s])
            files[f"uniform/{m}/{s}"] = f"meshes/{name}"
            key = (*ADAPTIVE, m, s)
            if key in study.adaptive:
                name = f"adaptive_{m}_{s}.vtu"
                write[name] = (study.adaptive[key][-1], None)
                files[f"adaptive/{m}/{s}"] = f"meshes/{name}"
    ad = study.convergence[ADAPTIVE[0]]
    data = {
        "write": write,
        "uniform": {m: [study.coarse[m]] + [final[m][s] for s in STRATEGIES] for m in study.names},
        "adaptive": {
            m: [study.fine[m]] + [study.adaptive[(*ADAPTIVE, m, s)][-1] for s in STRATEGIES] for m in study.names
        },
        "uniform_title": f"{study.config.table_steps} uniform refinements",
        "adaptive_title": f'{ad.steps} adaptive steps, r = {ad.fraction}, PolyDG, "boundary_layer"',
    }
    return SectionRecord(results={"mesh_files": files}, data=data)


def draw(record, folder: Path) -> list:
    """Write the VTU files now; the two mesh figures as :class:`~polyrefine.reproduce.jobs.Task` objects."""
    d = record.data
    (folder / "meshes").mkdir(exist_ok=True)
    for name, (mesh, cell_data) in d["write"].items():
        io.write(folder / "meshes" / name, mesh, cell_data=cell_data)
    cols = ["initial grid"] + [STRATEGY_LABEL[s] for s in STRATEGIES]
    figs = folder / "figures"
    return [
        Task(
            "refined_uniform",
            8,
            FigureJob(
                figures.mesh_grid, (d["uniform"], cols), figs / "refined_uniform.png", {"title": d["uniform_title"]}
            ),
        ),
        Task(
            "refined_adaptive",
            6,
            FigureJob(
                figures.mesh_grid, (d["adaptive"], cols), figs / "refined_adaptive.png", {"title": d["adaptive_title"]}
            ),
        ),
    ]


def render(results: dict) -> list:
    figs = results.get("figures", {})
    L = [
        "The four coarse meshes and the meshes after three uniform refinements with MP, CNN-RP and CNN-MP "
        "(the paper's figure of refined grids):\n",
        img(figs, "refined_uniform", "uniformly refined meshes") + "\n",
        'Meshes after the adaptive Poisson study ("boundary_layer", r = 0.3, PolyDG), the paper\'s figure of '
        "adaptively refined grids:\n",
        img(figs, "refined_adaptive", "adaptively refined meshes") + "\n",
    ]
    if results.get("mesh_files"):
        first = next(iter(results["mesh_files"].values()))
        L.append(
            "The refined meshes are in `meshes/` as VTU files (the uniform ones with their quality metrics as "
            f"cell data), e.g. [{first}]({first}).\n"
        )
    return L
