"""polyrefine: shape-aware refinement of 2D polygonal meshes.

Refine polygonal meshes with strategies driven by a convolutional neural
network (Antonietti & Manuzzi, J. Comput. Phys. 2022), measure their quality,
and solve PDEs on them with the lowest-order Virtual Element Method and
polygonal Discontinuous Galerkin.
"""

from .version import __version__

from . import geometry, problems
from . import errors
from .errors import InputError, MeshError
from .mesh import PolyMesh
from . import ragged, validation, quadrature
from . import io, meshes, quality, plot
from . import raster, shapes, classify
from . import refinement
from .refinement import refine
from . import linalg, solution, solvers, vem, dg
from .solvers import solve
from . import estimators, adapt, studies, labeling

__all__ = [
    "PolyMesh",
    "MeshError",
    "InputError",
    "errors",
    "ragged",
    "validation",
    "quadrature",
    "geometry",
    "meshes",
    "io",
    "quality",
    "plot",
    "raster",
    "shapes",
    "classify",
    "refine",
    "refinement",
    "vem",
    "dg",
    "linalg",
    "solution",
    "solvers",
    "solve",
    "problems",
    "adapt",
    "estimators",
    "studies",
    "labeling",
    "__version__",
]
