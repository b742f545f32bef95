"""Maps and the files they travel in: SIMPLE/COMPLEX generators, scenario files, MovingAI maps,
expert-label datasets."""

from d2m2n.maps.generate import generate_scenarios
from d2m2n.maps.generators import DATASETS, RULES, make_grids, sample_tasks
from d2m2n.world.scenarios import Scenarios, load_scenarios, save_scenarios

__all__ = [
    "DATASETS",
    "RULES",
    "Scenarios",
    "generate_scenarios",
    "load_scenarios",
    "make_grids",
    "sample_tasks",
    "save_scenarios",
]
