"""Display names and orders shared by the study, the figures and the report sections.

The tables themselves are defined once elsewhere: the strategies in
:data:`polyrefine.refinement.strategy.STRATEGIES`, the quality metrics in
:data:`polyrefine.quality.METRICS`. Here are only the orders in which the
paper shows them and the names the report prints.
"""

from __future__ import annotations

from ..quality import METRICS
from ..quality import NAMES as METRIC_TITLES
from ..refinement.strategy import CNN_MP, CNN_RP, MP
from ..refinement.strategy import STRATEGIES as _REGISTRY

__all__ = [
    "STRATEGIES",
    "CNN_STRATEGIES",
    "SAMPLE_STRATEGIES",
    "METRICS",
    "METRIC_TITLES",
    "MESH_TITLES",
    "STRATEGY_LABEL",
    "METHOD_LABEL",
    "CONFUSION_MODELS",
]

#: The built-in strategies in the paper's column order (Table 1, figures): MP, CNN-RP, CNN-MP.
STRATEGIES = (MP.name, CNN_RP.name, CNN_MP.name)
#: The strategies that classify cells, compared against MP.
CNN_STRATEGIES = tuple(s for s in STRATEGIES if _REGISTRY[s].needs_classifier)
#: Row order of the sample-cells figure and table (the paper's figure).
SAMPLE_STRATEGIES = (MP.name, CNN_MP.name, CNN_RP.name)
MESH_TITLES = {
    "triangles": "triangles",
    "voronoi": "Voronoi",
    "smoothed_voronoi": "smoothed Voronoi",
    "nonconvex": "non-convex",
}
#: How the figures and the report name a strategy ("cnn-rp" -> "CNN-RP") and a method.
STRATEGY_LABEL = {s: s.upper() for s in STRATEGIES}
METHOD_LABEL = {"vem": "VEM", "dg": "PolyDG"}
#: The shipped models whose confusion matrices the report shows.
CONFUSION_MODELS = ("cnn4", "cnn6", "cnn4-weak")
