"""The whole trajectory's NEES in one run, from the whitened Jacobian: no covariance recovery.

At the batch optimum ``x*`` the posterior is ``N(x*, (A^T A)^-1)`` to first order, with ``A``
the whitened Jacobian of every factor (GTSAM's linearization, :meth:`linearize`).  The NEES of
every pose and landmark together against the truth is then

    ``|| A delta ||^2``,   ``delta = x_true (-) x*`` (GTSAM's ``localCoordinates``),

chi-square with the total dimension ``n`` under consistency.  It is computed with GTSAM's own
pieces on the linearized graph ``(A, b)``: ``||A d - b||^2 = 2 error(d)``, so
``||A d||^2 = 2 error(d) - 2 error(0) - 2 g . d`` with ``g = A^T (A 0 - b)`` GTSAM's
``gradientAtZero`` - one linearization and three sparse passes, no factorization.
"""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from ..errors import GraphError

__all__ = ["trajectory_nees"]


def trajectory_nees(result, true_poses: np.ndarray, true_landmarks: dict) -> tuple[float, int]:
    """``(NEES, n)`` of a batch :class:`~dbnslam.graph.SmootherResult` against the truth:
    ``true_poses`` ``(K + 1, 3)`` and ``{landmark id of the result: (2,) true position}`` for
    every landmark of the result (a :class:`GraphError` names one that is missing)."""
    graph, values = result.gtsam.get("graph"), result.gtsam.get("values")
    if graph is None or values is None:
        raise GraphError("trajectory_nees: the result keeps no graph and values (not a batch)")
    truth = gtsam.Values()
    for k, pose in enumerate(np.asarray(true_poses, dtype=float)):
        truth.insert(X(k), gtsam.Pose2(*pose))
    for j in result.landmark_ids.tolist():
        if j not in true_landmarks:
            raise GraphError(f"trajectory_nees: no true position for landmark {j}")
        truth.insert(L(int(j)), gtsam.Point2(*np.asarray(true_landmarks[j], dtype=float)))
    linear = graph.linearize(values)
    delta = values.localCoordinates(truth)
    zero = gtsam.VectorValues(delta)
    zero.setZero()
    gradient = linear.gradientAtZero()
    nees = 2.0 * linear.error(delta) - 2.0 * linear.error(zero) - 2.0 * gradient.dot(delta)
    return float(nees), int(delta.vector().size)
