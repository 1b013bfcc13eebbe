"""A plain-numpy EKF-SLAM of the dissertation's model: the speed floor ``dbnslam.ekf`` is held
against (``benchmarks/ekf_floor.py``), written here independently of the package.

The dissertation's relative-position sensor (every built-in range-bearing-free world and
Victoria Park / city-trees as shipped), known association, the step's sightings in one batch update:
prediction of the robot rows only (eqs. 2.20-2.22), ``S = H P H^T + R`` on the non-zero
columns of ``H``, ``P <- P - V V^T`` with ``V = P H^T L^-T`` (``S = L L^T``), then the new
landmarks appended with their cross-covariances (2.16-2.19).  One preallocated buffer, no
argument checks, no records: the least a numpy loop must do for these numbers.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import solve_triangular


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def run_numpy_ekf(data) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
    """``(poses (K+1, 3), mean (n,), cov (n, n), landmark ids in state order)``."""
    if data.sensor != "relative-position":
        raise ValueError(f"the numpy floor has the relative-position sensor, not {data.sensor}")
    ids_all = data.measurement_landmark
    size = 3 + 2 * len(np.unique(ids_all[ids_all >= 0]))
    x, P = np.zeros(size), np.zeros((size, size))
    x[:3], P[:3, :3] = data.prior_mean, data.prior_cov
    n, slot, order = 3, {}, []
    K = data.num_steps
    poses = np.empty((K + 1, 3))
    starts = np.searchsorted(data.measurement_step, np.arange(K + 2))
    odometry, odometry_cov = data.odometry, data.odometry_cov
    values, covs = data.measurement_value, data.measurement_cov
    for k in range(K + 1):
        if k:
            u0, u1, u2 = odometry[k - 1]
            c, s = math.cos(x[2]), math.sin(x[2])
            F = np.array([[1.0, 0.0, -s * u0 - c * u1], [0.0, 1.0, c * u0 - s * u1], [0, 0, 1.0]])
            G = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            x[0] += c * u0 - s * u1
            x[1] += s * u0 + c * u1
            x[2] = _wrap(x[2] + u2)
            P_rr = F @ P[:3, :3] @ F.T + G @ odometry_cov[k - 1] @ G.T
            P[:3, 3:n] = F @ P[:3, 3:n]
            P[3:n, :3] = P[:3, 3:n].T
            P[:3, :3] = 0.5 * (P_rr + P_rr.T)
        lo, hi = starts[k], starts[k + 1]
        seen = [i for i in range(lo, hi) if int(ids_all[i]) in slot]
        if seen:  # z = R(theta)^T (m - p), the landmark in the robot frame (eq. 2.25)
            p = len(seen)
            rows = np.array([slot[int(ids_all[i])] for i in seen])
            cols = np.concatenate([[0, 1, 2], (rows[:, None] + np.arange(2)).ravel()])
            c, s = math.cos(x[2]), math.sin(x[2])
            Rt = np.array([[c, s], [-s, c]])
            d = x[rows[:, None] + np.arange(2)] - x[:2]  # (p, 2) landmark minus robot
            H = np.zeros((2 * p, 3 + 2 * p))
            for j in range(p):
                H[2 * j : 2 * j + 2, :2] = -Rt
                H[2 * j, 2] = -s * d[j, 0] + c * d[j, 1]
                H[2 * j + 1, 2] = -c * d[j, 0] - s * d[j, 1]
                H[2 * j : 2 * j + 2, 3 + 2 * j : 5 + 2 * j] = Rt
            nu = (values[seen] - d @ Rt.T).ravel()
            W = P[:n, cols] @ H.T
            S = H @ W[cols]
            for j, i in enumerate(seen):
                S[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] += covs[i]
            L = np.linalg.cholesky(0.5 * (S + S.T))
            V = solve_triangular(L, W.T, lower=True).T  # W L^-T
            x[:n] += V @ solve_triangular(L, nu, lower=True)
            x[2] = _wrap(x[2])
            P[:n, :n] -= V @ V.T
        for i in range(lo, hi):  # m = x_r (+) z (eq. 2.18) and its covariance rows (2.19)
            j = int(ids_all[i])
            if j in slot or j < 0:
                continue
            z0, z1 = values[i]
            c, s = math.cos(x[2]), math.sin(x[2])
            G_x = np.array([[1.0, 0.0, -s * z0 - c * z1], [0.0, 1.0, c * z0 - s * z1]])
            G_z = np.array([[c, -s], [s, c]])
            cross = G_x @ P[:3, :n]
            x[n : n + 2] = x[0] + c * z0 - s * z1, x[1] + s * z0 + c * z1
            P[n : n + 2, :n] = cross
            P[:n, n : n + 2] = cross.T
            P_mm = G_x @ P[:3, :3] @ G_x.T + G_z @ covs[i] @ G_z.T
            P[n : n + 2, n : n + 2] = 0.5 * (P_mm + P_mm.T)
            slot[j] = n
            order.append(j)
            n += 2
        poses[k] = x[:3]
    return poses, x[:n].copy(), P[:n, :n].copy(), order
