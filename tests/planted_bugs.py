"""A dense textbook EKF-SLAM (the formulas of ``textbook_ekf``, written as a user would) with a
switch for each of ten classic implementation bugs, as outside filters for ``validate``:

prediction
    ``unrotated_q``: the odometry noise added in the robot's frame (``Q``, not ``G Q G^T``);
    ``identity_f``: the motion Jacobian without the heading's effect (``F = I``);
    ``stale_f``: the motion Jacobian evaluated at the predicted pose, not the previous one;
initialization
    ``no_sensor_term``: the new landmark's covariance without ``G_z R G_z^T``;
    ``no_cross``: the new landmark uncorrelated with the robot and the map;
    ``same_step``: landmarks first seen in one step placed from the step's *first* state, so
    that they get no cross-covariance with each other (eq. 2.19 as printed);
update
    ``stale_h``: the update's Jacobian evaluated at the previous step's pose;
    ``sign``: the innovation as predicted - measured (eq. 2.23 as printed);
    ``unwrapped``: the bearing innovation not wrapped to (-pi, pi] (range-bearing);
    ``no_r``: the innovation covariance without the measurement noise (``S = H P H^T``).

Known association; relative-position or range-bearing sensor.  Module-level factories, picklable
for Monte Carlo worker processes.
"""

from __future__ import annotations

import math

import numpy as np
from textbook_ekf import _inverse, _observe, _wrap, state_estimate

BUGS = {
    "unrotated_q": "prediction",
    "identity_f": "prediction",
    "stale_f": "prediction",
    "no_sensor_term": "initialization",
    "no_cross": "initialization",
    "same_step": "initialization",
    "stale_h": "update",
    "sign": "update",
    "unwrapped": "update",
    "no_r": "update",
}


def _predict(x, P, u, Q, bug):
    n = len(x)
    moved = np.array(x, dtype=float)
    c, s = math.cos(x[2]), math.sin(x[2])
    moved[:3] = [x[0] + c * u[0] - s * u[1], x[1] + s * u[0] + c * u[1], _wrap(x[2] + u[2])]
    at = moved if bug == "stale_f" else x
    c, s = math.cos(at[2]), math.sin(at[2])
    F = np.eye(n)
    if bug != "identity_f":
        F[0, 2] = -s * u[0] - c * u[1]
        F[1, 2] = c * u[0] - s * u[1]
    G = np.zeros((n, 3))
    G[:2, :2] = np.eye(2) if bug == "unrotated_q" else [[c, -s], [s, c]]
    G[2, 2] = 1.0
    return moved, F @ P @ F.T + G @ Q @ G.T


def run(data, bug: str | None = None, name: str = "textbook"):
    """The filter's estimate of ``data``, with ``bug`` (a key of :data:`BUGS`) or none."""
    kind = data.sensor
    x = np.array(data.prior_mean, dtype=float)
    P = np.array(data.prior_cov, dtype=float)
    slot: dict[int, int] = {}
    K1 = data.num_poses
    pose_mean, pose_cov = np.empty((K1, 3)), np.empty((K1, 3, 3))
    nis, dof = np.full(K1, np.nan), np.zeros(K1, dtype=int)
    previous = x[:3].copy()
    for k in range(K1):
        if k:
            previous = x[:3].copy()
            x, P = _predict(x, P, data.odometry[k - 1], data.odometry_cov[k - 1], bug)
        rows = range(*data.measurement_slice(k).indices(data.num_measurements))
        old = [i for i in rows if int(data.measurement_landmark[i]) in slot]
        new = [i for i in rows if int(data.measurement_landmark[i]) not in slot]
        if old:
            n, m = len(x), len(old)
            H, nu, R = np.zeros((2 * m, n)), np.zeros(2 * m), np.zeros((2 * m, 2 * m))
            for a, i in enumerate(old):
                j0 = slot[int(data.measurement_landmark[i])]
                z_hat, Hr, Hm = _observe(x, j0, kind)
                if bug == "stale_h":
                    stale = x.copy()
                    stale[:3] = previous
                    _, Hr, Hm = _observe(stale, j0, kind)
                H[2 * a : 2 * a + 2, :3], H[2 * a : 2 * a + 2, j0 : j0 + 2] = Hr, Hm
                d = data.measurement_value[i] - z_hat
                if bug == "sign":
                    d = -d
                if kind == "range-bearing" and bug != "unwrapped":
                    d[0] = _wrap(d[0])
                nu[2 * a : 2 * a + 2] = d
                R[2 * a : 2 * a + 2, 2 * a : 2 * a + 2] = data.measurement_cov[i]
                if bug == "no_r":
                    R[2 * a : 2 * a + 2, 2 * a : 2 * a + 2] = 0.0
            S = H @ P @ H.T + R
            gain = P @ H.T @ np.linalg.inv(S)
            x = x + gain @ nu
            x[2] = _wrap(x[2])
            IKH = np.eye(n) - gain @ H
            P = IKH @ P @ IKH.T + gain @ R @ gain.T
            P = 0.5 * (P + P.T)
            nis[k], dof[k] = float(nu @ np.linalg.solve(S, nu)), 2 * m
        base_x = x.copy()
        for i in new:
            n = len(x)
            pose = base_x[:3] if bug == "same_step" else x[:3]
            mean, Gx, Gz = _inverse(pose, data.measurement_value[i], kind)
            J = np.zeros((n + 2, n))
            J[:n, :n], J[n:, :3] = np.eye(n), Gx
            Jz = np.zeros((n + 2, 2))
            Jz[n:] = Gz
            R_i = data.measurement_cov[i]
            P_new = J @ P @ J.T + (0 if bug == "no_sensor_term" else Jz @ R_i @ Jz.T)
            if bug == "no_cross":
                P_new[:n, n:] = 0.0
                P_new[n:, :n] = 0.0
            if bug == "same_step" and n > len(base_x):
                # placed from the step's first state: no correlation with the step's earlier
                # new landmarks (their rows are beyond base_P)
                P_new[len(base_x) : n, n:] = 0.0
                P_new[n:, len(base_x) : n] = 0.0
            x, P = np.concatenate([x, mean]), P_new
            slot[int(data.measurement_landmark[i])] = n
        pose_mean[k], pose_cov[k] = x[:3], P[:3, :3]
    ids = sorted(slot, key=slot.get)
    return state_estimate(data, name, pose_mean, pose_cov, ids, x, P, nis=nis, nis_dof=dof)


def correct(data):
    return run(data, None, "textbook")


def _factory(bug):
    def estimate(data):
        return run(data, bug, bug)

    estimate.__name__ = estimate.__qualname__ = bug
    return estimate


# module-level factories by bug name (picklable)
unrotated_q = _factory("unrotated_q")
identity_f = _factory("identity_f")
stale_f = _factory("stale_f")
no_sensor_term = _factory("no_sensor_term")
no_cross = _factory("no_cross")
same_step = _factory("same_step")
stale_h = _factory("stale_h")
sign = _factory("sign")
unwrapped = _factory("unwrapped")
no_r = _factory("no_r")
