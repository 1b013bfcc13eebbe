"""Efficiency over Monte Carlo runs: how close each estimator's accuracy is to the information
bound (:mod:`dbnslam.bound`), and where its claimed covariance is below it.

The bound of the Monte Carlo problem (trajectories random, as the simulator draws them) is the
unconditional posterior Cramér-Rao bound: the inverse of the *average* over the runs of each
run's Fisher information over ``(x_k, map)`` (Tichavský et al. 1998; each run's information is
its conditional bound's inverse, :func:`dbnslam.bound.filtering_bound`).  Averaging the
information, not the bounds, matters: by Jensen's inequality the average of the runs'
conditional bounds is larger, and an efficient estimator's error falls below it.

Each estimate is held against the bound of the distribution it claims: a filtering estimate
(``x_k`` given the data up to ``k``) against the filtering bound, a smoothed one (batch's:
``x_k`` given all the data) against the smoothing bound, each run's information over ``(x_k,
map)`` given all its data (:func:`dbnslam.graph.smoothing_bound`), averaged the same way.  A
smoothed estimate beats the filtering bound wherever later data help (a correct batch smoother
on the esde preset: efficiency 0.63 against it, "below the bound" at 55 of 60 steps), so judged
against it its efficiency would say nothing; each row's ``bound`` says which bound it is.

Per step ``k`` and estimator, over the ``R`` runs:

* ``mse_xy`` = mean of ``|p_true - p_est|^2`` (m^2), the position error;
* ``bound_xy`` = the trace of the position block of that bound (m^2), ``bound_se`` its Monte
  Carlo standard error (bootstrap over the runs);
* ``efficiency`` = ``mse_xy / bound_xy`` (1 = efficient; above 1, accuracy left on the table),
  ``efficiency_se`` its Monte Carlo standard error (the same bootstrap, runs resampled with
  their errors and their information);
* ``claimed_ratio`` = the smallest generalized eigenvalue of (the estimator's average claimed
  pose covariance, the bound's pose block): how far below the bound the claim reaches in its
  worst direction (1: at the bound; 0.5: half the variance any estimator can have there);
  ``flagged`` the steps where it is below ``1 - CLAIM_MARGIN`` (the margin covers the bound's
  Monte Carlo error), a claim no estimator can honour.

``overall``: the same over every step (step 0, the prior, skipped by default), per estimator.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import linalg

from .builtins import CompareError
from .information_sums import InformationSums

__all__ = ["BOOTSTRAP", "CLAIM_MARGIN", "efficiency_table", "pcrb", "pcrb_of"]

#: How far below the bound (relatively, in the worst direction) an average claimed covariance
#: must reach to be flagged.
CLAIM_MARGIN = 0.1
#: Bootstrap resamples of the runs for the Monte Carlo errors.
BOOTSTRAP = 200


def pcrb(information: np.ndarray) -> np.ndarray:
    """``(K + 1, 3, 3)``: the pose block of the inverse of the runs' average information
    ``information`` ``(runs, K + 1, d, d)`` (NaN where a run's is NaN); states no run has seen
    yet (zero rows) are left out."""
    return pcrb_of(information.mean(axis=0))


def _decoupled(J: np.ndarray, in_place: bool = False) -> np.ndarray:
    """``J`` ``(..., d, d)`` with the states no run has seen yet (zero rows) set to identity:
    decoupled, so the pose block of the inverse is not touched (``in_place``: ``J`` itself)."""
    unseen = ~np.any(J, axis=-1)
    if not unseen.any():
        return J
    J = J if in_place else J.copy()
    J[unseen] = 0.0
    idx = np.nonzero(unseen)
    J[(*idx, idx[-1])] = 1.0
    return J


def pcrb_of(J: np.ndarray) -> np.ndarray:
    """``(K + 1, 3, 3)``: the pose block of the inverse of an average information ``J``
    ``(K + 1, d, d)``; NaN at the steps where it is not finite."""
    J = _decoupled(J)
    out = np.full((len(J), 3, 3), np.nan)
    ok = np.all(np.isfinite(J), axis=(1, 2))
    out[ok] = np.linalg.inv(J[ok])[:, :3, :3]
    return out


def _position_trace(J: np.ndarray) -> np.ndarray:
    """``(n,)``: the trace of the position block of the inverse of each of ``J`` ``(n, d, d)``
    (finite, symmetric positive definite) with the pose ordered *last*: ``J = L L^T`` and the
    pose block of ``J^-1`` is ``M^T M`` with ``M`` the inverse of ``L``'s last 3 x 3 block
    (``L^-1`` is lower triangular), so one Cholesky factorization gives it; a solve where the
    factorization fails (not positive definite to rounding)."""
    d = J.shape[-1]
    try:
        L = np.linalg.cholesky(J)[:, -3:, -3:]
        M = np.linalg.inv(L)
        return np.sum(M[:, :, :2] ** 2, axis=(1, 2))
    except np.linalg.LinAlgError:
        E = np.zeros((d, 3))
        E[-3:, -3:] = np.eye(3)
        cols = np.linalg.solve(J, np.broadcast_to(E, (len(J), d, 3)))
        return cols[:, -3, 0] + cols[:, -2, 1]


def _worst_ratio(P: np.ndarray, B: np.ndarray) -> float:
    """The smallest generalized eigenvalue of ``(P, B)``: ``P``'s variance over ``B``'s in the
    direction where it is smallest (NaN: not claimed, or no bound)."""
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(B))):
        return np.nan
    keep = np.diag(B) > 0  # a component the bound pins exactly (a known prior) is left out
    if not np.any(keep):
        return np.nan
    try:
        return float(linalg.eigvalsh(P[np.ix_(keep, keep)], B[np.ix_(keep, keep)])[0])
    except linalg.LinAlgError:
        return np.nan


def _counts(units: int) -> np.ndarray:
    """``(BOOTSTRAP, units)``: how often each unit is drawn in each bootstrap resample (the
    draws of resampling ``units`` runs with replacement, ``default_rng(0)``)."""
    draws = np.random.default_rng(0).integers(0, units, size=(BOOTSTRAP, units))
    return np.stack([np.bincount(d, minlength=units) for d in draws]).astype(float)


#: Bootstrap resamples whose information is formed at once (memory: this many ``(K + 1, d,
#: d)`` arrays).
_CHUNK = 16


def _bounds(sums: InformationSums, leave_out):
    """The bound's pose blocks ``(K + 1, 3, 3)`` from the runs' information ``sums`` (less the
    runs ``leave_out``), the bootstrap's trace of the position block ``(B, K + 1)``, the draws'
    counts of each unit ``(B, U)``, and each unit's run numbers.  The bootstrap is
    count-weighted: each resample's information is ``sum_u c_u S_u / sum_u c_u n_u`` over the
    units (blocks and loose runs, :mod:`.information_sums`), the average over the resampled
    runs without copying any run's information."""
    units = list(sums.units(leave_out))
    runs = [r for _, r in units]
    n = np.array([len(r) for r in runs], dtype=float)
    total = units[0][0].copy()
    for S, _ in units[1:]:  # in run order: the sum one call and merged shards both make
        total += S
    bound = pcrb_of(total / n.sum())
    d = total.shape[-1]
    last = np.r_[3:d, 0:3]  # the pose last (_position_trace), once for every resample
    stacked = np.stack([S[:, last][:, :, last] for S, _ in units])  # (U, K + 1, d, d)
    missing = np.isnan(stacked).any(axis=(2, 3)).astype(float)  # (U, K + 1): a singular step
    stacked = np.nan_to_num(stacked, nan=0.0).reshape(len(units), -1)
    counts = _counts(len(units))
    traces = np.full((BOOTSTRAP, len(total)), np.nan)
    for lo in range(0, BOOTSTRAP, _CHUNK):
        c = counts[lo : lo + _CHUNK]
        J = c @ stacked
        J /= (c @ n)[:, None]
        J = _decoupled(J.reshape(len(c) * len(total), d, d), in_place=True)
        bad = ((c @ missing) > 0).ravel()  # a drawn run singular at that step
        J[bad] = np.eye(d)
        trace = _position_trace(J)
        trace[bad] = np.nan
        traces[lo : lo + _CHUNK] = trace.reshape(len(c), len(total))
    return bound, traces, counts, runs


def efficiency_table(mc, skip_first: bool = True) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(per_step, overall)`` of :class:`~dbnslam.compare.montecarlo.MonteCarloResult` ``mc``
    (the module docstring defines every column).  A filtering estimate is held against the
    filtering bound, a smoothed one (batch's) against the smoothing bound
    (:func:`smoothing_pcrb`); each row's ``bound`` says which.  The runs an estimator failed are
    left out of its rows (its bound is then over the runs it ran)."""
    distributions = mc.distributions or {}
    first = 1 if skip_first else 0
    steps, overall = [], []
    cache: dict = {}
    position = {int(r): i for i, r in enumerate(mc.held_runs)}
    for name, errors in mc.errors.items():
        kind = distributions.get(name, "filtering")
        sums = mc.information_sums(kind)
        if sums is None:
            raise CompareError(
                f"efficiency: {name} is a {kind} estimate and these runs hold no {kind} bound "
                "(monte_carlo(..., bound=True) keeps the smoothing one when a smoothed "
                "estimator runs)"
            )
        ran = np.flatnonzero(mc.ran(name))
        left_out = sorted(int(r) for r in (mc.failures or {}).get(name, {}))
        key = (kind, tuple(left_out))
        if key not in cache:
            cache[key] = _bounds(sums, left_out)
        bound, boot_xy, counts, unit_runs = cache[key]
        bxy = bound[:, 0, 0] + bound[:, 1, 1]
        valid = np.isfinite(bxy) & (bxy > 0)
        sq = np.sum(errors[..., :2] ** 2, axis=-1)  # (runs, K + 1)
        mse = sq[ran].mean(axis=0)
        unit_sq = np.stack([sq[[position[r] for r in runs]].sum(axis=0) for runs in unit_runs])
        n = np.array([len(runs) for runs in unit_runs], dtype=float)
        boot_mse = (counts @ unit_sq) / (counts @ n)[:, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            boot_eff = boot_mse / boot_xy
        bound_se, eff_se = boot_xy.std(axis=0, ddof=1), boot_eff.std(axis=0, ddof=1)
        use = valid.copy()
        use[:first] = False
        boot_total = boot_mse[:, use].sum(axis=1) / boot_xy[:, use].sum(axis=1)
        total_se = float(boot_total.std(ddof=1))
        with np.errstate(invalid="ignore", divide="ignore"):
            eff = np.where(valid, mse / np.where(valid, bxy, 1.0), np.nan)
        claim = mc.claimed_mean(name)
        ratio = np.array([_worst_ratio(claim[k], bound[k]) for k in range(len(bound))])
        flagged = np.isfinite(ratio) & (ratio < 1.0 - CLAIM_MARGIN)
        steps.append(
            pd.DataFrame(
                {
                    "estimator": name,
                    "bound": kind,
                    "step": np.arange(len(mse)),
                    "mse_xy": mse,
                    "bound_xy": bxy,
                    "bound_se": np.where(valid, bound_se, np.nan),
                    "efficiency": eff,
                    "efficiency_se": np.where(valid, eff_se, np.nan),
                    "claimed_ratio": ratio,
                    "flagged": flagged,
                }
            )
        )
        total = mse[use].sum() / bxy[use].sum()
        overall.append(
            {
                "estimator": name,
                "bound": kind,
                "runs": len(ran),
                "efficiency": float(total),
                "efficiency_se": total_se,
                "rmse_xy": float(np.sqrt(mse[use].mean())),
                "bound_rmse_xy": float(np.sqrt(bxy[use].mean())),
                "steps_flagged": int(np.sum(flagged[use])),
                "claimed_ratio_median": float(np.nanmedian(ratio[use])),
            }
        )
    return pd.concat(steps, ignore_index=True), pd.DataFrame(overall).set_index("estimator")
