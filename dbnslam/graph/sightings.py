"""All relative-position sightings of a graph at once: error and linearization in numpy.

The exact perception factor of the dissertation's sensor (eq. 2.17), ``e = x.transformTo(m) - z``
with noise ``R``, is a ``CustomFactor`` (:mod:`.factors`): GTSAM calls back into Python for each
of them, about 10 microseconds per call.  Batch Levenberg-Marquardt evaluates every factor on
every linearization and every trial point, so for it the same factors are evaluated here for
all sightings in one vectorized pass and handed to GTSAM as the whitened ``JacobianFactor``s
GTSAM's own ``linearize`` would produce (same ``A^T A`` and ``A^T b``; the tests compare them).
GTSAM still eliminates, solves and retracts.
"""

from __future__ import annotations

import gtsam
import numpy as np

from .factors import L, X, is_pose

#: The sensor factor (``Sensor.gtsam_factor``) whose sightings are evaluated here all at once.
BATCHED_FACTOR = "RelativePositionFactor"

__all__ = ["BATCHED_FACTOR", "RelativePositionSightings"]


class RelativePositionSightings:
    """The factors ``X(k).transformTo(L(j)) - z_i`` with noise ``R_i`` for ``M`` sightings.

    Parameters
    ----------
    steps, landmarks
        ``(M,)`` pose step and landmark id of each sighting.
    z, R
        ``(M, 2)`` measured ``[forward, left]`` (m) and ``(M, 2, 2)`` positive definite
        covariances.
    """

    def __init__(self, steps, landmarks, z, R):
        self.steps = np.asarray(steps, dtype=int)
        self.landmarks = np.asarray(landmarks, dtype=int)
        self.z = np.asarray(z, dtype=float).reshape(-1, 2)
        R = np.asarray(R, dtype=float).reshape(-1, 2, 2)
        # whitening W = L^-1 with R = L L^T, so that ||W e||^2 = e^T R^-1 e
        self.W = np.linalg.inv(np.linalg.cholesky(R))
        self._unit = gtsam.noiseModel.Unit.Create(2)
        self._keys = [
            (X(int(k)), L(int(j))) for k, j in zip(self.steps, self.landmarks, strict=True)
        ]
        self._rows: tuple | None = None

    def __len__(self) -> int:
        return len(self.steps)

    def _state(self, values: gtsam.Values):
        """Poses ``(M, 3)`` and landmarks ``(M, 2)`` of the sightings, read from ``values`` by
        GTSAM's ``extractPose2`` / ``extractPoint2`` (in key order)."""
        if self._rows is None:
            keys = list(values.keys())
            pose_keys = [k for k in keys if is_pose(k)]
            point_keys = [k for k in keys if not is_pose(k)]
            pose_row = {k: i for i, k in enumerate(pose_keys)}
            point_row = {k: i for i, k in enumerate(point_keys)}
            self._rows = (
                np.array([pose_row[kx] for kx, _ in self._keys], dtype=int),
                np.array([point_row[km] for _, km in self._keys], dtype=int),
            )
        poses = gtsam.utilities.extractPose2(values)
        points = gtsam.utilities.extractPoint2(values)
        return poses[self._rows[0]], points[self._rows[1]]

    def _residuals(self, values: gtsam.Values):
        pose, m = self._state(values)
        c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        dx, dy = m[:, 0] - pose[:, 0], m[:, 1] - pose[:, 1]
        q = np.column_stack([c * dx + s * dy, -s * dx + c * dy])  # R(theta)^T (m - t)
        return q, c, s, q - self.z

    def error(self, values: gtsam.Values) -> float:
        """``0.5 sum_i ||W_i e_i||^2``: these factors' part of the graph's error."""
        e = self._residuals(values)[3]
        r = np.einsum("nij,nj->ni", self.W, e)
        return 0.5 * float(np.sum(r * r))

    def linearize(self, values: gtsam.Values) -> gtsam.GaussianFactorGraph:
        """The whitened Jacobian factors ``||A1 dx + A2 dm - b||^2`` at ``values``, with the
        tangent-space Jacobians of :func:`dbnslam.graph.factors.relative_position_factor`:
        ``dq/d[vx, vy, w] = [[-1, 0, qy], [0, -1, -qx]]`` (right perturbation of the pose) and
        ``dq/dm = R(theta)^T``."""
        q, c, s, e = self._residuals(values)
        n = len(q)
        H_x = np.zeros((n, 2, 3))
        H_x[:, 0, 0] = H_x[:, 1, 1] = -1.0
        H_x[:, 0, 2], H_x[:, 1, 2] = q[:, 1], -q[:, 0]
        H_m = np.empty((n, 2, 2))
        H_m[:, 0, 0], H_m[:, 0, 1], H_m[:, 1, 0], H_m[:, 1, 1] = c, s, -s, c
        A1, A2 = self.W @ H_x, self.W @ H_m
        b = -np.einsum("nij,nj->ni", self.W, e)
        linear = gtsam.GaussianFactorGraph()
        add, unit = linear.add, self._unit
        for (kx, km), a1, a2, bi in zip(self._keys, A1, A2, b, strict=True):
            add(kx, a1, km, a2, bi, unit)
        return linear
