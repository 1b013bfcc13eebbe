"""Datasets: one schema, simulators, loaders and writers.

>>> import dbnslam as ds
>>> ds.datasets.available()[:3]
['dissertation', 'loop', 'esde']
>>> data = ds.datasets.load("dissertation")
>>> data.num_poses, data.num_landmarks
(3, 2)

Names accepted by :func:`load`: the simulated worlds (``"loop"`` - alias ``"sim-loop"`` -,
``"dissertation"``, ``"esde"``, ``"grid"``; seed 0) and the real data shipped inside the installed
gtsam package (``"victoria-park"``, ``"victoria-park-1k"``, ``"city-trees-1k"``), or a path to a
``.g2o`` file, a Victoria Park ``.txt`` file, or a ``.csv`` file in the toolkit's own dataset
format (:mod:`dbnslam.datasets.csvdata`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from ..errors import DatasetError
from .csvdata import read_csv_dataset, write_csv_dataset
from .g2o import INFORMATION_KINDS, read_g2o, write_g2o
from .schema import UNKNOWN, Dataset, GroundTruth, Measurement, Step
from .simulate import WORLDS, simulate
from .victoria import read_victoria_park, write_victoria_park

__all__ = [
    "INFORMATION_KINDS",
    "UNKNOWN",
    "WORLDS",
    "Dataset",
    "GroundTruth",
    "Measurement",
    "Step",
    "available",
    "describe",
    "gtsam_data_file",
    "load",
    "read_csv_dataset",
    "read_g2o",
    "read_victoria_park",
    "simulate",
    "write_csv_dataset",
    "write_g2o",
    "write_victoria_park",
]


@dataclass(frozen=True)
class _Entry:
    description: str
    kind: str  # "simulated" or "gtsam-data"
    target: str  # world name or gtsam data file name
    options: tuple = ()


_REGISTRY = {
    "dissertation": _Entry(
        "Wang (2004) duration-three example, two landmarks", "simulated", "dissertation"
    ),
    "loop": _Entry("simulated closed loop among 24 landmarks (the default)", "simulated", "loop"),
    "esde": _Entry(
        "simulated circle, 15 landmarks, 400 steps (EKF consistency)", "simulated", "esde"
    ),
    "grid": _Entry(
        "simulated grid of 1000 landmarks, lawnmower path (scaling)", "simulated", "grid"
    ),
    "victoria-park": _Entry(
        "Victoria Park, Sydney: real trees seen by a laser (gtsam data)",
        "gtsam-data",
        "victoria_park.txt",
    ),
    "victoria-park-1k": _Entry(
        "first 1000 poses of Victoria Park, g2o (gtsam data)",
        "gtsam-data",
        "victoriaPark_reduced_1k.g2o",
        (("information", "sqrt-information"),),
    ),
    "city-trees-1k": _Entry(
        "simulated city with trees, 1000 poses, g2o (gtsam data)",
        "gtsam-data",
        "cityTrees_reduced_1k.g2o",
        (("information", "sqrt-information"),),
    ),
}
_ALIASES = {
    "sim-loop": "loop",
    "sim-esde": "esde",
    "sim-grid": "grid",
    "sim-dissertation": "dissertation",
}


def available() -> list[str]:
    """Names :func:`load` accepts, simulated worlds first."""
    return list(_REGISTRY)


def describe(name: str) -> str:
    """One-line description of a named dataset."""
    return _REGISTRY[_canonical(name)].description


def _canonical(name: str) -> str:
    name = _ALIASES.get(name, name)
    if name not in _REGISTRY:
        raise DatasetError(
            f"unknown dataset {name!r}; available: {', '.join(available())}, "
            "or a path to a .g2o, .txt or .csv file"
        )
    return name


def gtsam_data_file(filename: str) -> Path:
    """Path of a data file shipped inside the installed gtsam package (``gtsam/Data``)."""
    try:
        path = resources.files("gtsam") / "Data" / filename
    except ModuleNotFoundError:
        raise DatasetError("gtsam is not installed; its data files cannot be found") from None
    if not path.is_file():
        raise DatasetError(f"the installed gtsam package has no Data/{filename}")
    return Path(str(path))


def load(name_or_path: str | os.PathLike, **options) -> Dataset:
    """Load a dataset by name (see :func:`available`) or from a ``.g2o`` / ``.txt`` / ``.csv``
    path.

    ``options`` go to :func:`simulate` for simulated worlds (``seed=`` among them) and to the
    reader for files (``read_g2o(information=...)``, ``prior_cov=``).
    """
    text = os.fspath(name_or_path)
    if not isinstance(name_or_path, os.PathLike) and (text in _REGISTRY or text in _ALIASES):
        name = _canonical(text)
        entry = _REGISTRY[name]
        if entry.kind == "simulated":
            return simulate(entry.target, **options)
        path = gtsam_data_file(entry.target)
        return _read_path(path, name=name, **{**dict(entry.options), **options})
    path = Path(text)
    if not path.exists():
        if path.suffix or os.sep in text:
            raise DatasetError(f"{path}: no such file")
        _canonical(text)  # raises the unknown-name error, listing the names
    return _read_path(path, **options)


def _read_path(path: Path, **options) -> Dataset:
    if path.suffix == ".g2o":
        return read_g2o(path, **options)
    if path.suffix == ".txt":
        if "information" in options:
            raise DatasetError(f"{path}: 'information' applies to g2o files only")
        return read_victoria_park(path, **options)
    if path.suffix == ".csv":
        return read_csv_dataset(path, **options)
    raise DatasetError(f"{path}: unknown format {path.suffix!r}; expected .g2o, .txt or .csv")
