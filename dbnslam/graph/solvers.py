"""The incremental solvers behind the step loop of :func:`~.incremental.smooth_incremental`.

Each adapts one GTSAM smoother to the loop:

* :class:`ISAM2Solver`: ``gtsam.ISAM2``; keeps joints along the way; the final marginals come
  from ``gtsam.Marginals`` of the whole graph.
* :class:`FixedLagSolver`: ``gtsam.IncrementalFixedLagSmoother``; every landmark is re-stamped
  at every step, so only poses older than the window leave it (their estimate as they left is
  kept); the final marginals come from the smoother.
* :class:`~.batch_lag.BatchFixedLagSolver`: ``gtsam.BatchFixedLagSmoother``, the same window
  solved by Levenberg-Marquardt at every step; marginals from ``gtsam.Marginals`` of its graph.

A solver provides ``solver`` (the GTSAM object: ``update``, ``calculateEstimatePose2``),
``method``, ``keeps_joints``, ``lag`` (steps, or ``None``), ``filter_every`` (the steps whose
filtering estimate and marginal are read: every ``filter_every``-th and the last),
``error_every`` (record the graph error every that many steps, or ``None``),
``extra_updates`` (per step, with iSAM2's ``converge``; else ``None``), and the methods
``update``, ``pose_leaving``, ``error``, ``linearization_point``, ``marginals`` (where its
marginals come from, and the point GTSAM linearized them at: the conversion to global
coordinates is done there, :func:`~.frames.global_marginal`) and ``finish``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import gtsam
import numpy as np

from ..datasets import Dataset
from ..joint import JointGaussian
from .build import check_determined
from .factors import L, X
from .frames import global_marginal
from .marginal_tables import joint, marginal_tables, pose_vector
from .params import FixedLagParams, ISAM2Params

__all__ = ["FixedLagSolver", "ISAM2Solver", "Smoothed", "WindowSolver"]


@dataclass(frozen=True)
class Smoothed:
    """What a solver's :meth:`finish` reads out at the end of the run."""

    pose_mean: np.ndarray
    pose_cov: np.ndarray
    landmark_ids: np.ndarray
    landmark_mean: np.ndarray
    landmark_cov: np.ndarray
    final: JointGaussian
    error: float | None
    marginal_seconds: float
    objects: dict


class _OnISAM2:
    """What the step loop reads from a solver built on ``gtsam.ISAM2`` (``self.isam2``)."""

    def linearization_point(self):
        """The Values the solver linearizes at (held alive by the loop, see there)."""
        return self.isam2.getLinearizationPoint()

    def marginals(self):
        """``(source, linearized_at)``: iSAM2 itself, and its linearization point, where its
        marginals' tangent spaces are (a new variable's is its initial guess until it is
        relinearized, not the estimate)."""
        return self.isam2, self.isam2.getLinearizationPoint()


class ISAM2Solver(_OnISAM2):
    """``gtsam.ISAM2`` with :class:`~.params.ISAM2Params`."""

    method = "isam2"
    keeps_joints = True
    lag = None

    def __init__(self, params: ISAM2Params, qr: bool = False):
        self.solver = gtsam.ISAM2(params.gtsam(qr))
        self.isam2 = self.solver
        self.params = params
        self.filter_every = int(params.filter_every)
        self.error_every = 1 if params.converge else params.error_every
        self.extra_updates: list[int] | None = [] if params.converge else None
        self.last_error: float | None = None

    def update(self, k: int, graph, values, stamps: dict, seen: list[int]) -> None:
        self.solver.update(graph, values)
        self.last_error = None
        if self.extra_updates is not None:  # converge
            self.extra_updates.append(self._converge())

    def _converge(self) -> int:
        """Updates without new factors, relinearizing every variable whose update exceeds the
        threshold, until the graph error changes by less than the tolerance (or the cap)."""
        factors = self.solver.getFactorsUnsafe()
        forced = gtsam.ISAM2UpdateParams()
        forced.force_relinearize = True
        before = factors.error(self.solver.calculateEstimate())
        made = 0
        while made < self.params.updates_cap:
            self.solver.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), forced)
            made += 1
            after = factors.error(self.solver.calculateEstimate())
            change, before = abs(before - after), after
            if change < self.params.tolerance:
                break
        self.last_error = before
        return made

    def error(self) -> float:
        """The graph error of the current estimate (already known after converging)."""
        if self.last_error is None:
            self.last_error = self.solver.getFactorsUnsafe().error(self.solver.calculateEstimate())
        return self.last_error

    def pose_leaving(self, k: int) -> int | None:
        return None

    def finish(self, data: Dataset, full_graph, seen, pose_marginals: bool, left) -> Smoothed:
        estimate = self.solver.calculateEstimate()
        t0 = time.perf_counter()
        check_determined(full_graph, estimate)
        marginals = gtsam.Marginals(full_graph, estimate)
        poses, pose_cov, lm_mean, lm_cov = marginal_tables(
            data.num_poses, marginals, estimate, seen, pose_marginals
        )
        K = data.num_steps
        final = joint(marginals, K, poses[K], seen, estimate.atPoint2, estimate)
        objects = {"graph": full_graph, "values": estimate, "isam2": self.solver}
        objects["marginals"] = marginals
        return Smoothed(
            poses,
            pose_cov,
            np.array(seen, dtype=int),
            lm_mean,
            lm_cov,
            final,
            full_graph.error(estimate),
            time.perf_counter() - t0,
            objects,
        )


class WindowSolver:
    """What the fixed-lag solvers share (``self.solver`` a GTSAM fixed-lag smoother, ``self.lag``
    steps): every landmark re-stamped at every step, so the map stays and only poses leave the
    window; the pose leaving at each step; and the read-out at the end."""

    keeps_joints = False
    lag: float
    filter_every = 1
    error_every = None
    extra_updates = None

    def update(self, k: int, graph, values, stamps: dict, seen: list[int]) -> None:
        stamps.update({L(j): float(k) for j in seen})  # the map stays; only poses leave
        self.solver.update(graph, values, stamps)

    def pose_leaving(self, k: int) -> int | None:
        """The pose that leaves the window at step ``k`` (its estimate is read now)."""
        old = k - self.lag
        return int(old) if old >= 0 and float(old).is_integer() else None

    def _finish_window(self, data, seen, pose_marginals, left) -> Smoothed:
        """The poses (those that left the window as they left it), landmarks and final joint,
        the marginals from :meth:`marginals`."""
        estimate = self.solver.calculateEstimate()
        t0 = time.perf_counter()
        source, at = self.marginals()
        poses = left.copy()
        pose_cov = np.full((data.num_poses, 3, 3), np.nan)
        for k in range(data.num_poses):
            if estimate.exists(X(k)):
                poses[k] = pose_vector(estimate.atPose2(X(k)))
                if pose_marginals:
                    pose_cov[k] = global_marginal(source, [X(k)], at)
        kept = [j for j in seen if estimate.exists(L(j))]
        lm_mean = np.array([estimate.atPoint2(L(j)) for j in kept]).reshape(-1, 2)
        lm_cov = np.array([source.marginalCovariance(L(j)) for j in kept]).reshape(-1, 2, 2)
        K = data.num_steps
        final = joint(source, K, poses[K], kept, estimate.atPoint2, at)
        objects = {"graph": self.solver.getFactors(), "values": estimate, "smoother": self.solver}
        return Smoothed(
            poses,
            pose_cov,
            np.array(kept, dtype=int),
            lm_mean,
            lm_cov,
            final,
            None,
            time.perf_counter() - t0,
            objects,
        )


class FixedLagSolver(_OnISAM2, WindowSolver):
    """``gtsam.IncrementalFixedLagSmoother`` with :class:`~.params.FixedLagParams`."""

    method = "fixed-lag"

    def __init__(self, params: FixedLagParams, qr: bool = False):
        self.lag = float(params.lag)
        self.solver = gtsam.IncrementalFixedLagSmoother(self.lag, params.gtsam(qr))
        self.isam2 = self.solver.getISAM2()

    def finish(self, data: Dataset, full_graph, seen, pose_marginals: bool, left) -> Smoothed:
        return self._finish_window(data, seen, pose_marginals, left)
