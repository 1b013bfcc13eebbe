"""Smoothing the DBN with GTSAM's own solvers: batch Levenberg-Marquardt, iSAM2, fixed lag."""

from __future__ import annotations

import time
from collections.abc import Iterable

import gtsam
import numpy as np

from .. import checks, models
from ..datasets import UNKNOWN, Dataset
from ..errors import GraphError
from ..gaussian import JointGaussian, select_steps
from ..progress import progress_bar
from ..spatial import compound
from .build import (
    build,
    check_determined,
    explain_indeterminant,
    initial_values,
    measurement_landmarks,
    step_factors,
)
from .factors import L, X
from .frames import tangent_to_global
from .levenberg import LMResult, levenberg_marquardt
from .result import SmootherResult
from .sightings import RelativePositionSightings

__all__ = ["METHODS", "smooth"]

METHODS = ("batch", "isam2", "fixed-lag")


def _pose(p: gtsam.Pose2) -> np.ndarray:
    return np.array([p.x(), p.y(), p.theta()])


def _joint(source, step: int, pose: np.ndarray, ids: list[int], point_of) -> JointGaussian:
    """Joint over ``X(step)`` and ``L(ids)`` from ``source`` (Marginals or iSAM2), in global
    coordinates; landmark means from ``point_of(key)``."""
    keys = gtsam.KeyVector([X(step)] + [L(j) for j in ids])
    cov_t = source.jointMarginalCovariance(keys).fullMatrix()
    cov = tangent_to_global(cov_t, [pose[2]] + [None] * len(ids))
    mean = np.concatenate([pose] + [np.asarray(point_of(L(j)), dtype=float) for j in ids])
    return JointGaussian(step, mean, cov, np.array(ids, dtype=int))


def _joint_steps(K: int, joint_every, joint_steps) -> set[int]:
    return select_steps(K, joint_every, joint_steps, GraphError)


def smooth(
    data: Dataset,
    method: str = "batch",
    *,
    steps: int | None = None,
    initial=None,
    association=None,
    joint_every: int | None = None,
    joint_steps: Iterable[int] | None = None,
    pose_marginals: bool = True,
    max_iterations: int = 100,
    relinearize_threshold: float = 0.1,
    relinearize_skip: int = 10,
    lag: float = 50.0,
    progress: bool | None = None,
) -> SmootherResult:
    """Smooth the DBN of ``data`` with GTSAM.

    Parameters
    ----------
    method
        ``"batch"`` (Levenberg-Marquardt on the whole graph, then ``gtsam.Marginals``),
        ``"isam2"`` (one update per step; records the filtering marginal of ``x_k`` after every
        step) or ``"fixed-lag"`` (``gtsam.IncrementalFixedLagSmoother`` with a window of ``lag``
        steps; every landmark is re-stamped at every step, so the map is never marginalized
        away and only poses older than the window leave it).
    steps, initial, association
        As in :func:`dbnslam.graph.build`.
    joint_every, joint_steps
        ``isam2``: also keep the joint over ``x_k`` and the landmarks seen so far every
        ``joint_every`` steps and at ``joint_steps`` (the final joint is always kept).
    pose_marginals
        Recover the smoothed marginal of every pose (``False`` leaves them NaN, faster).
    max_iterations
        Levenberg-Marquardt iterations at most (batch).
    relinearize_threshold, relinearize_skip
        iSAM2 relinearization settings (``ISAM2Params``), also used by fixed-lag.
    progress
        Progress bar on stderr (incremental methods); default: only on a terminal.

    Raises
    ------
    GraphError
        naming the variable when the problem is under-determined.
    """
    checks.dataset(data, "graph.smooth")
    if method not in METHODS:
        raise GraphError(f"unknown method {method!r}; choose from {METHODS}")
    if steps is not None:
        landmarks = measurement_landmarks(data, association)
        association = landmarks[: data.measurement_slice(steps).stop]
        data = data.prefix(steps)
    started = time.perf_counter()
    try:
        if method == "batch":
            out = _batch(data, initial, association, pose_marginals, max_iterations)
        else:
            solver = _make_solver(method, relinearize_threshold, relinearize_skip, lag)
            keep = _joint_steps(data.num_steps, joint_every, joint_steps)
            out = _incremental(
                data, method, solver, initial, association, keep, pose_marginals, progress
            )
    except RuntimeError as exc:
        if "ndetermina" in str(exc):  # GTSAM's IndeterminantLinearSystemException
            raise explain_indeterminant(exc) from None
        raise
    return SmootherResult(
        dataset=data.name,
        method=method,
        pose_ids=data.pose_ids.copy(),
        seconds=time.perf_counter() - started,
        **out,
    )


def _marginal_tables(data, source, estimate, lm_ids, pose_marginals):
    K = data.num_steps
    poses = np.array([_pose(estimate.atPose2(X(k))) for k in range(K + 1)])
    pose_cov = np.full((K + 1, 3, 3), np.nan)
    if pose_marginals:
        for k in range(K + 1):
            pose_cov[k] = tangent_to_global(source.marginalCovariance(X(k)), [poses[k, 2]])
    lm_mean = np.array([estimate.atPoint2(L(j)) for j in lm_ids]).reshape(-1, 2)
    lm_cov = np.array([source.marginalCovariance(L(j)) for j in lm_ids]).reshape(-1, 2, 2)
    return poses, pose_cov, lm_mean, lm_cov


def _landmark_order(data: Dataset, landmarks: np.ndarray) -> list[int]:
    """Landmark ids in order of first sighting (the EKF's state order)."""
    seen: dict[int, None] = {}
    for j in landmarks.tolist():
        if j != UNKNOWN:
            seen.setdefault(j)
    return list(seen)


def _levenberg_marquardt(data, landmarks, graph, values, max_iterations: int) -> LMResult:
    """GTSAM's Levenberg-Marquardt with its default parameters, driven from Python so that
    every ``Values`` the factors see is Python-held (:mod:`.levenberg`).  With the
    relative-position sensor the sightings are evaluated all at once
    (:class:`~.sightings.RelativePositionSightings`) instead of one Python callback per factor;
    the elimination ordering is COLAMD of the whole graph either way, as GTSAM's optimizer's."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    used = landmarks != UNKNOWN
    R = data.measurement_cov[used]
    if data.sensor != "relative-position" or not np.all(np.linalg.eigvalsh(R)[:, 0] > 0):
        return levenberg_marquardt(graph, values, params)
    native = gtsam.NonlinearFactorGraph()
    for i in range(graph.size()):
        factor = graph.at(i)
        if not isinstance(factor, gtsam.CustomFactor):
            native.add(factor)
    sightings = RelativePositionSightings(
        data.measurement_step[used], landmarks[used], data.measurement_value[used], R
    )
    ordering = gtsam.Ordering.ColamdNonlinearFactorGraph(graph)
    return levenberg_marquardt(native, values, params, batched=sightings, ordering=ordering)


def _batch(data, initial, association, pose_marginals, max_iterations) -> dict:
    graph, values = build(data, initial=initial, association=association)
    landmarks = measurement_landmarks(data, association)
    lm = _levenberg_marquardt(data, landmarks, graph, values, max_iterations)
    estimate = lm.values
    t0 = time.perf_counter()
    marginals = gtsam.Marginals(graph, estimate)
    ids = _landmark_order(data, landmarks)
    poses, pose_cov, lm_mean, lm_cov = _marginal_tables(
        data, marginals, estimate, ids, pose_marginals
    )
    K = data.num_steps
    final = _joint(marginals, K, poses[K], ids, estimate.atPoint2)
    return dict(
        pose_mean=poses,
        pose_cov=pose_cov,
        landmark_ids=np.array(ids, dtype=int),
        landmark_mean=lm_mean,
        landmark_cov=lm_cov,
        final=final,
        joints={K: final},
        iterations=lm.iterations,
        error=lm.error,
        marginal_seconds=time.perf_counter() - t0,
        gtsam={"graph": graph, "values": estimate, "initial": values, "marginals": marginals},
    )


def _make_solver(method: str, threshold: float, skip: int, lag: float):
    """``gtsam.ISAM2``, or ``gtsam.IncrementalFixedLagSmoother`` over ``lag`` steps, with these
    relinearization settings."""
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(threshold)
    params.relinearizeSkip = skip
    if method == "isam2":
        return gtsam.ISAM2(params)
    return gtsam.IncrementalFixedLagSmoother(lag, params)


def _incremental(
    data, method, solver, initial, association, keep, pose_marginals, progress
) -> dict:
    """One solver update per step; the filtering marginal of x_k after each (and the joints
    at the steps in ``keep``), then the smoothed marginals at the end."""
    landmarks = measurement_landmarks(data, association)
    given = initial is not None
    poses0, lms0 = initial_values(data, landmarks, initial) if given else (None, None)
    sensor = models.sensor_model(data.sensor)
    K = data.num_steps
    isam = solver if method == "isam2" else solver.getISAM2()
    lag = None if method == "isam2" else solver.smootherLag()
    # Keep a Python wrapper of iSAM2's linearization point alive: pybind11 then hands that
    # same object to every CustomFactor callback instead of copying the whole Values per call
    # (which made each relinearization O(number of variables)).
    anchor = isam.getLinearizationPoint()  # noqa: F841 - held for its side effect
    full_graph = gtsam.NonlinearFactorGraph()
    filt_mean, filt_cov = np.empty((K + 1, 3)), np.empty((K + 1, 3, 3))
    step_seconds = np.zeros(K + 1)
    left_mean = np.full((K + 1, 3), np.nan)
    joints: dict[int, JointGaussian] = {}
    seen: list[int] = []  # landmarks in order of first sighting
    in_map: set[int] = set()
    bar = progress_bar(data.num_poses, f"{method} {data.name}", progress)
    try:
        for k in range(K + 1):
            new_graph, new_values, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
            for f in step_factors(data, k, landmarks):
                new_graph.add(f)
                full_graph.add(f)
            # new variables start from the current estimate (previous pose (+) odometry, and
            # the landmark from that pose), not from whole-run dead reckoning, which drifts
            if given:
                guess = poses0[k]
            else:
                guess = (
                    data.prior_mean if k == 0 else compound(filt_mean[k - 1], data.odometry[k - 1])
                )
            new_values.insert(X(k), gtsam.Pose2(*guess))
            stamps[X(k)] = float(k)
            rows = data.measurement_slice(k)
            for i in range(rows.start, rows.stop):
                j = int(landmarks[i])
                if j == UNKNOWN or j in in_map:
                    continue
                seen.append(j)
                in_map.add(j)
                m = lms0[j] if given else sensor.inverse(guess, data.measurement_value[i])
                new_values.insert(L(j), np.asarray(m, dtype=float))
            t_step = time.perf_counter()
            if method == "isam2":
                solver.update(new_graph, new_values)
            else:
                # re-stamp every landmark: the map stays, only poses leave the window
                stamps.update({L(j): float(k) for j in seen})
                solver.update(new_graph, new_values, stamps)
                if k - lag >= 0 and float(k - lag).is_integer():
                    old = int(k - lag)
                    left_mean[old] = _pose(solver.calculateEstimatePose2(X(old)))
            step_seconds[k] = time.perf_counter() - t_step
            pose_k = _pose(solver.calculateEstimatePose2(X(k)))
            filt_mean[k] = pose_k
            filt_cov[k] = tangent_to_global(solver.marginalCovariance(X(k)), [pose_k[2]])
            if method == "isam2" and k in keep:
                joints[k] = _joint(solver, k, pose_k, list(seen), solver.calculateEstimatePoint2)
            bar.update()
    finally:
        bar.close()
    estimate = solver.calculateEstimate()
    t0 = time.perf_counter()
    if method == "isam2":
        check_determined(full_graph, estimate)
        marginals = gtsam.Marginals(full_graph, estimate)
        poses, pose_cov, lm_mean, lm_cov = _marginal_tables(
            data, marginals, estimate, seen, pose_marginals
        )
        final = _joint(marginals, K, poses[K], seen, estimate.atPoint2)
        objects = {"graph": full_graph, "values": estimate, "isam2": solver, "marginals": marginals}
    else:
        in_window = [k for k in range(K + 1) if estimate.exists(X(k))]
        poses = left_mean.copy()
        pose_cov = np.full((K + 1, 3, 3), np.nan)
        for k in in_window:
            poses[k] = _pose(estimate.atPose2(X(k)))
            if pose_marginals:
                pose_cov[k] = tangent_to_global(solver.marginalCovariance(X(k)), [poses[k, 2]])
        kept = [j for j in seen if estimate.exists(L(j))]
        lm_mean = np.array([estimate.atPoint2(L(j)) for j in kept]).reshape(-1, 2)
        lm_cov = np.array([solver.marginalCovariance(L(j)) for j in kept]).reshape(-1, 2, 2)
        final = _joint(solver.getISAM2(), K, poses[K], kept, estimate.atPoint2)
        joints[K] = final
        seen = kept
        objects = {"graph": solver.getFactors(), "values": estimate, "smoother": solver}
    return dict(
        pose_mean=poses,
        pose_cov=pose_cov,
        landmark_ids=np.array(seen, dtype=int),
        landmark_mean=lm_mean,
        landmark_cov=lm_cov,
        final=final,
        filter_mean=filt_mean,
        filter_cov=filt_cov,
        joints=joints,
        step_seconds=step_seconds,
        error=full_graph.error(estimate) if method == "isam2" else None,
        marginal_seconds=time.perf_counter() - t0,
        gtsam=objects,
    )
