"""What a smoother run returns: estimates and marginals in global coordinates, DataFrames."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ..errors import GraphError, InvalidArgument
from ..estimates import Estimate
from ..joint import JointGaussian
from ..lazy import lazy_import
from ..tables import landmark_table, pose_table

stats = lazy_import("scipy.stats")  # chi2 for the optimum's tests, on first use

__all__ = ["OPTIMUM_FALSE_ALARM", "WRONG_MINIMUM_RATIO", "SmootherResult"]

#: How often, at most, :meth:`SmootherResult.reference_check` refuses a correct batch optimum:
#: the one-sided tail of the chi-square distribution of ``2 x error`` beyond its bound.
OPTIMUM_FALSE_ALARM = 1e-6

#: ``2 x error`` above this many times its degrees of freedom is no noise model's doing but a
#: wrong minimum (a noise model off by a factor 2 in standard deviation gives 4; the wrong
#: minimum Monte Carlo found on the esde preset gave 86).  Victoria Park's first 1000 steps
#: give 1.6, a noise model too small, which :meth:`SmootherResult.optimum_test` reports.
WRONG_MINIMUM_RATIO = 4.0


@dataclass(frozen=True, eq=False)
class SmootherResult:
    """Estimates of :func:`dbnslam.graph.smooth`; every covariance in global coordinates.

    Attributes
    ----------
    method
        ``"batch"``, ``"isam2"`` or ``"fixed-lag"``.
    pose_mean, pose_cov
        ``(K + 1, 3)``, ``(K + 1, 3, 3)``: the smoothed estimate of every pose and its marginal
        (fixed-lag: each pose as it left the window; NaN covariance once marginalized).
    landmark_ids, landmark_mean, landmark_cov
        ``(L,)`` ids, ``(L, 2)`` positions and ``(L, 2, 2)`` marginals.
    final
        Joint Gaussian over the last pose and every landmark.
    filter_mean, filter_cov
        ``(K + 1, 3)``, ``(K + 1, 3, 3)``: for ``isam2`` and ``fixed-lag``, the estimate and
        marginal of ``x_k`` right after step ``k`` (the filtering distribution the EKF claims
        to track); ``None`` for ``batch``.
    joints
        ``{step: JointGaussian}`` over ``x_k`` and the landmarks seen so far (``isam2`` with
        ``joint_every`` / ``joint_steps``), and the final step.
    iterations, error
        Levenberg-Marquardt iterations and final error ``0.5 sum ||r||^2`` (batch), or the
        final graph error (incremental).
    dof
        (batch) degrees of freedom of the optimum's residual: residual dimensions ``m`` of all
        factors minus variable dimensions ``n``; see :meth:`optimum_test`.
    converged
        (batch) whether Levenberg-Marquardt stopped by converging, not on its iteration limit;
        see :meth:`reference_check`.
    seconds, marginal_seconds
        Wall time of the whole run and of recovering the marginals.
    step_seconds, filter_seconds
        ``(K + 1,)`` wall time of each step's update, and of reading that step's filtering
        estimate and pose marginal (``filter_mean``, ``filter_cov``) after it (incremental
        methods), else ``None``.
    estimate_seconds
        ``(K + 1,)`` the part of ``filter_seconds`` spent reading the estimate
        (``calculateEstimatePose2``, which brings iSAM2's solution up to date; the rest is the
        marginal, and the graph error where ``error_every`` records it), else ``None``.
    step_error
        ``(K + 1,)`` graph error (``0.5 sum ||r||^2``) of the estimate of the data up to step
        ``k`` after that step, at the steps it was recorded (NaN elsewhere): ``prefix-batch``
        (the optimum), ``isam2`` with ``converge`` (every step) or ``error_every``; else
        ``None``.  iSAM2's minus prefix batch's is how far the per-step reference is from the
        optimum of the same data.
    step_update
        ``(K + 1,)`` (incremental methods) how far step ``k``'s update moved the newest pose
        from the point GTSAM linearized it at (its initial guess, for a pose not yet
        relinearized), as a Mahalanobis distance under its filtering marginal: large where one
        Gauss-Newton step had far to go (a loop closure), so where the per-step reference is
        checked (:func:`dbnslam.compare.compare`); NaN at steps not covered; else ``None``.
    extra_updates
        ``(K + 1,)`` the updates without new factors iSAM2 made after each step to converge
        (``ISAM2Params(converge=True)``), else ``None``.
    gtsam
        The GTSAM objects: ``graph``, ``values`` (the estimate), and ``marginals`` or
        ``isam2`` / ``smoother``, for users who want to go further (not kept by pickling or
        ``copy.deepcopy``).
    """

    dataset: str
    method: str
    pose_ids: np.ndarray
    pose_mean: np.ndarray
    pose_cov: np.ndarray
    landmark_ids: np.ndarray
    landmark_mean: np.ndarray
    landmark_cov: np.ndarray
    final: JointGaussian
    filter_mean: np.ndarray | None = None
    filter_cov: np.ndarray | None = None
    joints: dict[int, JointGaussian] = field(default_factory=dict)
    iterations: int | None = None
    converged: bool | None = None
    error: float | None = None
    dof: int | None = None
    seconds: float = 0.0
    marginal_seconds: float = 0.0
    step_seconds: np.ndarray | None = None
    filter_seconds: np.ndarray | None = None
    estimate_seconds: np.ndarray | None = None
    step_error: np.ndarray | None = None
    step_update: np.ndarray | None = None
    extra_updates: np.ndarray | None = None
    gtsam: dict[str, Any] = field(default_factory=dict)

    def __getstate__(self) -> dict:
        """Pickling and copying keep every array and leave out the GTSAM objects (a factor
        graph with Python callbacks does not serialize): ``gtsam`` is empty in the copy."""
        state = dict(self.__dict__)
        state["gtsam"] = {}
        return state

    def __setstate__(self, state: dict) -> None:
        for key, value in state.items():
            object.__setattr__(self, key, value)

    def to_frame(self, filtered: bool = False) -> pd.DataFrame:
        """One row per step: pose mean, standard deviations, correlations (smoothed by default,
        the filtering distribution with ``filtered=True``)."""
        if filtered and self.filter_mean is None:
            raise InvalidArgument(f"a {self.method} run has no per-step filtering distribution")
        if filtered:
            return pose_table(self.method, self.pose_ids, self.filter_mean, self.filter_cov)
        return pose_table(self.method, self.pose_ids, self.pose_mean, self.pose_cov)

    def optimum_test(self, confidence: float = 0.95) -> dict:
        """The chi-square test of the batch optimum, for data without ground truth: if the
        noise model is right (and the problem nearly linear at the optimum), ``2 x error`` is
        chi-square with ``dof = m - n`` degrees of freedom.  Returns ``statistic`` (``2 x
        error``), ``dof``, the two-sided band ``lo``, ``hi`` and ``verdict``: ``"consistent"``,
        ``"noise model too small"`` (above the band: the residuals exceed what the
        covariances allow) or ``"noise model too large"`` (below it)."""
        if self.dof is None or self.error is None:
            raise GraphError(f"optimum_test needs a batch result, not {self.method!r}")
        a = 1.0 - confidence
        lo, hi = stats.chi2.ppf([a / 2, 1 - a / 2], self.dof)
        value = 2.0 * self.error
        verdict = "consistent"
        if value > hi:
            verdict = "noise model too small"
        elif value < lo:
            verdict = "noise model too large"
        return {
            "statistic": value,
            "dof": self.dof,
            "lo": float(lo),
            "hi": float(hi),
            "verdict": verdict,
        }

    def reference_check(self) -> dict:
        """Whether this batch optimum is one a comparison can rest on, as ``{"ok": bool,
        "reason": str, "statistic": 2 x error, "dof", "bound"}``: it fails when
        Levenberg-Marquardt stopped on its iteration limit, or when ``2 x error`` exceeds both
        the chi-square quantile of ``dof`` degrees of freedom at ``1 -``
        :data:`OPTIMUM_FALSE_ALARM` and :data:`WRONG_MINIMUM_RATIO` times ``dof`` (residuals
        several times what the covariances allow: a wrong local minimum, from a poor start, or
        a noise model wrong by more than a factor 2).  On a correct model near its optimum it
        fails with probability at most :data:`OPTIMUM_FALSE_ALARM`; how well the noise model
        fits is :meth:`optimum_test`'s question."""
        if self.dof is None or self.error is None:
            raise GraphError(f"reference_check needs a batch result, not {self.method!r}")
        statistic = 2.0 * float(self.error)
        quantile = float(stats.chi2.isf(OPTIMUM_FALSE_ALARM, max(self.dof, 1)))
        bound = max(quantile, WRONG_MINIMUM_RATIO * self.dof)
        out = {"statistic": statistic, "dof": int(self.dof), "bound": bound}
        if self.converged is False:
            reason = (
                f"Levenberg-Marquardt stopped on its iteration limit ({self.iterations} "
                "iterations) before converging"
            )
            return {"ok": False, "reason": reason, **out}
        if statistic > bound:
            reason = (
                f"2 x error = {statistic:.6g} is {statistic / max(self.dof, 1):.3g} times its "
                f"{self.dof} degrees of freedom (bound {bound:.6g}, false-alarm rate at most "
                f"{OPTIMUM_FALSE_ALARM:g}): a wrong local minimum, or a noise model wrong by "
                "more than a factor 2"
            )
            return {"ok": False, "reason": reason, **out}
        return {"ok": True, "reason": "converged, 2 x error within its chi-square bound", **out}

    def estimate(self, name: str | None = None, distribution: str | None = None) -> Estimate:
        """This run as an :class:`~dbnslam.estimates.Estimate` named ``name`` (default the
        method).  ``distribution``: ``"filtering"`` (the default for ``isam2`` and
        ``fixed-lag``: ``x_k`` right after step ``k``, what a filter claims) or ``"smoothed"``
        (the default, and the only one, for ``batch``)."""
        if distribution is None:
            distribution = "smoothed" if self.filter_mean is None else "filtering"
        if distribution == "filtering" and self.filter_mean is None:
            raise InvalidArgument(f"a {self.method} run has no per-step filtering distribution")
        filtering = distribution == "filtering"
        rows = slice(None)
        if filtering:  # the steps it covers (prefix-batch may cover every N-th)
            rows = np.flatnonzero(np.all(np.isfinite(self.filter_mean), axis=1))
        return Estimate(
            name=name or self.method,
            distribution=distribution,
            pose_ids=self.pose_ids[rows],
            pose_mean=(self.filter_mean if filtering else self.pose_mean)[rows],
            pose_cov=(self.filter_cov if filtering else self.pose_cov)[rows],
            landmark_ids=self.landmark_ids,
            landmark_mean=self.landmark_mean,
            landmark_cov=self.landmark_cov,
            final_cov=self.final.cov,
            joints=self._joints_by_row(filtering, rows),
            runtime_s=self.seconds,
            metadata={
                "estimator": f"dbnslam.graph.smooth(method={self.method!r})",
                "dataset": self.dataset,
                **({"reference_check": self.reference_check()} if self.dof is not None else {}),
                **({"step_error": self._recorded_errors()} if self.step_error is not None else {}),
            },
        )

    def _recorded_errors(self) -> dict[str, float]:
        """``{step: graph error}`` where :attr:`step_error` was recorded (JSON-ready keys)."""
        steps = np.flatnonzero(np.isfinite(self.step_error))
        return {str(int(k)): float(self.step_error[k]) for k in steps}

    def _joints_by_row(self, filtering: bool, rows) -> dict:
        """The joints keyed by the estimate's rows (a filtering estimate may cover a subset of
        the steps; a smoothed one keeps the final joint only)."""
        K = len(self.pose_ids) - 1
        if not filtering:
            return {k: j for k, j in self.joints.items() if k == K}
        row_of = {int(step): i for i, step in enumerate(np.arange(K + 1)[rows])}
        return {row_of[k]: j for k, j in self.joints.items() if k in row_of}

    def landmarks_frame(self) -> pd.DataFrame:
        """One row per landmark: mean and marginal covariance entries."""
        return landmark_table(self.method, self.landmark_ids, self.landmark_mean, self.landmark_cov)

    def __repr__(self) -> str:
        return (
            f"SmootherResult({self.dataset!r}, method={self.method!r}, "
            f"steps={len(self.pose_mean) - 1}, landmarks={len(self.landmark_ids)}, "
            f"seconds={self.seconds:.3f})"
        )
