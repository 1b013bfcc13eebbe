"""Estimates and marginals read out of GTSAM, in global coordinates, for every smoother.

Every marginal goes through :func:`~.frames.global_marginal`, converted at the point GTSAM
linearized it (``linearized_at``: the values a ``gtsam.Marginals`` was built at, or iSAM2's
linearization point), never at the estimate's heading.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ..datasets import UNKNOWN
from ..joint import JointGaussian
from .factors import L, X
from .frames import global_marginal

__all__ = ["joint", "landmark_order", "marginal_tables", "pose_vector"]


def pose_vector(p: gtsam.Pose2) -> np.ndarray:
    """``[x, y, theta]`` of a ``gtsam.Pose2``."""
    return np.array([p.x(), p.y(), p.theta()])


def joint(
    source, step: int, pose: np.ndarray, ids: list[int], point_of, linearized_at: gtsam.Values
) -> JointGaussian:
    """Joint over ``X(step)`` and ``L(ids)`` from ``source`` (Marginals or iSAM2, linearized at
    ``linearized_at``), in global coordinates; the mean is ``pose`` and the landmark estimates
    ``point_of(key)``."""
    keys = [X(step)] + [L(j) for j in ids]
    cov = global_marginal(source, keys, linearized_at)
    mean = np.concatenate([pose] + [np.asarray(point_of(L(j)), dtype=float) for j in ids])
    return JointGaussian(step, mean, cov, np.array(ids, dtype=int))


def marginal_tables(num_poses: int, marginals: gtsam.Marginals, estimate, lm_ids, pose_marginals):
    """Poses ``(K + 1, 3)``, their global marginals (NaN unless ``pose_marginals``), landmark
    means ``(n, 2)`` and marginals ``(n, 2, 2)`` from ``marginals``, a ``gtsam.Marginals``
    built at ``estimate``."""
    poses = np.array([pose_vector(estimate.atPose2(X(k))) for k in range(num_poses)])
    pose_cov = np.full((num_poses, 3, 3), np.nan)
    if pose_marginals:
        for k in range(num_poses):
            pose_cov[k] = global_marginal(marginals, [X(k)], estimate)
    lm_mean = np.array([estimate.atPoint2(L(j)) for j in lm_ids]).reshape(-1, 2)
    lm_cov = np.array([marginals.marginalCovariance(L(j)) for j in lm_ids]).reshape(-1, 2, 2)
    return poses, pose_cov, lm_mean, lm_cov


def landmark_order(landmarks: np.ndarray) -> list[int]:
    """Landmark ids in order of first sighting (the EKF's state order)."""
    seen: dict[int, None] = {}
    for j in landmarks.tolist():
        if j != UNKNOWN:
            seen.setdefault(j)
    return list(seen)
