"""The smoothing bound: the inverse of the batch information of the whole DBN at the truth,
by GTSAM (``gtsam.Marginals`` of the factor graph linearized at the true states).

The information at the truth is that of the DBN's densities with every derivative taken at the
true states, whatever was measured: so the graph is built from the dataset's *noise-free twin
at the truth* (odometry the true relative poses, the prior's mean the true start, each
measurement its noiseless prediction), with the dataset's own covariances, and linearized
there.  A factor's Jacobians then do not depend on the draw of the noise: GTSAM's
``BetweenFactorPose2`` at a measured relative pose that is the true one has error zero and the
DBN's Jacobians, and its noise, converted to the tangent space at that relative pose, gives
exactly the DBN's information (DESIGN.md); the sensors' Jacobians do not depend on the
measurement at all.  Built from the noisy measurements instead, the odometry factors' error at
the truth is the noise itself, and their Jacobians (and the conversion of their noise) move with
it: 0.6-4.3 % off on noisy worlds.
"""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np

from .. import models
from ..bound import SmoothingBound, check_bound_exists
from ..datasets import Dataset
from ..spatial import compound, inverse
from .build import build
from .factors import L, X
from .frames import global_marginal
from .marginal_tables import joint, marginal_tables

__all__ = ["at_the_truth", "smoothing_bound"]


def at_the_truth(data: Dataset, labels: np.ndarray) -> Dataset:
    """``data``'s noise-free twin at its ground truth (``labels``: the true landmark of every
    measurement): the true relative poses as odometry, the true start as the prior's mean, every
    measurement its prediction from the true pose and landmark; the covariances unchanged."""
    truth = data.truth
    poses = truth.poses
    odometry = np.array(
        [compound(inverse(a), b) for a, b in zip(poses[:-1], poses[1:], strict=True)]
    )
    where = {int(j): i for i, j in enumerate(truth.landmark_ids)}
    sensor = models.sensor_model(data.sensor)
    values = np.array(
        [
            sensor.predict(poses[k], truth.landmarks[where[int(j)]])
            for k, j in zip(data.measurement_step, labels, strict=True)
        ]
    ).reshape(data.measurement_value.shape)
    return replace(
        data,
        prior_mean=poses[0].copy(),
        odometry=odometry.reshape(data.odometry.shape),
        measurement_value=values,
        measurement_landmark=np.asarray(labels).copy(),
    )


def smoothing_bound(data: Dataset, information: bool = False) -> SmoothingBound:
    """The smoothing bound of ``data`` (every pose and landmark given all the data), in global
    coordinates: the inverse of the DBN's information at the truth (module docstring); raises
    :class:`~dbnslam.bound.BoundError` where the bound does not exist.

    ``information=True`` also keeps, at every step ``k``, the information over ``(x_k, every
    landmark of the truth)`` given all the data: the inverse of the bound's joint over them,
    ``(K + 1, 3 + 2L, 3 + 2L)``, landmarks in the order of ``data.truth.landmark_ids`` and zero
    for those never seen (NaN at a step whose bound is singular, such as a prior known
    exactly) - the smoothing counterpart of :func:`dbnslam.bound.filtering_bound`'s, averaged
    over Monte Carlo runs the same way (:mod:`dbnslam.compare.efficiency`)."""
    labels = check_bound_exists(data, "smoothing_bound")
    truth = data.truth
    lms = {int(j): m for j, m in zip(truth.landmark_ids, truth.landmarks, strict=True)}
    twin = at_the_truth(data, labels)
    graph, values = build(twin, initial=(truth.poses, lms), association=labels)
    marginals = gtsam.Marginals(graph, values)
    seen: dict[int, None] = dict.fromkeys(int(j) for j in labels)
    ids = list(seen)
    _, pose_cov, _, lm_cov = marginal_tables(data.num_poses, marginals, values, ids, True)
    K = data.num_steps
    final = joint(marginals, K, truth.poses[K], ids, values.atPoint2, values)
    info = _step_information(data, marginals, values, ids) if information else None
    return SmoothingBound(data.name, pose_cov, np.array(ids, dtype=int), lm_cov, final, info)


def _step_information(data: Dataset, marginals, values, ids: list[int]) -> np.ndarray:
    """``(K + 1, d, d)``: the inverse of the joint over ``(x_k, landmarks ids)`` at every step,
    placed in the truth's landmark order (see :func:`smoothing_bound`)."""
    order = {int(j): i for i, j in enumerate(data.truth.landmark_ids)}
    d = 3 + 2 * len(order)
    index = np.r_[0:3, [3 + 2 * order[j] + a for j in ids for a in (0, 1)]].astype(int)
    keys = [L(j) for j in ids]
    out = np.zeros((data.num_poses, d, d))
    for k in range(data.num_poses):
        cov = global_marginal(marginals, [X(k), *keys], values)
        try:
            root = np.linalg.inv(np.linalg.cholesky(cov))  # cov^-1 = root^T root
            out[k][np.ix_(index, index)] = root.T @ root
        except np.linalg.LinAlgError:  # singular: some state known exactly
            out[k] = np.nan
    return out
