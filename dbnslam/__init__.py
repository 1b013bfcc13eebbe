"""dbnslam: the EKF-SLAM of Wang (2004, sec. 2.2) beside a GTSAM smoother of the same DBN.

>>> import dbnslam as ds
>>> data = ds.datasets.load("dissertation")
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from . import compare, datasets, ekf, estimates, graph, models, propagation, spatial
from .errors import (
    DatasetError,
    DbnslamError,
    EKFError,
    EstimateError,
    GraphError,
    ModelError,
    SpatialError,
)
from .estimates import Estimate, load_estimate

try:
    __version__ = version("dbnslam")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

__all__ = [
    "DatasetError",
    "DbnslamError",
    "EKFError",
    "Estimate",
    "EstimateError",
    "GraphError",
    "ModelError",
    "SpatialError",
    "__version__",
    "compare",
    "datasets",
    "ekf",
    "estimates",
    "graph",
    "load_estimate",
    "models",
    "propagation",
    "spatial",
]
