"""A straightforward textbook EKF-SLAM, written independently of ``dbnslam.ekf``.

Dense everything: the full ``n x n`` motion Jacobian in ``F P F^T``, a dense ``grad h`` over the
whole state, ``K = P H^T S^-1`` and ``P = (I - K H) P``, landmarks added by a dense augmentation
``J P J^T``.  It uses only numpy and the formulas written out here (not ``dbnslam.spatial``), so
the benchmarks can compare speed on the same answers and the tests can use it as an independent
computation.  Known association and the relative-position or range-bearing sensor only.
"""

from __future__ import annotations

import math

import numpy as np


def _wrap(a: float) -> float:
    return a - 2 * math.pi * math.ceil((a - math.pi) / (2 * math.pi))


def _observe(x, j0, kind):
    """Predicted measurement and its Jacobians w.r.t. pose and landmark (by hand)."""
    xr, yr, th = x[0], x[1], x[2]
    mx, my = x[j0], x[j0 + 1]
    c, s = math.cos(th), math.sin(th)
    dx, dy = mx - xr, my - yr
    qx, qy = c * dx + s * dy, -s * dx + c * dy
    Jq_r = np.array([[-c, -s, qy], [s, -c, -qx]])
    Jq_m = np.array([[c, s], [-s, c]])
    if kind == "relative-position":
        return np.array([qx, qy]), Jq_r, Jq_m
    r2 = qx * qx + qy * qy
    r = math.sqrt(r2)
    D = np.array([[-qy / r2, qx / r2], [qx / r, qy / r]])
    return np.array([math.atan2(qy, qx), r]), D @ Jq_r, D @ Jq_m


def _inverse(xr, z, kind):
    """Landmark from pose and measurement, with Jacobians w.r.t. pose and measurement."""
    c, s = math.cos(xr[2]), math.sin(xr[2])
    if kind == "relative-position":
        q, Jq = z, np.eye(2)
    else:
        b, r = z
        q = np.array([r * math.cos(b), r * math.sin(b)])
        Jq = np.array([[-r * math.sin(b), math.cos(b)], [r * math.cos(b), math.sin(b)]])
    m = np.array([xr[0] + c * q[0] - s * q[1], xr[1] + s * q[0] + c * q[1]])
    Gx = np.array([[1, 0, -s * q[0] - c * q[1]], [0, 1, c * q[0] - s * q[1]]])
    Rt = np.array([[c, -s], [s, c]])
    return m, Gx, Rt @ Jq


def predict(x, P, u, Q, rotate_q: bool = True):
    """``x (+) u`` and ``F P F^T + G Q G^T`` (dense); ``rotate_q=False`` adds ``Q`` in the
    robot's frame, unrotated (a wrong copy for the tests)."""
    n = len(x)
    c, s = math.cos(x[2]), math.sin(x[2])
    F = np.eye(n)
    F[0, 2] = -s * u[0] - c * u[1]
    F[1, 2] = c * u[0] - s * u[1]
    G = np.zeros((n, 3))
    G[:2, :2] = [[c, -s], [s, c]] if rotate_q else np.eye(2)
    G[2, 2] = 1.0
    x = np.array(x, dtype=float)
    x[:3] = [x[0] + c * u[0] - s * u[1], x[1] + s * u[0] + c * u[1], _wrap(x[2] + u[2])]
    return x, F @ P @ F.T + G @ Q @ G.T


def state_estimate(data, name, pose_mean, pose_cov, ids, x, P, **fields):
    """A dbnslam Estimate of a dense filter's run: its per-step poses and its final state
    ``x`` / ``P`` over (pose, the landmarks ``ids`` in state order)."""
    import dbnslam as ds

    L = len(ids)
    return ds.Estimate(
        name=name,
        distribution="filtering",
        pose_ids=data.pose_ids,
        pose_mean=pose_mean,
        pose_cov=pose_cov,
        landmark_ids=np.asarray(ids, dtype=int),
        landmark_mean=np.asarray(x[3:]).reshape(L, 2),
        landmark_cov=np.array(
            [P[3 + 2 * a : 5 + 2 * a, 3 + 2 * a : 5 + 2 * a] for a in range(L)]
        ).reshape(L, 2, 2),
        final_cov=P,
        **fields,
    )


def run_textbook(data):
    """Return ``(pose means (K+1, 3), final mean, final covariance, landmark ids)``."""
    kind = data.sensor
    x = np.array(data.prior_mean, dtype=float)
    P = np.array(data.prior_cov, dtype=float)
    slot: dict[int, int] = {}
    poses = np.empty((data.num_poses, 3))
    for k in range(data.num_poses):
        if k:
            x, P = predict(x, P, data.odometry[k - 1], data.odometry_cov[k - 1])
        rows = range(*data.measurement_slice(k).indices(data.num_measurements))
        old = [i for i in rows if int(data.measurement_landmark[i]) in slot]
        new = [i for i in rows if int(data.measurement_landmark[i]) not in slot]
        if old:
            n = len(x)
            H = np.zeros((2 * len(old), n))
            nu = np.zeros(2 * len(old))
            R = np.zeros((2 * len(old), 2 * len(old)))
            for a, i in enumerate(old):
                j0 = slot[int(data.measurement_landmark[i])]
                z_hat, Hr, Hm = _observe(x, j0, kind)
                H[2 * a : 2 * a + 2, :3] = Hr
                H[2 * a : 2 * a + 2, j0 : j0 + 2] = Hm
                d = data.measurement_value[i] - z_hat
                if kind == "range-bearing":
                    d[0] = _wrap(d[0])
                nu[2 * a : 2 * a + 2] = d
                R[2 * a : 2 * a + 2, 2 * a : 2 * a + 2] = data.measurement_cov[i]
            S = H @ P @ H.T + R
            K = P @ H.T @ np.linalg.inv(S)
            x = x + K @ nu
            x[2] = _wrap(x[2])
            P = (np.eye(n) - K @ H) @ P
            P = 0.5 * (P + P.T)
        for i in new:
            n = len(x)
            m, Gx, Gz = _inverse(x[:3], data.measurement_value[i], kind)
            J = np.zeros((n + 2, n))
            J[:n, :n] = np.eye(n)
            J[n:, :3] = Gx
            Jz = np.zeros((n + 2, 2))
            Jz[n:, :] = Gz
            x = np.concatenate([x, m])
            P = J @ P @ J.T + Jz @ data.measurement_cov[i] @ Jz.T
            slot[int(data.measurement_landmark[i])] = n
        poses[k] = x[:3]
    ids = sorted(slot, key=slot.get)
    return poses, x, P, np.array(ids)
