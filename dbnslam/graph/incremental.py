"""Incremental smoothing: one GTSAM update per step, over a small solver adapter.

The step loop (:func:`smooth_incremental`) is the same for every incremental solver and sensor,
in named steps: add the step's factors and its new variables (:meth:`_StepLoop.add_step`:
the pose from the current estimate, the landmarks as the sensor's strategy lets them join,
:mod:`.arrivals`), update (:meth:`_StepLoop.update`), read the filtering estimate and marginal
of ``x_k`` (:meth:`_StepLoop.read_filter`) and the joint where one is kept, then the smoothed
estimates and marginals at the end (:meth:`_StepLoop.result`).  What differs between GTSAM's
smoothers is in the adapters of :mod:`.solvers`.
"""

from __future__ import annotations

import time

import gtsam
import numpy as np

from ..datasets import Dataset
from ..joint import JointGaussian
from ..numerics import mahalanobis2, wrapped_difference
from ..progress import progress_bar
from ..spatial import compound
from .arrivals import arrivals_for
from .build import initial_values, step_factors
from .factors import L, X
from .frames import global_marginal
from .marginal_tables import joint, pose_vector
from .result import SmootherResult
from .solvers import FixedLagSolver, ISAM2Solver, WindowSolver

__all__ = ["FixedLagSolver", "ISAM2Solver", "WindowSolver", "smooth_incremental"]


def smooth_incremental(
    data: Dataset,
    solver,
    landmarks: np.ndarray,
    initial,
    keep: set[int],
    pose_marginals: bool,
    progress: bool | None,
) -> SmootherResult:
    """One ``solver`` update per step; the filtering estimate and marginal of ``x_k`` after
    each (at the steps ``solver.filter_every`` covers), the joints at the steps in ``keep``
    (solvers that keep them), then the smoothed estimates and marginals at the end."""
    loop = _StepLoop(data, solver, landmarks, initial)
    bar = progress_bar(data.num_poses, f"{solver.method} {data.name}", progress)
    try:
        for k in range(data.num_steps + 1):
            graph, values, stamps = loop.add_step(k)
            loop.update(k, graph, values, stamps)
            loop.read_filter(k)
            if solver.keeps_joints and k in keep:
                loop.keep_joint(k)
            bar.update()
    finally:
        bar.close()
    return loop.result(pose_marginals)


class _StepLoop:
    """The state of one incremental run: the graph so far, the per-step tables, the newest
    pose's estimate (the next pose starts from it) and the landmarks' strategy."""

    def __init__(self, data: Dataset, solver, landmarks: np.ndarray, initial):
        self.data, self.solver, self.landmarks = data, solver, landmarks
        given = initial is not None
        self.poses0, start = initial_values(data, landmarks, initial) if given else (None, None)
        self.arrivals = arrivals_for(data, landmarks, start, solver.lag)
        # Keep a Python wrapper of iSAM2's linearization point alive: pybind11 then hands that
        # same object to every CustomFactor callback instead of copying the whole Values per
        # call (which made each relinearization O(number of variables)).
        self._anchor = solver.linearization_point()
        K = data.num_steps
        self.full_graph = gtsam.NonlinearFactorGraph()
        self.filt_mean, self.filt_cov = np.empty((K + 1, 3)), np.empty((K + 1, 3, 3))
        self.step_seconds, self.filter_seconds = np.zeros(K + 1), np.zeros(K + 1)
        self.estimate_seconds = np.zeros(K + 1)
        self.left = np.full((K + 1, 3), np.nan)  # the poses as they left a window
        self.step_error = np.full(K + 1, np.nan)
        self.linearized = np.full((K + 1, 3), np.nan)  # where GTSAM linearized x_k at step k
        self.pose_k = None  # the newest pose's estimate
        self.joints: dict[int, JointGaussian] = {}

    def _guess(self, k: int) -> np.ndarray:
        """Where pose ``k`` starts: the caller's start, else the current estimate of the
        previous pose (+) odometry, not whole-run dead reckoning, which drifts."""
        if self.poses0 is not None:
            return self.poses0[k]
        return self.data.prior_mean if k == 0 else compound(self.pose_k, self.data.odometry[k - 1])

    def add_step(self, k: int) -> tuple:
        """``(graph, values, stamps)`` of step ``k``'s new factors and variables (also added to
        the whole graph): the motion (or prior) factor, the sightings the strategy lets in,
        pose ``k``, and the landmarks that join now with the factors held back for them."""
        graph, values, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
        factors = step_factors(self.data, k, self.landmarks)
        self._add(graph, factors[:1] + self.arrivals.factors(k, factors[1:]))
        guess = self._guess(k)
        values.insert(X(k), gtsam.Pose2(*guess))
        stamps[X(k)] = float(k)
        for j, m, held in self.arrivals.arriving(k, guess, self.filt_mean, self.filt_cov):
            values.insert(L(j), m)
            self._add(graph, held)
        return graph, values, stamps

    def _add(self, graph, factors) -> None:
        for f in factors:
            graph.add(f)
            self.full_graph.add(f)

    def update(self, k: int, graph, values, stamps: dict) -> None:
        """The solver's update with step ``k``'s factors, timed; the pose leaving a window
        read as it leaves, the graph error where recorded, the newest pose's estimate."""
        solver, every = self.solver, self.solver.error_every
        t_step = time.perf_counter()
        solver.update(k, graph, values, stamps, self.arrivals.seen)
        if (old := solver.pose_leaving(k)) is not None:
            self.left[old] = pose_vector(solver.solver.calculateEstimatePose2(X(old)))
        self._t_filter = time.perf_counter()
        self.step_seconds[k] = self._t_filter - t_step
        if every is not None and (k % every == 0 or k == self.data.num_steps):
            self.step_error[k] = solver.error()
        t_estimate = time.perf_counter()
        self.pose_k = pose_vector(solver.solver.calculateEstimatePose2(X(k)))
        self.estimate_seconds[k] = time.perf_counter() - t_estimate

    def _covered(self, k: int) -> bool:
        """Whether step ``k``'s filtering estimate is kept (``filter_every``)."""
        return k % self.solver.filter_every == 0 or k == self.data.num_steps

    def read_filter(self, k: int) -> None:
        """The filtering estimate of ``x_k`` and its marginal, converted to global coordinates
        at the point GTSAM linearized ``x_k`` (at the steps covered; every step where the
        strategy reads them, the others blanked at the end)."""
        if self._covered(k) or self.arrivals.reads_filter:
            self.filt_mean[k] = self.pose_k
            source, at = self.solver.marginals()
            self.filt_cov[k] = global_marginal(source, [X(k)], at)
            self.linearized[k] = pose_vector(at.atPose2(X(k)))
        else:
            self.filt_mean[k], self.filt_cov[k] = np.nan, np.nan
        self.filter_seconds[k] = time.perf_counter() - self._t_filter

    def keep_joint(self, k: int) -> None:
        """The joint over ``x_k`` and the landmarks so far, at the linearization point."""
        point_of = self.solver.solver.calculateEstimatePoint2
        source, at = self.solver.marginals()
        self.joints[k] = joint(source, k, self.pose_k, list(self.arrivals.seen), point_of, at)

    def result(self, pose_marginals: bool) -> SmootherResult:
        """The run's :class:`SmootherResult`: the solver's read-out at the end beside the
        per-step tables (the steps ``filter_every`` skips blanked)."""
        solver, K = self.solver, self.data.num_steps
        if solver.filter_every > 1:  # also where range-only placement read them
            skipped = ~np.array([self._covered(k) for k in range(K + 1)])
            self.filt_mean[skipped], self.filt_cov[skipped] = np.nan, np.nan
            self.linearized[skipped] = np.nan
        # how far each step's single update moved the newest pose from where it was linearized
        moved = wrapped_difference(self.filt_mean, self.linearized)
        update = np.sqrt(mahalanobis2(moved, self.filt_cov))
        seen = self.arrivals.seen
        out = solver.finish(self.data, self.full_graph, seen, pose_marginals, self.left)
        if not solver.keeps_joints or K not in self.joints:
            self.joints[K] = out.final
        return SmootherResult(
            dataset=self.data.name,
            method=solver.method,
            pose_ids=self.data.pose_ids.copy(),
            pose_mean=out.pose_mean,
            pose_cov=out.pose_cov,
            landmark_ids=out.landmark_ids,
            landmark_mean=out.landmark_mean,
            landmark_cov=out.landmark_cov,
            final=out.final,
            filter_mean=self.filt_mean,
            filter_cov=self.filt_cov,
            joints=self.joints,
            error=out.error,
            marginal_seconds=out.marginal_seconds,
            step_seconds=self.step_seconds,
            filter_seconds=self.filter_seconds,
            estimate_seconds=self.estimate_seconds,
            step_error=None if solver.error_every is None else self.step_error,
            step_update=update,
            extra_updates=None if solver.extra_updates is None else np.array(solver.extra_updates),
            gtsam=out.objects,
        )
