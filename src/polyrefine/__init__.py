"""polyrefine: shape-aware refinement of 2D polygonal meshes.

Refine polygonal meshes with strategies driven by a convolutional neural
network (Antonietti & Manuzzi, J. Comput. Phys. 2022), measure their quality,
and solve PDEs on them with the lowest-order Virtual Element Method and
polygonal Discontinuous Galerkin.
"""

__version__ = "0.1.0"

from . import geometry, problems
from . import raster, shapes, classify
from .mesh import PolyMesh
from . import meshes
from . import io, plot, quality
from . import refine
from . import refine
from . import vem
from . import dg
from . import adapt

__all__ = ["PolyMesh", "geometry", "problems", "__version__"]
