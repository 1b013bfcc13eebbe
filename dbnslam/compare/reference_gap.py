"""The per-step reference checked in every comparison: iSAM2 against the exact filtering marginal.

iSAM2's filtering marginal after one update per step is what every filtering estimate is held
against (:data:`~dbnslam.compare.estimators.REFERENCES`); ``prefix-batch`` (batch on the data up
to step ``k``) is the exact one, quadratic in the run's length.  So :func:`~dbnslam.compare.
compare` solves a few sampled prefixes exactly and measures, at each sampled step ``k``:

* ``error_gap``: iSAM2's graph error minus the prefix optimum's (``0.5 chi^2`` units; at the
  evenly spaced steps, where iSAM2 recorded its error);
* ``mahalanobis``: the distance of iSAM2's mean under the exact marginal;
* ``cov_ratio_min`` / ``cov_ratio_max``: the extreme eigenvalues of ``P_exact^-1 P_isam2`` (1:
  the same covariance; 0.5: iSAM2 claims half the variance in that direction);
* ``kl``: ``KL(N(x_isam2, P_isam2) || N(x_exact, P_exact))`` (heading wrapped).

The steps are about ``gap_steps`` evenly spaced ones and the :data:`LARGEST_UPDATES` steps whose
update moved the newest pose furthest from where GTSAM linearized it
(:attr:`~dbnslam.graph.SmootherResult.step_update`: one Gauss-Newton step with far to go, a loop
closure), where a one-update-per-step approximation is weakest.

The covariance passes when every sampled ratio lies in :data:`COV_RATIO_TOLERANCE` and every KL
is below :data:`KL_TOLERANCE`.  Measured on the esde preset at 10 deg/step of heading noise (50
runs, seed 2026, every one of the 400 steps of each, ``docs/reference_at_10deg.py``): iSAM2's
ratios lie in [0.73, 1.42] and its KL below 0.06, so a correct iSAM2 is not flagged there, while
a covariance rotated by the estimate's heading instead of the linearization point's (the error
this check was made to catch) gives ratios 0.03-0.08 to 12-30 and KL 4.8-14 in every run.
When it fails, :func:`~dbnslam.compare.compare` makes ``prefix-batch`` the per-step reference.
"""

from __future__ import annotations

from contextlib import ExitStack
from dataclasses import replace

import numpy as np

from .. import graph
from ..estimates import Estimate, align
from ..numerics import mahalanobis2, wrapped_difference
from ..parallel import Background, TaskFailure
from . import metrics

__all__ = [
    "COV_RATIO_TOLERANCE",
    "KL_TOLERANCE",
    "LARGEST_UPDATES",
    "covariance_problem",
    "evenly_spaced_steps",
    "exact_at",
    "exact_reference",
    "sampled_steps",
    "start_from",
    "with_reference_gap",
]

#: The band the eigenvalues of ``P_exact^-1 P_reference`` must stay in (a factor sqrt(2) in
#: standard deviation either way).
COV_RATIO_TOLERANCE = (0.5, 2.0)
#: The largest KL divergence of the reference's Gaussian from the exact one at a sampled step.
KL_TOLERANCE = 1.0
#: How many of the steps with the largest update are sampled beside the evenly spaced ones.
LARGEST_UPDATES = 2


def sampled_steps(num_steps: int, every: int, step_update: np.ndarray | None) -> list[int]:
    """The steps checked: ``0, every, 2 every, ..., K`` and the :data:`LARGEST_UPDATES` steps
    of largest ``step_update`` (NaN ignored)."""
    steps = set(range(0, num_steps + 1, every)) | {num_steps}
    if step_update is not None:
        finite = np.flatnonzero(np.isfinite(step_update))
        order = finite[np.argsort(step_update[finite], kind="stable")[::-1]]
        steps |= {int(k) for k in order[:LARGEST_UPDATES]}
    return sorted(steps)


def evenly_spaced_steps(num_steps: int, every: int) -> list[int]:
    """The evenly spaced steps of the check, ``0, every, 2 every, ..., K``: known before iSAM2
    has run, so their exact solves can run beside it (:func:`exact_at`)."""
    return sampled_steps(num_steps, every, None)


def exact_at(data, steps, association, start: Estimate | None):
    """``prefix-batch`` solved at ``steps`` only, on the data up to the last of them (so no
    solve of the whole run is added), each prefix started from the previous one's optimum and
    the new variables from ``start``'s estimate (batch's, else the EKF's).  Returns the
    :class:`~dbnslam.graph.SmootherResult` of that shorter run (its per-step arrays index
    steps ``0 .. max(steps)``)."""
    last = max(steps)
    part = data if last == data.num_steps else data.prefix(last)
    if association is not None:
        association = np.asarray(association)[: part.num_measurements]
    initial = None
    if start is not None:
        poses, guess = start_from(start)
        initial = (poses[: last + 1], guess)
    return graph.smooth(
        part,
        "prefix-batch",
        params=graph.PrefixBatchParams(steps=tuple(int(k) for k in steps)),
        association=association,
        initial=initial,
        pose_marginals=False,
        progress=False,
        check=False,
    )


def with_reference_gap(
    data, isam2: Estimate, result, every: int, association, start: Estimate | None,
    evenly=None,
) -> Estimate:  # fmt: skip
    """``isam2`` (the estimate of the iSAM2 run ``result``) with metadata ``reference_gap``:
    ``{step: {error_gap, mahalanobis, cov_ratio_min, cov_ratio_max, kl}}`` against
    ``prefix-batch`` at the :func:`sampled_steps` (module docstring); ``start``: where the
    prefix solves start (batch's estimate, else the EKF's).  Two solves: :func:`exact_at` the
    :func:`evenly_spaced_steps` (``evenly``, when it was solved already, beside iSAM2) and at
    the steps of iSAM2's largest updates not among them, each from ``start``: the same numbers
    whichever ran first."""
    rows = {int(s): i for i, s in enumerate(align(isam2, data))}  # step -> row
    steps = [k for k in sampled_steps(data.num_steps, every, result.step_update) if k in rows]
    even = evenly_spaced_steps(data.num_steps, every)
    if evenly is None:
        evenly = exact_at(data, even, association, start)
    solved = {k: evenly for k in even}
    if top := [k for k in steps if k not in solved]:
        solved |= dict.fromkeys(top, exact_at(data, top, association, start))
    mine = {int(k): v for k, v in isam2.metadata.get("step_error", {}).items()}
    gap = {}
    for k in steps:
        exact = solved[k]
        x, P = isam2.pose_mean[rows[k]], isam2.pose_cov[rows[k]]
        x_ex, P_ex = exact.filter_mean[k], exact.filter_cov[k]
        e = wrapped_difference(x, x_ex)
        entry = {"error_gap": mine[k] - float(exact.step_error[k]) if k in mine else np.nan}
        entry["mahalanobis"] = float(mahalanobis2(e, P_ex)) ** 0.5  # NaN where anchored
        entry["cov_ratio_min"] = entry["cov_ratio_max"] = entry["kl"] = np.nan
        if _definite(P) and _definite(P_ex):  # an exact anchor (covariance 0) has no ratio
            w = metrics.covariance_ratio_eigenvalues(P_ex, P)
            entry["cov_ratio_min"], entry["cov_ratio_max"] = float(w[0]), float(w[-1])
            entry["kl"] = metrics.gaussian_kl(x, P, x_ex, P_ex, angles=(2,))
        gap[str(k)] = entry
    return replace(isam2, metadata={**isam2.metadata, "reference_gap": gap})


def start_from(estimate: Estimate) -> tuple:
    """``(poses (K + 1, 3), {landmark id: xy})`` of an estimate over every pose: a start for the
    smoothers (``graph.smooth(..., initial=)``)."""
    guess = dict(zip(estimate.landmark_ids.tolist(), estimate.landmark_mean, strict=True))
    return estimate.pose_mean, guess


def _definite(P: np.ndarray) -> bool:
    w = np.linalg.eigvalsh(P)
    return bool(w[0] > 1e-12 * max(w[-1], np.finfo(float).tiny))


def covariance_problem(estimate: Estimate) -> str | None:
    """Why the per-step covariance of ``estimate`` (with metadata ``reference_gap``) fails its
    check against the exact filtering marginal, or ``None`` when it passes or was not
    checked."""
    gap = estimate.metadata.get("reference_gap")
    if not gap:
        return None
    lo, hi = COV_RATIO_TOLERANCE
    bad = []
    for k, g in gap.items():
        r0, r1, kl = g.get("cov_ratio_min"), g.get("cov_ratio_max"), g.get("kl")
        if r0 is None or not np.isfinite(r0):
            continue
        if r0 < lo or r1 > hi or kl > KL_TOLERANCE:
            bad.append((int(k), r0, r1, kl))
    if not bad:
        return None
    k, r0, r1, kl = max(bad, key=lambda b: b[3])
    steps = ", ".join(str(b[0]) for b in sorted(bad))
    return (
        f"its per-step covariance differs from the exact filtering marginal (prefix batch) at "
        f"steps {steps} of those sampled: at step {k} eig(P_exact^-1 P) in [{r0:.3g}, "
        f"{r1:.3g}] and KL {kl:.3g} (tolerance [{lo:g}, {hi:g}] and KL {KL_TOLERANCE:g})"
    )


#: About how many steps ``prefix-batch`` covers when it replaces iSAM2 as the per-step reference.
FALLBACK_STEPS = 100


def exact_reference(
    data, isam2: Estimate, association, start: Estimate | None, why: str, jobs: int = 1
):
    """``prefix-batch``'s estimate at about :data:`FALLBACK_STEPS` evenly spaced steps and those
    of ``isam2``'s check, to be the per-step reference instead of iSAM2 (whose covariance
    failed its check: ``why``); its metadata ``comparison_note`` says so.

    The steps are solved in two runs of :func:`exact_at` of about equal cost (a solve costs
    about its prefix's length), each started from ``start``: the earlier steps, and the later
    ones with the whole run.  With ``jobs > 1`` the earlier run is made in a worker process
    beside this one (:class:`dbnslam.parallel.Background`); the numbers are the same, bit for
    bit, for every ``jobs``."""
    every = max(1, -(-data.num_steps // FALLBACK_STEPS))
    checked = {int(k) for k in isam2.metadata.get("reference_gap", {})}
    steps = sorted(set(range(0, data.num_steps + 1, every)) | checked | {data.num_steps})
    earlier, later = _halves(steps)
    task = (data, earlier, association, start)
    with ExitStack() as stack:
        beside = stack.enter_context(Background(_solved_steps, task)) if jobs > 1 else None
        result = exact_at(data, later, association, start)
        first = _solved_steps(task) if beside is None else beside.result()
        if isinstance(first, TaskFailure):  # its own error, raised here
            first = _solved_steps(task)
    means, covs, errors = (
        np.array(a) for a in (result.filter_mean, result.filter_cov, result.step_error)
    )
    rows = np.asarray(earlier, dtype=int)
    means[rows], covs[rows], errors[rows] = first
    result = replace(result, filter_mean=means, filter_cov=covs, step_error=errors)
    estimate = result.estimate("prefix-batch")
    if association is not None:
        estimate = replace(estimate, association=np.asarray(association))
    note = (
        f"added as the per-step reference of the filtering estimates at {estimate.num_poses} "
        f"steps, instead of iSAM2, whose {why.removeprefix('its ')}"
    )
    return replace(estimate, metadata={**estimate.metadata, "comparison_note": note})


def _halves(steps: list[int]) -> tuple[list[int], list[int]]:
    """``steps`` (sorted, the last the run's) cut where the prefixes' lengths (each solve's
    cost) sum to half on either side; the later half keeps the last step."""
    cost = np.cumsum(np.asarray(steps, dtype=float) + 1.0)
    cut = int(np.searchsorted(cost, cost[-1] / 2.0))
    cut = min(max(cut, 1), len(steps) - 1) if len(steps) > 1 else 0
    return steps[:cut], steps[cut:]


def _solved_steps(task) -> tuple:
    """``(filter_mean, filter_cov, step_error)`` of :func:`exact_at` at the task's steps, in
    their order (what a worker sends back: arrays, no GTSAM object)."""
    data, steps, association, start = task
    if not steps:
        return np.empty((0, 3)), np.empty((0, 3, 3)), np.empty(0)
    result = exact_at(data, steps, association, start)
    return result.filter_mean[steps], result.filter_cov[steps], result.step_error[steps]
