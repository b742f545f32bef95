"""d2m2n: Decentralized Differentiable Memory-Enabled Mapping and Navigation for Multiple Robots.

The pipeline, each stage a file on disk: map generators (:mod:`d2m2n.maps`) → scenario and label
files → checkpoints → results → figures. See the README for the command line.
"""

from d2m2n.errors import D2M2NError

__version__ = "0.1.0"

__all__ = ["D2M2NError", "__version__"]
