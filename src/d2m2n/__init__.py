"""d2m2n: Decentralized Differentiable Memory-Enabled Mapping and Navigation for Multiple Robots.

The pipeline, each stage a file on disk: map generators (:mod:`d2m2n.maps`) → scenario and label
files → checkpoints → results → figures. The Python API mirrors the command line::

    import d2m2n
    sc = d2m2n.generate_scenarios("complex", 16, 100, robots=4, seed=1)
    d2m2n.evaluate(sc, "oracle")                        # multi-robot simulator
    d2m2n.evaluate(sc, "vin", full_observability=True)  # shipped VIN checkpoint

Names are imported on first use, so ``import d2m2n`` stays light.
"""

from importlib import import_module

from d2m2n.errors import D2M2NError

__version__ = "0.3.0"

_API = {
    "generate_scenarios": "d2m2n.maps.generate",
    "load_scenarios": "d2m2n.world.scenarios",
    "save_scenarios": "d2m2n.world.scenarios",
    "Scenarios": "d2m2n.world.scenarios",
    "make_labels": "d2m2n.maps.labels",
    "expert_labels": "d2m2n.world.expert",
    "evaluate": "d2m2n.evaluation",
    "simulate": "d2m2n.world.sim",
    "WorldConfig": "d2m2n.world.sim",
    "load_checkpoint": "d2m2n.checkpoints",
    "train_vin": "d2m2n.train.vin",
    "TrainVINConfig": "d2m2n.train.vin",
    "train_memory": "d2m2n.train.memory",
    "TrainMemoryConfig": "d2m2n.train.memory",
}

__all__ = ["D2M2NError", "__version__", *_API]


def __getattr__(name: str):
    if name in _API:
        return getattr(import_module(_API[name]), name)
    raise AttributeError(f"module 'd2m2n' has no attribute {name!r}")
