"""The smoother's covariance where a factor's leverage needs it, from GTSAM's own elimination.

The leverage of a whitened residual block at a least-squares optimum is ``tr(A_i Sigma A_i^T)``,
``A_i`` the factor's whitened Jacobian and ``Sigma`` the joint marginal of its variables: how
much of the block the fit absorbs, so that its expected square at the optimum is its dimension
minus that (:mod:`dbnslam.compare.calibration`).  Two ways to get ``Sigma``'s part, both from
GTSAM at the batch optimum:

* :func:`pair_marginals`: the joint marginal of each factor's variables from ``gtsam.Marginals``
  (its Bayes tree), in global coordinates - exact; about 0.1-2 ms a pair;
* :class:`CovarianceSolver`: ``Sigma g`` for any vector ``g`` by two back-substitutions through
  the sequential elimination of the linearized graph (``GaussianBayesNet.backSubstituteTranspose``
  then ``backSubstitute``: ``R^-1 R^-T g``, ``R^T R`` the information), for stochastic trace
  estimates on large problems (Victoria Park: 0.08 s to eliminate, 0.02 s a solve).

Poses are handled in global coordinates at the GTSAM interface (the tangent space at the
optimum, where the graph is linearized: ``J = blkdiag(R(theta), 1)``, :mod:`.frames`).
"""

from __future__ import annotations

import gtsam
import numpy as np

from .factors import L, X, key_dim
from .frames import global_marginal
from .result import SmootherResult

__all__ = ["CovarianceSolver", "pair_marginals"]


def pair_marginals(result: SmootherResult, pairs: list[tuple[int, int]]) -> np.ndarray:
    """``(n, d, d)`` the joint marginals (global coordinates) of ``pairs`` of GTSAM keys, from
    ``result``'s ``gtsam.Marginals`` at its optimum (a batch result)."""
    marginals, values = result.gtsam["marginals"], result.gtsam["values"]
    return np.array([global_marginal(marginals, list(p), values) for p in pairs])


class CovarianceSolver:
    """``Sigma g`` at ``result``'s optimum, for gradients ``g`` over every pose ``(K + 1, 3)``
    and landmark ``(L, 2)`` (``landmark_ids`` order), global coordinates (module docstring).

    A constrained factor (an exact anchor) is given a standard deviation of 1e-9 here: GTSAM's
    back-substitution reads a constrained conditional's rows as equations, not as a zero
    variance, and the anchored components' covariance is then 1e-18 instead of 0."""

    def __init__(self, result: SmootherResult):
        graph, values = result.gtsam["graph"], result.gtsam["values"]
        self.num_poses = len(result.pose_mean)
        self.landmark_ids = [int(j) for j in result.landmark_ids]
        self.headings = result.pose_mean[:, 2].copy()
        linear = gtsam.GaussianFactorGraph()
        for i in range(graph.size()):
            factor = graph.at(i)
            lin = factor.linearize(values)
            model = factor.noiseModel() if hasattr(factor, "noiseModel") else None
            if model is not None and model.isConstrained():
                keys = list(lin.keys())
                A_all = lin.getA()  # the constraint's rows, unwhitened
                cuts = np.cumsum([0] + [key_dim(k) for k in keys])
                rows = np.diag(1.0 / np.maximum(model.sigmas(), 1e-9))
                terms = [(k, rows @ A_all[:, cuts[i] : cuts[i + 1]]) for i, k in enumerate(keys)]
                unit = gtsam.noiseModel.Unit.Create(len(rows))
                lin = gtsam.JacobianFactor(*_flatten(terms), rows @ lin.getb(), unit)
            linear.push_back(lin)
        ordering = gtsam.Ordering.ColamdGaussianFactorGraph(linear)
        self._bayes_net = linear.eliminateSequential(ordering)

    def solve(self, g_poses: np.ndarray, g_landmarks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Sigma g)`` as ``(K + 1, 3)`` and ``(L, 2)``."""
        c, s = np.cos(self.headings), np.sin(self.headings)
        gx, gy = g_poses[:, 0], g_poses[:, 1]
        tangent = np.column_stack([c * gx + s * gy, -s * gx + c * gy, g_poses[:, 2]])  # J^T g
        g = gtsam.VectorValues()
        for k in range(self.num_poses):
            g.insert(X(k), tangent[k])
        for row, j in enumerate(self.landmark_ids):
            g.insert(L(j), g_landmarks[row])
        y = self._bayes_net.backSubstitute(self._bayes_net.backSubstituteTranspose(g))
        yt = np.array([y.at(X(k)) for k in range(self.num_poses)]).reshape(-1, 3)
        poses = np.column_stack(
            [c * yt[:, 0] - s * yt[:, 1], s * yt[:, 0] + c * yt[:, 1], yt[:, 2]]
        )
        points = np.array([y.at(L(j)) for j in self.landmark_ids]).reshape(-1, 2)
        return poses, points


def _flatten(terms):
    out = []
    for key, A in terms:
        out += [key, A]
    return out
