"""dbnslam: the EKF-SLAM of Wang (2004, sec. 2.2) beside a GTSAM smoother of the same DBN.

>>> import dbnslam as ds
>>> data = ds.datasets.load("dissertation")
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version

from .errors import (
    DatasetError,
    DbnslamError,
    EKFError,
    EstimateError,
    GraphError,
    InvalidArgument,
    InvalidType,
    ModelError,
    OptionsError,
    PageError,
    SpatialError,
)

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
    "InvalidArgument",
    "InvalidType",
    "ModelError",
    "OptionsError",
    "PageError",
    "SpatialError",
    "__version__",
    "compare",
    "bound",
    "datasets",
    "ekf",
    "estimates",
    "explorer",
    "explorer_page",
    "exports",
    "graph",
    "load_estimate",
    "models",
    "plotting",
    "propagation",
    "scenes",
    "spatial",
    "stage",
]

_SUBMODULES = {
    "bound",
    "checks",
    "compare",
    "datasets",
    "ekf",
    "estimates",
    "explorer",
    "explorer_page",
    "exports",
    "graph",
    "joint",
    "models",
    "numerics",
    "outputs",
    "plotting",
    "propagation",
    "scenes",
    "spatial",
    "stage",
    "webpage",
}
_FROM = {"Estimate": "estimates", "load_estimate": "estimates"}


def __getattr__(name: str):
    """The subpackages are imported on first use (``ds.ekf``, ``from dbnslam import graph``):
    ``import dbnslam`` stays quick, and the command line starts under its own Ctrl-C handling."""
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    if name in _FROM:
        return getattr(importlib.import_module(f".{_FROM[name]}", __name__), name)
    raise AttributeError(f"module 'dbnslam' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | _SUBMODULES | set(_FROM))
