"""Batch smoothing: Levenberg-Marquardt over the whole graph, then ``gtsam.Marginals``."""

from __future__ import annotations

import time
from dataclasses import replace

import gtsam
import numpy as np

from .. import models
from ..datasets import UNKNOWN, Dataset
from .build import graph_and_values
from .levenberg import LMResult, levenberg_marquardt
from .marginal_tables import joint, landmark_order, marginal_tables
from .params import BatchParams
from .result import SmootherResult
from .sightings import BATCHED_FACTOR, RelativePositionSightings

__all__ = ["batch_result", "smooth_batch", "solve_batch"]


def solve_batch(data, landmarks, graph, values, params: BatchParams) -> LMResult:
    """The batch optimum of ``graph`` from ``values`` (``landmarks``: the ``(M,)`` landmark of
    each measurement of ``data``, as in the graph).

    GTSAM's Levenberg-Marquardt, driven from Python so that every ``Values`` the factors see is
    Python-held (:mod:`.levenberg`).  With the relative-position sensor the sightings are
    evaluated all at once (:class:`~.sightings.RelativePositionSightings`) instead of one
    Python callback per factor; the elimination ordering is COLAMD of the whole graph either
    way, as GTSAM's optimizer's."""
    lm_params = params.gtsam()
    used = landmarks != UNKNOWN
    R = data.measurement_cov[used]
    batched = models.sensor_model(data.sensor).gtsam_factor == BATCHED_FACTOR
    if not batched or not np.all(np.linalg.eigvalsh(R)[:, 0] > 0):
        return levenberg_marquardt(graph, values, lm_params)
    native = gtsam.NonlinearFactorGraph()
    for i in range(graph.size()):
        factor = graph.at(i)
        if not isinstance(factor, gtsam.CustomFactor):
            native.add(factor)
    sightings = RelativePositionSightings(
        data.measurement_step[used], landmarks[used], data.measurement_value[used], R
    )
    ordering = gtsam.Ordering.ColamdNonlinearFactorGraph(graph)
    return levenberg_marquardt(native, values, lm_params, batched=sightings, ordering=ordering)


def smooth_batch(
    data: Dataset, landmarks: np.ndarray, initial, params: BatchParams, pose_marginals: bool
) -> SmootherResult:
    """The batch optimum of the DBN of ``data`` with the landmark ids ``landmarks`` ``(M,)``,
    its marginals and the joint over the last pose and every landmark."""
    graph, values = graph_and_values(data, landmarks, initial)
    lm = solve_batch(data, landmarks, graph, values, params)
    t0 = time.perf_counter()
    marginals = gtsam.Marginals(graph, lm.values)
    result = batch_result(data, landmarks, graph, lm, marginals, pose_marginals)
    gtsam_objects = {**result.gtsam, "initial": values}
    return replace(result, marginal_seconds=time.perf_counter() - t0, gtsam=gtsam_objects)


def batch_result(
    data: Dataset, landmarks, graph, lm: LMResult, marginals, pose_marginals: bool, **fields
) -> SmootherResult:
    """The :class:`SmootherResult` of a batch optimum ``lm`` of ``graph`` (the DBN of ``data``)
    with its ``marginals``: every pose and landmark, the final joint, the optimum's error, its
    degrees of freedom and how LM stopped; ``fields`` set the rest (``method``, ...)."""
    estimate = lm.values
    ids = landmark_order(landmarks)
    poses, pose_cov, lm_mean, lm_cov = marginal_tables(
        data.num_poses, marginals, estimate, ids, pose_marginals
    )
    K = data.num_steps
    final = joint(marginals, K, poses[K], ids, estimate.atPoint2, estimate)
    return SmootherResult(
        **{"method": "batch", **fields},
        dataset=data.name,
        pose_ids=data.pose_ids.copy(),
        pose_mean=poses,
        pose_cov=pose_cov,
        landmark_ids=np.array(ids, dtype=int),
        landmark_mean=lm_mean,
        landmark_cov=lm_cov,
        final=final,
        joints={K: final},
        iterations=lm.iterations,
        converged=lm.converged,
        error=lm.error,
        dof=sum(graph.at(i).dim() for i in range(graph.size())) - estimate.dim(),
        gtsam={"graph": graph, "values": estimate, "marginals": marginals},
    )
