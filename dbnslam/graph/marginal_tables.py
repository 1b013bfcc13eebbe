"""Estimates and marginals read out of GTSAM, in global coordinates, for every smoother."""

from __future__ import annotations

import gtsam
import numpy as np

from ..datasets import UNKNOWN
from ..joint import JointGaussian
from .factors import L, X
from .frames import tangent_to_global

__all__ = ["joint", "landmark_order", "marginal_tables", "pose_vector"]


def pose_vector(p: gtsam.Pose2) -> np.ndarray:
    """``[x, y, theta]`` of a ``gtsam.Pose2``."""
    return np.array([p.x(), p.y(), p.theta()])


def joint(source, step: int, pose: np.ndarray, ids: list[int], point_of) -> JointGaussian:
    """Joint over ``X(step)`` and ``L(ids)`` from ``source`` (Marginals or iSAM2), in global
    coordinates; landmark means from ``point_of(key)``."""
    keys = gtsam.KeyVector([X(step)] + [L(j) for j in ids])
    cov_t = source.jointMarginalCovariance(keys).fullMatrix()
    cov = tangent_to_global(cov_t, [pose[2]] + [None] * len(ids))
    mean = np.concatenate([pose] + [np.asarray(point_of(L(j)), dtype=float) for j in ids])
    return JointGaussian(step, mean, cov, np.array(ids, dtype=int))


def marginal_tables(num_poses: int, source, estimate, lm_ids, pose_marginals: bool):
    """Poses ``(K + 1, 3)``, their global marginals (NaN unless ``pose_marginals``), landmark
    means ``(n, 2)`` and marginals ``(n, 2, 2)`` from ``source`` at ``estimate``."""
    poses = np.array([pose_vector(estimate.atPose2(X(k))) for k in range(num_poses)])
    pose_cov = np.full((num_poses, 3, 3), np.nan)
    if pose_marginals:
        for k in range(num_poses):
            pose_cov[k] = tangent_to_global(source.marginalCovariance(X(k)), [poses[k, 2]])
    lm_mean = np.array([estimate.atPoint2(L(j)) for j in lm_ids]).reshape(-1, 2)
    lm_cov = np.array([source.marginalCovariance(L(j)) for j in lm_ids]).reshape(-1, 2, 2)
    return poses, pose_cov, lm_mean, lm_cov


def landmark_order(landmarks: np.ndarray) -> list[int]:
    """Landmark ids in order of first sighting (the EKF's state order)."""
    seen: dict[int, None] = {}
    for j in landmarks.tolist():
        if j != UNKNOWN:
            seen.setdefault(j)
    return list(seen)
