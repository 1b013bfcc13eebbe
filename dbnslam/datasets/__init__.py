"""Datasets: one schema, simulators, loaders and writers.

Examples
--------
>>> import dbnslam as ds
>>> ds.datasets.available()[:3]
['dissertation', 'loop', 'esde']
>>> data = ds.datasets.load("dissertation")
>>> data.num_poses, data.num_landmarks
(3, 2)

Names accepted by :func:`load`: the simulated worlds (``"loop"`` - alias ``"sim-loop"`` -,
``"dissertation"``, ``"esde"``, ``"grid"``; seed 0), iSAM's ``"city-trees-10k"`` (shipped inside
this package with its noise-free twin, which gives the ground truth; LGPL-2.1, see
``dbnslam/datasets/data/isam/README.md``) and the data shipped inside the installed gtsam
package (``"victoria-park"``, ``"victoria-park-1k"``, ``"city-trees-1k"`` - the first 999 steps
of city-trees-10k, with the same truth -, and the range-only ``"plaza1"`` and ``"plaza2"``, see
:mod:`dbnslam.datasets.plaza`), or a path to a ``.g2o`` file, a ``.txt`` file (Victoria
Park's format or iSAM's, told apart by the first tag; ``.txt.gz`` too), or a ``.csv`` file in
the toolkit's own dataset format (:mod:`dbnslam.datasets.csvdata`).
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from ..catalogue import DATASETS
from ..errors import DatasetError
from .csvdata import read_csv_dataset, write_csv_dataset
from .g2o import INFORMATION_KINDS, g2o_text, read_g2o, write_g2o
from .isam import is_isam_file, read_isam
from .plaza import noise_from_truth, read_plaza
from .schema import UNKNOWN, Dataset, GroundTruth, Measurement, Step, check_dataset
from .simulate import WORLDS, simulate
from .truth import truth_from_noise_free
from .victoria import read_victoria_park, write_victoria_park

__all__ = [
    "INFORMATION_KINDS",
    "UNKNOWN",
    "WORLDS",
    "Dataset",
    "GroundTruth",
    "Measurement",
    "Step",
    "check_dataset",
    "available",
    "describe",
    "gtsam_data_file",
    "package_data_file",
    "load",
    "read_csv_dataset",
    "read_g2o",
    "read_isam",
    "read_plaza",
    "noise_from_truth",
    "read_victoria_park",
    "simulate",
    "truth_from_noise_free",
    "write_csv_dataset",
    "write_g2o",
    "g2o_text",
    "write_victoria_park",
]


@dataclass(frozen=True)
class _Entry:
    description: str
    kind: str  # "simulated", "gtsam-data" or "package-data"
    target: str  # world name, or data file name (gtsam's Data/ or this package's data/)
    options: tuple = ()
    truth: str | None = None  # noise-free twin in this package's data/, giving the truth


_CITY_TRUTH = "isam/cityTrees10000_groundtruth.txt.gz"


def _about(name: str) -> str:
    """The one-line description of a named dataset (kept with its sizes in
    :mod:`dbnslam.catalogue`)."""
    return DATASETS[name][1]


_REGISTRY = {
    "dissertation": _Entry(_about("dissertation"), "simulated", "dissertation"),
    "loop": _Entry(_about("loop"), "simulated", "loop"),
    "esde": _Entry(_about("esde"), "simulated", "esde"),
    "grid": _Entry(_about("grid"), "simulated", "grid"),
    "twins": _Entry(_about("twins"), "simulated", "twins"),
    "victoria-park": _Entry(
        _about("victoria-park"),
        "gtsam-data",
        "victoria_park.txt",
    ),
    "victoria-park-1k": _Entry(
        _about("victoria-park-1k"),
        "gtsam-data",
        "victoriaPark_reduced_1k.g2o",
        (("information", "sqrt-information"),),
    ),
    "city-trees-1k": _Entry(
        _about("city-trees-1k"),
        "gtsam-data",
        "cityTrees_reduced_1k.g2o",
        (("information", "sqrt-information"),),
        _CITY_TRUTH,
    ),
    "plaza1": _Entry(
        _about("plaza1"),
        "gtsam-data",
        "Plaza1_.mat",
    ),
    "plaza2": _Entry(
        _about("plaza2"),
        "gtsam-data",
        "Plaza2_.mat",
    ),
    "city-trees-10k": _Entry(
        _about("city-trees-10k"),
        "package-data",
        "isam/cityTrees10000.txt.gz",
        (),
        _CITY_TRUTH,
    ),
}
_ALIASES = {
    "sim-loop": "loop",
    "sim-esde": "esde",
    "sim-grid": "grid",
    "sim-twins": "twins",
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
            "or a path to a .g2o, .txt, .csv or .mat file"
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


def package_data_file(relative: str) -> Path:
    """Path of a data file shipped inside this package (``dbnslam/datasets/data``)."""
    path = resources.files(__name__) / "data" / relative
    if not path.is_file():
        raise DatasetError(f"this installation of dbnslam has no datasets/data/{relative}")
    return Path(str(path))


@functools.lru_cache(maxsize=2)
def _noise_free(relative: str) -> Dataset:
    """A noise-free twin, read once per process (datasets are immutable)."""
    return read_isam(package_data_file(relative))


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
        if entry.kind == "gtsam-data":
            path = gtsam_data_file(entry.target)
        else:
            path = package_data_file(entry.target)
        data = _read_path(path, name=name, **{**dict(entry.options), **options})
        if entry.truth is not None:
            data = truth_from_noise_free(data, _noise_free(entry.truth))
        return data
    path = Path(text)
    if not path.exists():
        if path.suffix or os.sep in text:
            raise DatasetError(f"{path}: no such file")
        _canonical(text)  # raises the unknown-name error, listing the names
    return _read_path(path, **options)


def _read_path(path: Path, **options) -> Dataset:
    if path.suffix == ".g2o":
        return read_g2o(path, **options)
    if path.suffix == ".txt" or path.suffixes[-2:] == [".txt", ".gz"]:
        if "information" in options:
            raise DatasetError(f"{path}: 'information' applies to g2o files only")
        if is_isam_file(path):
            return read_isam(path, **options)
        return read_victoria_park(path, **options)
    if path.suffix == ".csv":
        return read_csv_dataset(path, **options)
    if path.suffix == ".mat":
        return read_plaza(path, **options)
    raise DatasetError(
        f"{path}: unknown format {path.suffix!r}; expected .g2o, .txt (.txt.gz), .csv or .mat"
    )
