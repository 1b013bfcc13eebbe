"""The batch fixed-lag smoother (``method="batch-fixed-lag"``): ``gtsam.BatchFixedLagSmoother``
behind the step loop of :func:`~.incremental.smooth_incremental`.

Like the incremental one (:class:`~.incremental.FixedLagSolver`) it re-stamps every landmark at
every step, so the map is never marginalized away and only poses older than ``lag`` steps leave
the window (their estimate as they left is kept).  At every step the window's graph is solved by
Levenberg-Marquardt; the 4.3 wheel gives the batch smoother no ``marginalCovariance``, so the
marginals come from ``gtsam.Marginals(smoother.getFactors(), smoother.calculateEstimate())``,
which holds the marginal factors of the poses that left.
"""

from __future__ import annotations

import time

import gtsam
import numpy as np

from ..datasets import Dataset
from .factors import L, X
from .frames import tangent_to_global
from .incremental import Smoothed
from .marginal_tables import joint, pose_vector
from .params import BatchFixedLagParams

__all__ = ["BatchFixedLagSolver"]


class BatchFixedLagSolver:
    """``gtsam.BatchFixedLagSmoother`` with :class:`~.params.BatchFixedLagParams`."""

    method = "batch-fixed-lag"
    keeps_joints = False

    def __init__(self, params: BatchFixedLagParams):
        self.lag = float(params.lag)
        self.solver = gtsam.BatchFixedLagSmoother(self.lag, params.gtsam())
        self._marginals: gtsam.Marginals | None = None

    def linearization_point(self):
        return self.solver.getLinearizationPoint()

    def update(self, k: int, graph, values, stamps: dict, seen: list[int]) -> None:
        stamps.update({L(j): float(k) for j in seen})  # the map stays; only poses leave
        self.solver.update(graph, values, stamps)
        self._marginals = None

    def _current(self) -> gtsam.Marginals:
        if self._marginals is None:
            graph = gtsam.NonlinearFactorGraph()
            for i in range(self.solver.getFactors().size()):
                factor = self.solver.getFactors().at(i)
                if factor is not None:  # the slots of marginalized factors are empty
                    graph.add(factor)
            self._marginals = gtsam.Marginals(graph, self.solver.calculateEstimate())
        return self._marginals

    def marginal(self, key) -> np.ndarray:
        """The tangent-space marginal covariance of ``key`` on the window's graph now."""
        return self._current().marginalCovariance(key)

    def pose_leaving(self, k: int) -> int | None:
        """The pose that leaves the window at step ``k`` (its estimate is read now)."""
        old = k - self.lag
        return int(old) if old >= 0 and float(old).is_integer() else None

    def finish(self, data: Dataset, full_graph, seen, pose_marginals: bool, left):
        estimate = self.solver.calculateEstimate()
        t0 = time.perf_counter()
        marginals = self._current()
        poses = left.copy()
        pose_cov = np.full((data.num_poses, 3, 3), np.nan)
        for k in range(data.num_poses):
            if estimate.exists(X(k)):
                poses[k] = pose_vector(estimate.atPose2(X(k)))
                if pose_marginals:
                    cov = marginals.marginalCovariance(X(k))
                    pose_cov[k] = tangent_to_global(cov, [poses[k, 2]])
        kept = [j for j in seen if estimate.exists(L(j))]
        lm_mean = np.array([estimate.atPoint2(L(j)) for j in kept]).reshape(-1, 2)
        lm_cov = np.array([marginals.marginalCovariance(L(j)) for j in kept]).reshape(-1, 2, 2)
        K = data.num_steps
        final = joint(marginals, K, poses[K], kept, estimate.atPoint2)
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
