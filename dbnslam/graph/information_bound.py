"""The smoothing bound: the inverse of the batch information of the whole DBN at the truth,
by GTSAM (``gtsam.Marginals`` of the factor graph linearized at the true states).

Where the odometry noise is zero the factors' information at the truth is the DBN's exactly;
otherwise GTSAM's ``BetweenFactorPose2`` puts the odometry noise in the tangent space of the
measured relative pose (DESIGN.md), which agrees with the DBN's density to first order.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ..bound import SmoothingBound, check_bound_exists
from ..datasets import Dataset
from .build import build
from .marginal_tables import joint, marginal_tables

__all__ = ["smoothing_bound"]


def smoothing_bound(data: Dataset) -> SmoothingBound:
    """The smoothing bound of ``data`` (every pose and landmark given all the data), in global
    coordinates; raises :class:`~dbnslam.bound.BoundError` where the bound does not exist."""
    labels = check_bound_exists(data, "smoothing_bound")
    truth = data.truth
    lms = {int(j): m for j, m in zip(truth.landmark_ids, truth.landmarks, strict=True)}
    graph, values = build(data, initial=(truth.poses, lms), association=labels)
    marginals = gtsam.Marginals(graph, values)
    seen: dict[int, None] = dict.fromkeys(int(j) for j in labels)
    ids = list(seen)
    _, pose_cov, _, lm_cov = marginal_tables(data.num_poses, marginals, values, ids, True)
    K = data.num_steps
    final = joint(marginals, K, truth.poses[K], ids, values.atPoint2, values)
    return SmoothingBound(data.name, pose_cov, np.array(ids, dtype=int), lm_cov, final)
