"""The batch fixed-lag smoother (``method="batch-fixed-lag"``): ``gtsam.BatchFixedLagSmoother``
behind the step loop of :func:`~.incremental.smooth_incremental` (:mod:`.solvers`).

Like the incremental one (:class:`~.incremental.FixedLagSolver`) it re-stamps every landmark at
every step, so the map is never marginalized away and only poses older than ``lag`` steps leave
the window (their estimate as they left is kept).  At every step the window's graph is solved by
Levenberg-Marquardt; the 4.3 wheel gives the batch smoother no ``marginalCovariance``, so the
marginals come from ``gtsam.Marginals(smoother.getFactors(), smoother.calculateEstimate())``,
which holds the marginal factors of the poses that left.
"""

from __future__ import annotations

import gtsam

from ..datasets import Dataset
from .params import BatchFixedLagParams
from .solvers import WindowSolver

__all__ = ["BatchFixedLagSolver"]


class BatchFixedLagSolver(WindowSolver):
    """``gtsam.BatchFixedLagSmoother`` with :class:`~.params.BatchFixedLagParams`."""

    method = "batch-fixed-lag"

    def __init__(self, params: BatchFixedLagParams, qr: bool = False):  # LM: no iSAM2 to set
        self.lag = float(params.lag)
        self.solver = gtsam.BatchFixedLagSmoother(self.lag, params.gtsam())
        self._marginals: tuple | None = None

    def linearization_point(self):
        return self.solver.getLinearizationPoint()

    def update(self, k: int, graph, values, stamps: dict, seen: list[int]) -> None:
        super().update(k, graph, values, stamps, seen)
        self._marginals = None

    def marginals(self) -> tuple[gtsam.Marginals, gtsam.Values]:
        """``(gtsam.Marginals of the window's graph now, the estimate it is linearized at)``
        (built once per update)."""
        if self._marginals is None:
            graph = gtsam.NonlinearFactorGraph()
            for i in range(self.solver.getFactors().size()):
                factor = self.solver.getFactors().at(i)
                if factor is not None:  # the slots of marginalized factors are empty
                    graph.add(factor)
            at = self.solver.calculateEstimate()
            self._marginals = (gtsam.Marginals(graph, at), at)
        return self._marginals

    def finish(self, data: Dataset, full_graph, seen, pose_marginals: bool, left):
        return self._finish_window(data, seen, pose_marginals, left)
