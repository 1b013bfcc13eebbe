"""Incremental smoothing: one GTSAM update per step, over a small solver adapter.

The step loop (:func:`smooth_incremental`) is the same for every incremental solver: add the
step's factors and its new variables (initialized from the current estimate), update, read the
filtering estimate and marginal of ``x_k``.  What differs is in the adapters:

* :class:`ISAM2Solver`: ``gtsam.ISAM2``; keeps joints along the way; the final marginals come
  from ``gtsam.Marginals`` of the whole graph.
* :class:`FixedLagSolver`: ``gtsam.IncrementalFixedLagSmoother``; every landmark is re-stamped
  at every step, so only poses older than the window leave it (their estimate as they left is
  kept); the final marginals come from the smoother.
* :class:`~.batch_lag.BatchFixedLagSolver`: ``gtsam.BatchFixedLagSmoother``, the same window
  solved by Levenberg-Marquardt at every step; marginals from ``gtsam.Marginals`` of its graph.

A solver provides ``solver`` (the GTSAM object: ``update``, ``calculateEstimatePose2``),
``method``, ``keeps_joints``, ``update``, ``pose_leaving``, ``linearization_point``,
``marginals`` (where its marginals come from, and the point GTSAM linearized them at: the
conversion to global coordinates is done there, :func:`~.frames.global_marginal`) and
``finish``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import gtsam
import numpy as np

from .. import models
from ..datasets import UNKNOWN, Dataset
from ..joint import JointGaussian
from ..numerics import mahalanobis2, wrapped_difference
from ..progress import progress_bar
from ..spatial import compound
from ..trilateration import trilaterate
from .build import check_determined, initial_values, step_factors
from .factors import L, X
from .frames import global_marginal
from .marginal_tables import joint, marginal_tables, pose_vector
from .params import FixedLagParams, ISAM2Params
from .result import SmootherResult

__all__ = ["FixedLagSolver", "ISAM2Solver", "WindowSolver", "smooth_incremental"]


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

    def __init__(self, params: ISAM2Params, constrained: bool = False):
        self.solver = gtsam.ISAM2(params.gtsam(constrained))
        self.isam2 = self.solver
        self.params = params
        self.extra_updates: list[int] = []  # per step, with converge
        self.last_error: float | None = None

    def update(self, k: int, graph, values, stamps: dict, seen: list[int]) -> None:
        self.solver.update(graph, values)
        self.last_error = None
        if self.params.converge:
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

    def __init__(self, params: FixedLagParams, constrained: bool = False):
        self.lag = float(params.lag)
        self.solver = gtsam.IncrementalFixedLagSmoother(self.lag, params.gtsam(constrained))
        self.isam2 = self.solver.getISAM2()

    def finish(self, data: Dataset, full_graph, seen, pose_marginals: bool, left) -> Smoothed:
        return self._finish_window(data, seen, pose_marginals, left)


class _HeldRanges:
    """Range-only data: the range factors of a beacon are held back until its ranges place it
    (:mod:`dbnslam.trilateration`, from the filtering estimates of the poses they were taken
    at), then added with the beacon's variable in one update; one range alone would leave the
    beacon's variable undetermined.  With a fixed lag only the ranges from poses still in the
    window are held (older poses have been marginalized out of the smoother)."""

    def __init__(self, data: Dataset, landmarks: np.ndarray, lag: float | None = None):
        self.data, self.landmarks, self.lag = data, landmarks, lag
        self.held: dict[int, list] = {}  # landmark -> [(step, row, factor)]

    def hold(self, k: int, sightings: list, in_map: set) -> list:
        """The step's range factors of placed beacons; the others are held."""
        rows = [
            i
            for i in range(*self.data.measurement_slice(k).indices(len(self.landmarks)))
            if self.landmarks[i] != UNKNOWN
        ]
        out = []
        for i, f in zip(rows, sightings, strict=True):
            j = int(self.landmarks[i])
            if j in in_map:
                out.append(f)
            else:
                self.held.setdefault(j, []).append((k, i, f))
        return out

    def place(self, k: int, guess, filt_mean, filt_cov):
        """``(landmark, position, held factors)`` of each beacon that its held ranges now
        place, with pose ``k`` at ``guess`` (its filtering estimate is not known yet)."""
        placed = []
        for j in [j for j, h in self.held.items() if h[-1][0] == k]:
            if self.lag is not None:  # the oldest pose of the window is k - lag + 1 or later
                self.held[j] = [h for h in self.held[j] if h[0] > k - self.lag]
            held = self.held[j]
            steps = np.array([s for s, _, _ in held])
            rows = np.array([i for _, i, _ in held])
            positions = np.where((steps == k)[:, None], np.asarray(guess)[:2], filt_mean[steps, :2])
            prev = np.maximum(steps - 1, 0)
            covs = np.where(
                (steps == k)[:, None, None], filt_cov[prev, :2, :2], filt_cov[steps, :2, :2]
            )
            fit = trilaterate(
                positions,
                self.data.measurement_value[rows, 0],
                self.data.measurement_cov[rows, 0, 0],
                covs if k else None,
            )
            if fit is not None:
                placed.append((j, fit.mean, [f for _, _, f in held]))
                del self.held[j]
        return placed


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
    each, the joints at the steps in ``keep`` (solvers that keep them), then the smoothed
    estimates and marginals at the end."""
    given = initial is not None
    poses0, lms0 = initial_values(data, landmarks, initial) if given else (None, None)
    sensor = models.sensor_model(data.sensor)
    K = data.num_steps
    lag = getattr(solver, "lag", None)
    delayed = _HeldRanges(data, landmarks, lag) if data.sensor == "range" else None
    # Keep a Python wrapper of iSAM2's linearization point alive: pybind11 then hands that
    # same object to every CustomFactor callback instead of copying the whole Values per call
    # (which made each relinearization O(number of variables)).
    anchor = solver.linearization_point()  # noqa: F841 - held for its side effect
    full_graph = gtsam.NonlinearFactorGraph()
    filt_mean, filt_cov = np.empty((K + 1, 3)), np.empty((K + 1, 3, 3))
    step_seconds, filter_seconds = np.zeros(K + 1), np.zeros(K + 1)
    estimate_seconds = np.zeros(K + 1)
    left = np.full((K + 1, 3), np.nan)
    step_error = np.full(K + 1, np.nan)
    linearized = np.full((K + 1, 3), np.nan)  # where GTSAM linearized x_k at step k
    params = getattr(solver, "params", None)
    every = None if params is None else (1 if params.converge else params.error_every)
    filter_every = int(getattr(params, "filter_every", 1))
    pose_k = None  # the newest pose's estimate: the next pose starts from it
    joints: dict[int, JointGaussian] = {}
    seen: list[int] = []  # landmarks in order of first sighting
    in_map: set[int] = set()
    bar = progress_bar(data.num_poses, f"{solver.method} {data.name}", progress)
    try:
        for k in range(K + 1):
            new_graph, new_values, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
            factors = step_factors(data, k, landmarks)
            if delayed is not None:  # range-only: a beacon's ranges wait until it is placed
                factors = factors[:1] + delayed.hold(k, factors[1:], in_map)
            for f in factors:
                new_graph.add(f)
                full_graph.add(f)
            # new variables start from the current estimate (previous pose (+) odometry, and
            # the landmark from that pose), not from whole-run dead reckoning, which drifts
            if given:
                guess = poses0[k]
            else:
                guess = data.prior_mean if k == 0 else compound(pose_k, data.odometry[k - 1])
            new_values.insert(X(k), gtsam.Pose2(*guess))
            stamps[X(k)] = float(k)
            if delayed is not None:
                for j, m, held in delayed.place(k, guess, filt_mean, filt_cov):
                    seen.append(j)
                    in_map.add(j)
                    new_values.insert(L(j), np.asarray(lms0[j] if given else m, dtype=float))
                    for f in held:
                        new_graph.add(f)
                        full_graph.add(f)
            rows = data.measurement_slice(k)
            for i in range(rows.start, rows.stop):
                j = int(landmarks[i])
                if j == UNKNOWN or j in in_map or delayed is not None:
                    continue
                seen.append(j)
                in_map.add(j)
                m = lms0[j] if given else sensor.inverse(guess, data.measurement_value[i])
                new_values.insert(L(j), np.asarray(m, dtype=float))
            t_step = time.perf_counter()
            solver.update(k, new_graph, new_values, stamps, seen)
            if (old := solver.pose_leaving(k)) is not None:
                left[old] = pose_vector(solver.solver.calculateEstimatePose2(X(old)))
            t_filter = time.perf_counter()
            step_seconds[k] = t_filter - t_step
            if every is not None and (k % every == 0 or k == K):
                step_error[k] = solver.error()
            t_estimate = time.perf_counter()
            pose_k = pose_vector(solver.solver.calculateEstimatePose2(X(k)))
            estimate_seconds[k] = time.perf_counter() - t_estimate
            # ISAM2Params.filter_every: the steps covered (range-only placement reads them all)
            if k % filter_every == 0 or k == K or delayed is not None:
                filt_mean[k] = pose_k
                source, at = solver.marginals()
                filt_cov[k] = global_marginal(source, [X(k)], at)
                linearized[k] = pose_vector(at.atPose2(X(k)))
            else:
                filt_mean[k], filt_cov[k] = np.nan, np.nan
            filter_seconds[k] = time.perf_counter() - t_filter
            if solver.keeps_joints and k in keep:
                point_of = solver.solver.calculateEstimatePoint2
                source, at = solver.marginals()
                joints[k] = joint(source, k, pose_k, list(seen), point_of, at)
            bar.update()
    finally:
        bar.close()
    if filter_every > 1:  # the steps not covered, also where range-only placement read them
        skipped = (np.arange(K + 1) % filter_every != 0) & (np.arange(K + 1) != K)
        filt_mean[skipped], filt_cov[skipped] = np.nan, np.nan
        linearized[skipped] = np.nan
    # how far each step's single update moved the newest pose from where it was linearized
    update = np.sqrt(mahalanobis2(wrapped_difference(filt_mean, linearized), filt_cov))
    out = solver.finish(data, full_graph, seen, pose_marginals, left)
    if not solver.keeps_joints or K not in joints:
        joints[K] = out.final
    return SmootherResult(
        dataset=data.name,
        method=solver.method,
        pose_ids=data.pose_ids.copy(),
        pose_mean=out.pose_mean,
        pose_cov=out.pose_cov,
        landmark_ids=out.landmark_ids,
        landmark_mean=out.landmark_mean,
        landmark_cov=out.landmark_cov,
        final=out.final,
        filter_mean=filt_mean,
        filter_cov=filt_cov,
        joints=joints,
        error=out.error,
        marginal_seconds=out.marginal_seconds,
        step_seconds=step_seconds,
        filter_seconds=filter_seconds,
        estimate_seconds=estimate_seconds,
        step_error=None if every is None else step_error,
        step_update=update,
        extra_updates=None
        if not getattr(params, "converge", False)
        else np.array(solver.extra_updates),
        gtsam=out.objects,
    )
