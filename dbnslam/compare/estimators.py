"""Where a comparison's estimates come from: the built-in estimators by name, and the user's own
(an :class:`~dbnslam.estimates.Estimate`, a file, or a callable ``Dataset -> Estimate``).

Everything downstream of this module (tables, metrics, figures, the report, Monte Carlo) sees
only :class:`~dbnslam.estimates.Estimate` objects.
"""

from __future__ import annotations

import importlib
import os
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import replace

import numpy as np

from .. import ekf as ekf_
from ..datasets import Dataset
from ..estimates import Estimate, load_estimate
from ..parallel import TaskFailure, run_tasks
from .builtins import ESTIMATORS, CompareError

__all__ = [
    "EKF_VARIANTS",
    "ESTIMATORS",
    "REFERENCES",
    "CompareError",
    "check_names",
    "external_estimate",
    "import_factory",
    "reference_names",
]

#: The EKF and its variants by name, each an :class:`~dbnslam.ekf.EKFOptions`
#: (:data:`dbnslam.ekf.VARIANTS`).
EKF_VARIANTS = ekf_.VARIANTS

#: What stands in for "the smoother" when an estimate is checked against one: for a filtering
#: estimate, the first of these that ran (its per-step filtering marginal, the distribution a
#: filter claims to track: ``prefix-batch``'s is the exact one, iSAM2's the fast
#: approximation); for a smoothed one, the batch smoother; for the final joint, the first of
#: these that ran.
REFERENCES = {
    "filtering": ("prefix-batch", "isam2", "fixed-lag", "batch-fixed-lag"),
    "smoothed": ("batch",),
    "joint": ("batch", "isam2", "fixed-lag", "batch-fixed-lag"),
}


class _Timed:
    """``spec(data)`` and the seconds it took, for a worker process (picklable when ``spec``
    is)."""

    def __init__(self, spec):
        self.spec = spec

    def __call__(self, data):
        t0 = time.perf_counter()
        out = self.spec(data)
        return out, time.perf_counter() - t0


def _in_worker(name: str, spec, data: Dataset, timeout: float):
    """``(spec(data), seconds)`` run in a worker process ended after ``timeout`` seconds, so
    that a call that exits, is killed or never returns ends with a :class:`CompareError`."""
    (value,) = run_tasks(_Timed(spec), [data], None, False, timeout=timeout, workers=1)
    if not isinstance(value, TaskFailure):
        return value
    if value.kind == "raised":
        raise CompareError(f"external estimator {name!r} raised {value.reason}")
    raise CompareError(f"external estimator {name!r} gave no estimate: {value.reason}")


def _in_process(name: str, spec, data: Dataset):
    """``(spec(data), seconds)`` in this process; the user's exception as one line naming it."""
    t0 = time.perf_counter()
    try:
        out = spec(data)
    except Exception as exc:  # noqa: BLE001 - the user's code: one line naming it
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise CompareError(
            f"external estimator {name!r} raised {type(exc).__name__}"
            + (f": {first}" if first else "")
        ) from exc
    return out, time.perf_counter() - t0


def external_estimate(name: str, spec, data: Dataset, timeout: float | None = None) -> Estimate:
    """The estimate ``spec`` stands for, named ``name``: an :class:`Estimate`, a path to an
    NPZ/CSV estimate file, or a callable that takes ``data`` and returns an Estimate (timed
    here when it does not report its own runtime).  With ``timeout`` (seconds) a callable runs
    in a worker process, ended after that long; one that exits (``sys.exit``, ``os._exit``), is
    killed or runs past it raises :class:`CompareError` saying which."""
    if isinstance(spec, Estimate):
        estimate = spec
    elif isinstance(spec, str | os.PathLike):
        estimate = load_estimate(spec, name=name)
    elif callable(spec):
        if timeout is not None:
            estimate, seconds = _in_worker(name, spec, data, timeout)
        else:
            estimate, seconds = _in_process(name, spec, data)
        if not isinstance(estimate, Estimate):
            raise CompareError(
                f"external estimator {name!r} returned {type(estimate).__name__}, "
                "expected a dbnslam Estimate"
            )
        if np.isnan(estimate.runtime_s):
            estimate = replace(estimate, runtime_s=seconds)
    else:
        raise CompareError(
            f"external estimate {name!r} must be an Estimate, a path to an .npz/.csv file or a "
            f"callable taking the Dataset, not {type(spec).__name__}"
        )
    # validated again whatever its origin: an estimate changed after it was made is checked too
    return replace(estimate, name=name)


def import_factory(spec: str, name: str = "estimate") -> Callable:
    """The factory ``Dataset -> Estimate`` named by ``"module:function"`` (``module`` importable,
    the current folder included; ``function`` may be dotted), for the command line's
    ``--estimate NAME=module:function``.  Raises :class:`CompareError` naming what cannot be
    imported or is not callable; what it returns is checked when it is called."""
    module_name, sep, attribute = str(spec).partition(":")
    if not sep or not module_name or not attribute:
        raise CompareError(f"--estimate {name}={spec}: expected module:function")
    added = os.getcwd() not in sys.path
    if added:
        sys.path.insert(0, os.getcwd())
    try:
        obj = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - whatever the module raises, it cannot be used
        raise CompareError(
            f"--estimate {name}={spec}: cannot import {module_name!r} ({type(exc).__name__}: {exc})"
        ) from None
    finally:
        if added:
            sys.path.remove(os.getcwd())
    for part in attribute.split("."):
        if not hasattr(obj, part):
            raise CompareError(f"--estimate {name}={spec}: {module_name!r} has no {attribute!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise CompareError(
            f"--estimate {name}={spec}: {attribute!r} is a {type(obj).__name__}, not a callable "
            "Dataset -> Estimate"
        )
    return obj


def check_names(estimators, external: Mapping | None, where: str) -> tuple[tuple, dict]:
    """Validate the built-in names and the external ones; ``(estimators, external)``."""
    if isinstance(estimators, str):
        estimators = (estimators,)
    estimators = tuple(estimators)
    if unknown := [e for e in estimators if e not in ESTIMATORS]:
        raise CompareError(
            f"{where}: unknown estimators {unknown}; choose from {ESTIMATORS}, or pass your "
            "own with external={name: estimate}"
        )
    if len(set(estimators)) != len(estimators):
        raise CompareError(f"{where}: estimators {list(estimators)} name one twice")
    if external is not None and not isinstance(external, Mapping):
        raise CompareError(
            f"{where}: external must be a mapping {{name: estimate}}, not {type(external).__name__}"
        )
    external = dict(external or {})
    for name in external:
        if not isinstance(name, str) or not name.strip():
            raise CompareError(f"{where}: external estimate names must be non-empty strings")
        if name in estimators:
            raise CompareError(
                f"{where}: external estimate {name!r} has the name of a built-in estimator "
                "that also runs; give it another name"
            )
    if not estimators and not external:
        raise CompareError(f"{where}: nothing to compare: no estimators and no external estimates")
    return estimators, external


def reference_names(estimates: Mapping[str, Estimate], builtin: set[str]) -> dict:
    """``{"filtering" | "smoothed" | "joint": name or None}``: which of the built-in smoothers
    that ran serves as the reference of each kind (see :data:`REFERENCES`)."""
    out = {}
    for kind, names in REFERENCES.items():
        out[kind] = next((n for n in names if n in builtin and n in estimates), None)
    return out


Factory = Callable[[Dataset], Estimate]
