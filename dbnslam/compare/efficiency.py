"""Efficiency over Monte Carlo runs: how close each estimator's accuracy is to the information
bound (:mod:`dbnslam.bound`), and where its claimed covariance is below it.

Per step ``k`` and estimator, over the ``R`` runs (each with its own true trajectory, and so its
own conditional bound ``B_r,k``):

* ``mse_xy`` = mean over runs of ``|p_true - p_est|^2`` (m^2), the position error;
* ``bound_xy`` = mean over runs of ``tr(B_r,k)`` over the position block (m^2).  Each run's
  error covariance is at least its bound, so their average is at least the average bound: the
  Monte Carlo bound of the problem, with its standard error over the runs (``bound_se``);
* ``efficiency`` = ``mse_xy / bound_xy`` (1 = efficient; above 1, accuracy left on the table),
  with its Monte Carlo standard error ``efficiency_se`` (delta method, the two means' errors
  and their correlation over the runs);
* ``claimed_below`` = the share of runs in which the estimator's claimed pose covariance lies
  below that run's bound in some direction (smallest generalized eigenvalue of
  ``(P_claimed, B)`` below ``1 - 1e-9``): a claim no estimator can honour.  ``flagged`` marks the
  steps where it holds in at least half the runs.

``overall``: the same sums over the steps (step 0 skipped by default: the prior), per
estimator.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import linalg

__all__ = ["CLAIM_TOLERANCE", "efficiency_table"]

#: How far below the bound a claimed covariance must be, relatively, to be flagged.
CLAIM_TOLERANCE = 1e-9


def _below(P: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``(runs,)`` whether ``P`` lies below ``B`` in some direction, per run (NaN: not
    claimed or no bound)."""
    out = np.full(len(P), np.nan)
    for r, (p, b) in enumerate(zip(P, B, strict=True)):
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(b))):
            continue
        keep = np.diag(b) > 0  # a component the bound pins exactly (a known prior) is left out
        if not np.any(keep):
            continue
        b, p = b[np.ix_(keep, keep)], p[np.ix_(keep, keep)]
        try:
            out[r] = float(linalg.eigvalsh(p, b)[0] < 1.0 - CLAIM_TOLERANCE)
        except linalg.LinAlgError:  # a bound that is singular where its diagonal is not
            continue
    return out


def _ratio_se(a: np.ndarray, b: np.ndarray) -> float:
    """Standard error of ``mean(a) / mean(b)`` over paired runs (delta method)."""
    n = len(a)
    if n < 2:
        return np.nan
    ma, mb = a.mean(), b.mean()
    cov = np.cov(a, b)
    var = (cov[0, 0] / mb**2 - 2 * ma * cov[0, 1] / mb**3 + ma**2 * cov[1, 1] / mb**4) / n
    return float(np.sqrt(max(var, 0.0)))


def efficiency_table(mc, skip_first: bool = True) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(per_step, overall)`` of :class:`~dbnslam.compare.montecarlo.MonteCarloResult` ``mc``
    (the module docstring defines every column)."""
    bound_xy = mc.bounds[:, :, 0, 0] + mc.bounds[:, :, 1, 1]  # (runs, K + 1)
    first = 1 if skip_first else 0
    steps, overall = [], []
    for name, errors in mc.errors.items():
        sq = np.sum(errors[..., :2] ** 2, axis=-1)  # (runs, K + 1)
        below = np.stack([_below(mc.covs[name][:, k], mc.bounds[:, k]) for k in range(sq.shape[1])])
        with np.errstate(invalid="ignore", divide="ignore"):
            mse, bnd = sq.mean(axis=0), bound_xy.mean(axis=0)
            share = np.nanmean(below, axis=1) if np.any(np.isfinite(below)) else below[:, 0]
        se = [_ratio_se(sq[:, k], bound_xy[:, k]) for k in range(sq.shape[1])]
        steps.append(
            pd.DataFrame(
                {
                    "estimator": name,
                    "step": np.arange(sq.shape[1]),
                    "mse_xy": mse,
                    "bound_xy": bnd,
                    "bound_se": bound_xy.std(axis=0, ddof=1) / np.sqrt(mc.runs),
                    "efficiency": mse / bnd,
                    "efficiency_se": se,
                    "claimed_below": share,
                    "flagged": share >= 0.5,
                }
            )
        )
        total_sq, total_b = sq[:, first:].sum(axis=1), bound_xy[:, first:].sum(axis=1)
        overall.append(
            {
                "estimator": name,
                "runs": mc.runs,
                "efficiency": float(total_sq.mean() / total_b.mean()),
                "efficiency_se": _ratio_se(total_sq, total_b),
                "rmse_xy": float(np.sqrt(sq[:, first:].mean())),
                "bound_rmse_xy": float(np.sqrt(bound_xy[:, first:].mean())),
                "steps_flagged": int(np.sum(share[first:] >= 0.5)),
                "claimed_below": float(np.nanmean(below[first:])),
            }
        )
    return pd.concat(steps, ignore_index=True), pd.DataFrame(overall).set_index("estimator")
