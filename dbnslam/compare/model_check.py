"""The same-DBN check: does a filter implement *this* dynamic Bayesian network?

On the noise-free twin of a world (``simulate(world, noise=False)``: the truth is dead
reckoning, every measurement equals its prediction, the covariances keep their nominal values)
a filter started at the truth linearizes where the smoother does, so its every number is the
smoother's (DESIGN.md, "What proves the two sides agree"): its pose at step ``k`` and its
covariance equal iSAM2's filtering marginal of step ``k``, and its final joint over (pose,
landmarks) equals the batch smoother's joint marginal.  Any difference is a different model
(a dropped cross-covariance, a process noise in the wrong frame, a wrong Jacobian), not noise.

:func:`model_check` runs the estimator (a factory ``Dataset -> Estimate``, or an estimate made
on that twin, e.g. read from a file) and reports the largest Mahalanobis distance between the
means, the largest KL divergence and the largest deviation from 1 of the eigenvalues of
``P_ref^-1 P``, per step and for the final joint, and where they are (step, block).  Verdict
``same model`` when all are below :data:`TOLERANCE` (exact arithmetic reaches about 1e-12;
the tolerance leaves room for a diffuse landmark prior of 1 km), else ``model differs``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import linalg

from .. import datasets
from ..estimates import Estimate, align, correspondence
from ..parallel import CALL_TIMEOUT_S
from . import metrics
from .builtins import CompareError, run_builtins
from .estimators import external_estimate
from .tables import step_reference_columns

__all__ = ["TOLERANCE", "ModelCheck", "model_check"]

#: Largest Mahalanobis distance, KL and |eigenvalue - 1| of the same model.
TOLERANCE = 1e-4


@dataclass(frozen=True)
class ModelCheck:
    """What :func:`model_check` found: ``verdict`` (``"same model"`` / ``"model differs"``),
    ``reason`` (the largest deviation and where), and ``table``, one row per check (``per
    step`` against iSAM2's filtering marginals, ``final joint`` against batch's) with
    ``mahalanobis``, ``kl`` (never negative: the round-off of equal Gaussians is 0),
    ``eigenvalue_min``, ``eigenvalue_max``, ``where``."""

    name: str
    world: str
    verdict: str
    reason: str
    table: pd.DataFrame

    def __repr__(self) -> str:
        return f"ModelCheck({self.name!r} on {self.world!r}: {self.verdict}; {self.reason})"


def _final_rows(est: Estimate, ref: Estimate, data) -> dict:
    mine, theirs = correspondence(est, data).pairs(), correspondence(ref, data).pairs()
    common = [lab for lab in mine if lab in theirs]
    if est.final is None or ref.final is None:
        return {}
    e = est.final.reordered([mine[c] for c in common])
    s = ref.final.reordered([theirs[c] for c in common])
    names = ["pose"] + [f"landmark {int(mine[c])}" for c in common]
    singular = _singular_block(e.cov, names)
    if singular is not None:  # no KL and no ratio exist: the finding is the singular block
        return {
            "check": "final joint",
            "mahalanobis": np.inf,
            "kl": np.inf,
            "eigenvalue_min": 0.0,
            "eigenvalue_max": np.inf,
            "where": f"{singular}: its covariance is singular",
        }
    w, V = linalg.eigh(e.cov, s.cov)
    worst = int(np.argmax(np.abs(w - 1)))
    share = np.concatenate(
        [[np.sum(V[:3, worst] ** 2)], np.sum(V[3:, worst].reshape(-1, 2) ** 2, 1)]
    )
    d = metrics.wrapped_difference(s.mean, e.mean, (2,))
    return {
        "check": "final joint",
        "mahalanobis": float(np.sqrt(metrics.mahalanobis2(d, s.cov))),
        "kl": metrics.gaussian_kl(e.mean, e.cov, s.mean, s.cov, angles=(2,)),
        "eigenvalue_min": float(w[0]),
        "eigenvalue_max": float(w[-1]),
        "where": names[int(np.argmax(share))],
    }


def _singular_block(P: np.ndarray, names: list[str]) -> str | None:
    """The first block of ``P`` (pose, then each landmark) whose covariance is singular, or
    ``None`` when ``P`` is positive definite."""
    w = np.linalg.eigvalsh(P)
    if w[0] > 1e-12 * max(w[-1], np.finfo(float).tiny):
        return None
    cuts = [0, 3] + [3 + 2 * (i + 1) for i in range(len(names) - 1)]
    for name, a, b in zip(names, cuts[:-1], cuts[1:], strict=True):
        block = np.linalg.eigvalsh(P[a:b, a:b])
        if block[0] <= 1e-12 * max(block[-1], np.finfo(float).tiny):
            return name
    return "the joint"


def model_check(
    estimator,
    world: str = "loop",
    *,
    name: str = "estimate",
    timeout: float | None = CALL_TIMEOUT_S,
    **world_options,
):
    """Run the same-DBN check (module docstring) of ``estimator`` - a callable ``Dataset ->
    Estimate`` or an :class:`~dbnslam.estimates.Estimate` made on ``simulate(world,
    noise=False, **world_options)`` - and return a :class:`ModelCheck`.

    A callable runs in a worker process, ended after ``timeout`` seconds (default
    :data:`~dbnslam.parallel.CALL_TIMEOUT_S`, 600; ``None``: in this process, no limit): one
    that raises, exits, is killed or never returns ends the check with a
    :class:`~dbnslam.compare.CompareError` saying which."""
    if timeout is not None and (isinstance(timeout, bool) or not timeout > 0):
        raise CompareError(f"model_check: timeout must be a positive number of seconds, got "
                           f"{timeout!r}")  # fmt: skip
    data = datasets.simulate(world, noise=False, **world_options)
    est = external_estimate(name, estimator, data, timeout=timeout)
    steps = {name: align(est, data)}
    runs = run_builtins(("isam2", "batch"), data, progress=False, where="model_check")
    refs = {"filtering": "isam2", "smoothed": "batch", "joint": "batch"}
    estimates = {**runs.estimates, name: est}
    for other, e in runs.estimates.items():
        steps[other] = align(e, data)
    if est.distribution != "filtering":
        raise CompareError(f"model_check: {name!r} is {est.distribution}; the check is for filters")
    cols = step_reference_columns(est, steps, estimates, refs)
    ref = estimates["isam2"]
    d2 = metrics.mahalanobis2(
        metrics.pose_error(ref.pose_mean[steps[name]], est.pose_mean), ref.pose_cov[steps[name]]
    )
    dev = np.fmax(np.abs(cols["ref_cov_ratio_min"] - 1), np.abs(cols["ref_cov_ratio_max"] - 1))
    k = int(np.nanargmax(np.where(np.isfinite(dev), dev, -1)))
    rows = [
        {
            "check": "per step",
            "mahalanobis": float(np.sqrt(np.nanmax(d2))),
            "kl": float(np.nanmax(cols["ref_kl"])),
            "eigenvalue_min": float(np.nanmin(cols["ref_cov_ratio_min"])),
            "eigenvalue_max": float(np.nanmax(cols["ref_cov_ratio_max"])),
            "where": f"step {int(steps[name][k])}",
        }
    ]
    if final := _final_rows(est, estimates["batch"], data):
        rows.append(final)
    table = pd.DataFrame(rows).set_index("check")
    deviation = np.fmax(np.abs(table["eigenvalue_min"] - 1), np.abs(table["eigenvalue_max"] - 1))
    score = pd.concat([table["mahalanobis"], table["kl"], deviation], axis=1).max(axis=1)
    worst = score.idxmax()
    verdict = "same model" if float(score.max()) < TOLERANCE else "model differs"
    row = table.loc[worst]
    reason = (
        f"{worst} at {row['where']}: Mahalanobis {row['mahalanobis']:.3g}, KL {row['kl']:.3g}, "
        f"eigenvalues of P_ref^-1 P in [{row['eigenvalue_min']:.6g}, {row['eigenvalue_max']:.6g}]"
        f" (tolerance {TOLERANCE:g})"
    )
    if "singular" in str(row["where"]):  # say it as it is (a landmark placed without R's term)
        reason = f"{worst}: {row['where']} (the smoother's is not)"
    return ModelCheck(name, world, verdict, reason, table)
