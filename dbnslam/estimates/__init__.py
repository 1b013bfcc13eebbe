"""One estimate type for every estimator, and its files.

>>> import dbnslam as ds
>>> data = ds.datasets.load("dissertation")
>>> est = ds.ekf.run(data).estimate()
>>> est.pose_mean.shape, est.final.cov.shape
((3, 3), (7, 7))

:class:`Estimate` is what :mod:`dbnslam.compare` consumes: the built-in EKF and smoothers
provide one (``result.estimate()``), :func:`load_estimate` reads one written by another program
(NPZ or CSV, :mod:`dbnslam.estimates.files`), and any callable ``Dataset -> Estimate`` can be
compared and Monte Carlo'd like the built-in estimators.
"""

from .correspondence import Correspondence, check_association, correspondence
from .estimate import DISTRIBUTIONS, Estimate, align
from .files import (
    CSV_LANDMARK_COLUMNS,
    CSV_POSE_COLUMNS,
    NPZ_KEYS,
    landmarks_path,
    load_estimate,
    read_estimate_csv,
    read_estimate_npz,
    save_estimate,
    write_estimate_csv,
    write_estimate_npz,
)

__all__ = [
    "CSV_LANDMARK_COLUMNS",
    "CSV_POSE_COLUMNS",
    "DISTRIBUTIONS",
    "Correspondence",
    "NPZ_KEYS",
    "Estimate",
    "align",
    "check_association",
    "correspondence",
    "landmarks_path",
    "load_estimate",
    "read_estimate_csv",
    "read_estimate_npz",
    "save_estimate",
    "write_estimate_csv",
    "write_estimate_npz",
]
