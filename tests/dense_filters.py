"""A dense EKF-SLAM written the way a user would write it from a textbook (the formulas of
``textbook_ekf``), and two subtly wrong copies of it, as outside filters for the verdicts and
the same-DBN check:

* ``correct``: ``P = F P F^T + G Q G^T`` with ``G`` rotating the odometry noise into the
  global frame, and landmarks added by ``J P J^T + J_z R J_z^T``;
* ``no_cross``: the new landmark's covariance without its correlation to the robot and the
  map (the block ``J P J^T`` keeps only its diagonal blocks);
* ``unrotated_q``: the odometry noise ``Q`` added to the robot block as given, in the robot's
  frame instead of the global one.

Known association, relative-position sensor.  Module-level factories (picklable for
``monte_carlo``'s worker processes).
"""

from __future__ import annotations

import numpy as np
from textbook_ekf import _inverse, _observe, _wrap, predict, state_estimate


def dense_estimate(data, cross: bool = True, rotate_q: bool = True, name: str = "dense"):
    x = np.array(data.prior_mean, dtype=float)
    P = np.array(data.prior_cov, dtype=float)
    slot: dict[int, int] = {}
    K1 = data.num_poses
    pose_mean, pose_cov = np.empty((K1, 3)), np.empty((K1, 3, 3))
    nis, dof = np.full(K1, np.nan), np.zeros(K1, dtype=int)
    for k in range(K1):
        if k:
            u, Q = data.odometry[k - 1], data.odometry_cov[k - 1]
            x, P = predict(x, P, u, Q, rotate_q)
        rows = range(*data.measurement_slice(k).indices(data.num_measurements))
        old = [i for i in rows if int(data.measurement_landmark[i]) in slot]
        new = [i for i in rows if int(data.measurement_landmark[i]) not in slot]
        if old:
            n, m = len(x), len(old)
            H, nu, R = np.zeros((2 * m, n)), np.zeros(2 * m), np.zeros((2 * m, 2 * m))
            for a, i in enumerate(old):
                j0 = slot[int(data.measurement_landmark[i])]
                z_hat, Hr, Hm = _observe(x, j0, "relative-position")
                H[2 * a : 2 * a + 2, :3], H[2 * a : 2 * a + 2, j0 : j0 + 2] = Hr, Hm
                nu[2 * a : 2 * a + 2] = data.measurement_value[i] - z_hat
                R[2 * a : 2 * a + 2, 2 * a : 2 * a + 2] = data.measurement_cov[i]
            S = H @ P @ H.T + R
            Kg = P @ H.T @ np.linalg.inv(S)
            x = x + Kg @ nu
            x[2] = _wrap(x[2])
            IKH = np.eye(n) - Kg @ H
            P = IKH @ P @ IKH.T + Kg @ R @ Kg.T
            P = 0.5 * (P + P.T)
            nis[k], dof[k] = float(nu @ np.linalg.solve(S, nu)), 2 * m
        for i in new:
            n = len(x)
            mean, Gx, Gz = _inverse(x[:3], data.measurement_value[i], "relative-position")
            J = np.zeros((n + 2, n))
            J[:n, :n], J[n:, :3] = np.eye(n), Gx
            Jz = np.zeros((n + 2, 2))
            Jz[n:] = Gz
            P_new = J @ P @ J.T + Jz @ data.measurement_cov[i] @ Jz.T
            if not cross:  # the wrong copy: the new landmark uncorrelated with everything
                P_new[:n, n:] = 0.0
                P_new[n:, :n] = 0.0
            x, P = np.concatenate([x, mean]), P_new
            slot[int(data.measurement_landmark[i])] = n
        pose_mean[k], pose_cov[k] = x[:3], P[:3, :3]
    ids = sorted(slot, key=slot.get)
    return state_estimate(data, name, pose_mean, pose_cov, ids, x, P, nis=nis, nis_dof=dof)


def correct(data):
    return dense_estimate(data, name="correct")


def no_cross(data):
    return dense_estimate(data, cross=False, name="no-cross")


def unrotated_q(data):
    return dense_estimate(data, rotate_q=False, name="unrotated-q")
