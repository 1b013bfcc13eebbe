"""An outside EKF-SLAM that does its own nearest-neighbour association and names its own
landmarks, written independently of ``dbnslam.ekf`` (dense algebra, the formulas of
``textbook_ekf``): the kind of filter a user brings, whose landmark ids mean nothing to the
dataset.

Each measurement is processed in turn: its squared Mahalanobis distance to every landmark in the
state (``nu^T S^-1 nu``); the nearest one below the chi-square(2) quantile at 0.99 is updated,
a measurement farther than the quantile at 0.9999 from all starts a landmark, anything between is
rejected.  New landmarks are named ``ids[0], ids[1], ...`` (default ``1000, 1001, ...``).
"""

from __future__ import annotations

import numpy as np
from scipy import stats
from textbook_ekf import _inverse, _observe, _wrap, predict, state_estimate

import dbnslam as ds

GATE = float(stats.chi2.ppf(0.99, 2))
NEW = float(stats.chi2.ppf(0.9999, 2))


def _innovation(x, P, j0, z, R):
    n = len(x)
    z_hat, Hr, Hm = _observe(x, j0, "relative-position")
    H = np.zeros((2, n))
    H[:, :3], H[:, j0 : j0 + 2] = Hr, Hm
    S = H @ P @ H.T + R
    nu = z - z_hat
    return nu, H, S, float(nu @ np.linalg.solve(S, nu))


def nn_estimate(data, ids=None, name: str = "nn") -> ds.Estimate:
    """Filter ``data`` (relative-position sensor; its landmark ids are ignored) and return the
    estimate with its association log; ``ids`` names the new landmarks in order of creation."""
    x = np.array(data.prior_mean, dtype=float)
    P = np.array(data.prior_cov, dtype=float)
    names: list[int] = []
    log = np.full(data.num_measurements, -1)
    pose_mean, pose_cov = np.empty((data.num_poses, 3)), np.empty((data.num_poses, 3, 3))
    fresh = iter(ids) if ids is not None else iter(range(1000, 10**6))
    for k in range(data.num_poses):
        if k:
            x, P = predict(x, P, data.odometry[k - 1], data.odometry_cov[k - 1])
        for i in range(*data.measurement_slice(k).indices(data.num_measurements)):
            z, R = data.measurement_value[i], data.measurement_cov[i]
            d2 = [_innovation(x, P, 3 + 2 * a, z, R)[3] for a in range(len(names))]
            best = int(np.argmin(d2)) if d2 else -1
            if d2 and d2[best] < GATE:
                nu, H, S, _ = _innovation(x, P, 3 + 2 * best, z, R)
                K = P @ H.T @ np.linalg.inv(S)
                x = x + K @ nu
                x[2] = _wrap(x[2])
                P = (np.eye(len(x)) - K @ H) @ P
                P = 0.5 * (P + P.T)
                log[i] = names[best]
            elif not d2 or d2[best] > NEW:
                n = len(x)
                m, Gx, Gz = _inverse(x[:3], z, "relative-position")
                J = np.zeros((n + 2, n))
                J[:n, :n], J[n:, :3] = np.eye(n), Gx
                Jz = np.zeros((n + 2, 2))
                Jz[n:] = Gz
                x = np.concatenate([x, m])
                P = J @ P @ J.T + Jz @ R @ Jz.T
                names.append(int(next(fresh)))
                log[i] = names[-1]
        pose_mean[k], pose_cov[k] = x[:3], P[:3, :3]
    return state_estimate(data, name, pose_mean, pose_cov, names, x, P, association=log)


def nn_from_1000(data) -> ds.Estimate:
    """Module-level factory (picklable): new landmarks named 1000, 1001, ..."""
    return nn_estimate(data, name="nn")


def nn_permuted(data) -> ds.Estimate:
    """Module-level factory: new landmarks named by the truth's ids in reverse order, so ids
    coincide with the dataset's but name different landmarks."""
    return nn_estimate(data, ids=list(data.truth.landmark_ids[::-1]), name="nn-permuted")
