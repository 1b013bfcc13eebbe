"""Both estimators side by side: tidy tables, metrics, Monte Carlo, figures, the report.

>>> import dbnslam as ds
>>> cmp = ds.compare.compare(ds.datasets.load("dissertation"))
>>> list(cmp.summary.index)
['ekf', 'isam2', 'batch']
"""

from . import metrics
from .builtins import CompareOptionError
from .calibration import calibrate
from .consistency import ConsistencyResult, consistency
from .core import Comparison, compare
from .estimators import ESTIMATORS, REFERENCES, CompareError
from .model_check import ModelCheck, model_check
from .montecarlo import MonteCarloResult, monte_carlo, run_seeds
from .report import write_consistency_report, write_report
from .validation import Validation, ValidationInputError, validate

__all__ = [
    "ESTIMATORS",
    "CompareError",
    "CompareOptionError",
    "Comparison",
    "ConsistencyResult",
    "ModelCheck",
    "MonteCarloResult",
    "REFERENCES",
    "Validation",
    "ValidationInputError",
    "calibrate",
    "compare",
    "consistency",
    "metrics",
    "model_check",
    "monte_carlo",
    "run_seeds",
    "validate",
    "write_consistency_report",
    "write_report",
]
