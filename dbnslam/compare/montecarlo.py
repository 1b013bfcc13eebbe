"""Monte Carlo consistency: average NEES per step over independent simulated runs.

Run ``i`` simulates the world with its own seed, spawned from the master seed by
``numpy.random.SeedSequence``, so the numbers depend only on ``seed`` and ``runs``: the same on
local processes, in one process, or on a Dask cluster (``executor=`` a
``dask.distributed.Client``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .. import datasets, graph
from .. import ekf as ekf_
from . import metrics
from .core import CompareError

__all__ = ["MonteCarloResult", "monte_carlo", "run_seeds"]

_FILTERS = ("ekf", "isam2", "fixed-lag")


def run_seeds(seed: int, runs: int) -> list[int]:
    """The per-run simulation seeds spawned from ``seed``."""
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(runs)]


def one_run(world: str, seed: int, estimators: tuple, options: dict) -> dict[str, np.ndarray]:
    """Per-step pose NEES ``(K + 1,)`` of each estimator's filtering distribution in one run."""
    data = datasets.simulate(world, seed=seed, **options)
    out = {}
    for name in estimators:
        if name == "ekf":
            r = ekf_.run(data, progress=False)
            mean, cov = r.pose_mean, r.pose_cov
        else:
            r = graph.smooth(data, name, pose_marginals=False, progress=False)
            mean, cov = r.filter_mean, r.filter_cov
        out[name] = metrics.nees(data.truth.poses, mean, cov)
    return out


def _star(args):
    return one_run(*args)


@dataclass(frozen=True, eq=False)
class MonteCarloResult:
    """``nees``: ``{estimator: (runs, K + 1)}``; ``average``: tidy table of the average NEES per
    step with the band; ``band``: the two-sided chi-square band of the average of ``runs``."""

    world: str
    runs: int
    seed: int
    confidence: float
    nees: dict
    band: tuple[float, float]

    @property
    def average(self) -> pd.DataFrame:
        frames = []
        for name, values in self.nees.items():
            mean = values.mean(axis=0)
            frames.append(
                pd.DataFrame(
                    {
                        "estimator": name,
                        "step": np.arange(len(mean)),
                        "nees": mean,
                        "lo": self.band[0],
                        "hi": self.band[1],
                    }
                )
            )
        return pd.concat(frames, ignore_index=True)

    def outside(self, skip_first: bool = True) -> dict[str, float]:
        """Share of steps whose average NEES is outside the band, per estimator (step 0, where
        the prior can be exact, is skipped by default)."""
        out = {}
        for name, values in self.nees.items():
            m = values.mean(axis=0)[1 if skip_first else 0 :]
            out[name] = float(np.mean((m < self.band[0]) | (m > self.band[1])))
        return out


def monte_carlo(
    world: str = "esde",
    runs: int = 50,
    seed: int = 0,
    estimators: Sequence[str] = ("ekf", "isam2"),
    executor=None,
    confidence: float = 0.95,
    **options,
) -> MonteCarloResult:
    """Average pose NEES per step over ``runs`` simulations of ``world``.

    ``estimators`` are ``"ekf"``, ``"isam2"`` and ``"fixed-lag"`` (their per-step filtering
    distributions, the one the EKF claims to track).  ``executor`` is ``None`` (local
    processes), ``"serial"``, any ``concurrent.futures.Executor``, or a Dask
    ``distributed.Client``.  ``options`` go to :func:`dbnslam.datasets.simulate`.
    """
    estimators = tuple(estimators)
    bad = [e for e in estimators if e not in _FILTERS]
    if bad or runs < 1:
        raise CompareError(
            f"monte_carlo needs runs >= 1 and estimators from {_FILTERS}; got "
            f"runs={runs}, estimators {bad}"
        )
    datasets.simulate(world, noise=False, **options)  # fail fast on bad world options
    tasks = [(world, s, estimators, options) for s in run_seeds(seed, runs)]
    if executor == "serial":
        results = [_star(t) for t in tasks]
    elif executor is None:
        with ProcessPoolExecutor(max_workers=min(runs, os.cpu_count() or 1)) as pool:
            results = list(pool.map(_star, tasks))
    elif hasattr(executor, "gather") and hasattr(executor, "map"):  # dask.distributed.Client
        results = executor.gather(executor.map(_star, tasks, pure=False))
    elif hasattr(executor, "map"):
        results = list(executor.map(_star, tasks))
    else:
        raise CompareError(
            f"executor must be None, 'serial', an Executor or a Dask Client, "
            f"not {type(executor).__name__}"
        )
    nees = {name: np.stack([r[name] for r in results]) for name in estimators}
    return MonteCarloResult(
        world, runs, seed, confidence, nees, metrics.chi2_band(3, runs, confidence)
    )
