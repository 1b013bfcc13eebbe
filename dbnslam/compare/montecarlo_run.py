"""One Monte Carlo run: simulate a world, run every estimator as ``compare`` runs it, and keep
what the tables over the runs need (per-step NEES, errors, covariances, runtime, map NEES
through the landmark correspondence, the batch check, association outcome counts)."""

from __future__ import annotations

import numpy as np

from .. import datasets, graph
from ..bound import BoundError, filtering_bound
from ..estimates import align, correspondence
from . import metrics
from .association import OUTCOMES, association_outcomes
from .builtins import failure, run_builtins
from .estimators import external_estimate
from .landmark_ids import checked_ids

__all__ = ["BOUND", "DISTRIBUTIONS", "FAILURES", "SMOOTHING", "failed_entries", "one_run"]

#: The key of a run's information bound in :func:`one_run`'s result (not an estimator's name).
BOUND = " information bound"
#: The key of a run's smoothing information (when a smoothed estimate ran), and of each
#: estimate's distribution (``filtering`` / ``smoothed``).
SMOOTHING = " smoothing information"
DISTRIBUTIONS = " distributions"
#: The key of a run's failed estimators, ``{name: {"error", "traceback"}}``, in that result.
FAILURES = " failures"
#: The most entries of a run's information ``(K + 1) x d x d`` kept for the Monte Carlo bound
#: (32 MB per run): the esde world needs 0.44 million, the grid world (1000 landmarks) 17
#: billion, for which the bound is not computed.
MAX_BOUND_ENTRIES = 4_000_000


def one_run(
    world: str,
    seed: int,
    estimators: tuple,
    world_options: dict,
    external: dict | None = None,
    options: dict | None = None,
    bound: bool = True,
    engine: str = "auto",
) -> dict[str, np.ndarray]:
    """Per-step pose NEES ``(K + 1,)``, error ``(K + 1, 3)`` (truth - estimate) and claimed
    covariance ``(K + 1, 3, 3)`` of each estimate in one simulated run (NaN at the steps an
    estimate does not cover), and its runtime (s).  Built-in smoothers report their per-step
    filtering distribution (``batch``: the smoothed one), run as :func:`compare` runs them
    (:func:`~dbnslam.compare.builtins.run_builtins`, with ``options``); each of
    ``external``'s factories is called once with the simulated
    :class:`~dbnslam.datasets.Dataset`.  Under :data:`BOUND`: the run's Fisher information over
    ``(x_k, map)`` at the truth, ``(K + 1, d, d)`` (:func:`dbnslam.bound.filtering_bound`), or
    ``None`` where the bound does not exist (clutter, range-only).  An estimator that raises
    (a built-in one, or the user's factory) fails this run only: its entries are NaN and its
    error is under :data:`FAILURES`."""
    data = datasets.simulate(world, seed=seed, **world_options)
    failures: dict = {}
    runs = run_builtins(estimators, data, options, progress=False, failures=failures, engine=engine)
    estimates = dict(runs.estimates)
    for name, factory in (external or {}).items():
        try:
            estimates[name] = external_estimate(name, factory, data)
        except Exception as exc:  # noqa: BLE001 - the user's code: a failed run, not a crash
            failures[name] = failure(exc)
    out = {}
    for name in failures:
        out[name] = failed_entries(data.num_poses)
    for name, est in estimates.items():
        nees = np.full(data.num_poses, np.nan)
        error = np.full((data.num_poses, 3), np.nan)
        cov = np.full((data.num_poses, 3, 3), np.nan)
        steps = align(est, data)
        error[steps] = metrics.pose_error(data.truth.poses[steps], est.pose_mean)
        cov[steps] = est.pose_cov
        nees[steps] = metrics.nees(data.truth.poses[steps], est.pose_mean, est.pose_cov)
        check = est.metadata.get("reference_check")
        ok = np.nan if check is None else float(bool(check["ok"]))
        # once: the map NEES and the outcomes use it; ids checked against the truth
        match = checked_ids(est, correspondence(est, data), data.truth, None)
        out[name] = (nees, error, cov, float(est.runtime_s), _map_nees(data, est, match), ok)
        out[name] += (_association_counts(data, est, match),)
    out[BOUND] = _bound_information(data) if bound else None
    smoothed = any(est.distribution == "smoothed" for est in estimates.values())
    out[SMOOTHING] = _smoothing_information(data) if bound and smoothed else None
    out[FAILURES] = failures
    out[DISTRIBUTIONS] = {name: est.distribution for name, est in estimates.items()}
    return out


def _smoothing_information(data) -> np.ndarray | None:
    """The run's information over ``(x_k, map)`` given all its data, at the truth
    (:func:`dbnslam.graph.smoothing_bound`), or ``None`` where the bound does not exist or would
    exceed :data:`MAX_BOUND_ENTRIES`."""
    d = 3 + 2 * len(data.truth.landmark_ids)
    if data.num_poses * d * d > MAX_BOUND_ENTRIES:
        return None
    try:
        return graph.smoothing_bound(data, information=True).information
    except BoundError:
        return None


def failed_entries(num_poses: int) -> tuple:
    """The entries of an estimator that failed in this run: NaN everywhere."""
    nan = np.full(num_poses, np.nan)
    return (
        nan,
        np.full((num_poses, 3), np.nan),
        np.full((num_poses, 3, 3), np.nan),
        np.nan,
        np.full(3, np.nan),
        np.nan,
        np.full(len(OUTCOMES), np.nan),
    )


def _bound_information(data) -> np.ndarray | None:
    """The run's Fisher information at the truth (:func:`dbnslam.bound.filtering_bound`), or
    ``None`` where the bound does not exist or would exceed :data:`MAX_BOUND_ENTRIES`."""
    d = 3 + 2 * len(data.truth.landmark_ids)
    if data.num_poses * d * d > MAX_BOUND_ENTRIES:
        return None
    try:
        return filtering_bound(data, information=True).information
    except BoundError:
        return None


def _association_counts(data, est, match) -> np.ndarray:
    """``(len(OUTCOMES),)`` how many of the run's measurements had each association outcome
    (:mod:`dbnslam.compare.association`, ``match`` the estimate's correspondence); NaN when the
    estimate has no association log."""
    outcomes = association_outcomes(est, data, match)
    if outcomes is None:
        return np.full(len(OUTCOMES), np.nan)
    return np.bincount(outcomes.astype(int), minlength=len(OUTCOMES)).astype(float)


def _map_nees(data, est, match) -> np.ndarray:
    """``[mean landmark NEES, map-block NEES, its dof]`` of one run: the NEES (2 dof) of every
    landmark matched to a true one (:func:`~dbnslam.estimates.correspondence`: through the
    measurements it absorbed, never by raw id) averaged, and the NEES of the final joint over
    (last pose, each true landmark's primary estimate) against the truth (NaN without a final
    joint)."""
    t = data.truth
    rows = np.flatnonzero(match.labels >= 0)
    if not rows.size:
        return np.array([np.nan, np.nan, np.nan])
    index = {int(j): i for i, j in enumerate(t.landmark_ids)}
    true = t.landmarks[[index[int(j)] for j in match.labels[rows]]]
    lm = metrics.nees(true, est.landmark_mean[rows], est.landmark_cov[rows], angles=())
    if est.final_cov is None:
        return np.array([float(np.mean(lm)), np.nan, np.nan])
    primary = np.flatnonzero(match.primary)
    joint = est.final.reordered(match.ids[primary])
    true_primary = t.landmarks[[index[int(j)] for j in match.labels[primary]]]
    e = np.concatenate(
        [metrics.pose_error(t.poses[-1], joint.mean[:3]), true_primary.ravel() - joint.mean[3:]]
    )
    block = float(metrics.mahalanobis2(e, joint.cov))
    return np.array([float(np.mean(lm)), block, float(len(e))])
