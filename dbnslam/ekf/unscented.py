"""The unscented update of UKF-SLAM (the ``ukf`` variant), beside the EKF's stages."""

from __future__ import annotations

import numpy as np

from .. import spatial
from ..errors import EKFError, ModelError, SpatialError
from ..numerics import pinv_symmetric
from ..propagation import unscented_transform
from .stages import Update

__all__ = ["unscented_update"]


def unscented_update(state, sensor, z, R, landmarks) -> Update:
    """The unscented update of UKF-SLAM, keeping the ``O(n^2)`` cost: sigma points over the
    robot and the landmarks involved only (Martinez-Cantin & Castellanos, "Unscented SLAM for
    large-scale outdoor environments", IROS 2005), with the measurement's cross-covariance to
    the rest of the state by the regression through them.

    With ``s`` the robot and involved landmark rows: ``z_hat``, ``P_zz`` and ``P_sz`` from the
    unscented transform of ``h`` over ``N(x_s, P_ss)`` (:func:`dbnslam.propagation.
    propagate_unscented`); ``S = P_zz + R``; ``W = P_{:,s} P_ss^-1 P_sz`` (exactly ``P_sz`` on
    the rows ``s``); then the gain, mean and covariance of :func:`update` with this ``W``: one
    rank-``dp`` covariance update.  It cannot equal the smoother on noise-free data (the
    sigma-point mean of a nonlinear ``h`` is not ``h`` of the mean, and ``P_zz`` is not
    ``grad h P grad h^T``); on a measurement linear in the state it is the EKF's update."""
    starts = np.array([state.landmark_start(j) for j in landmarks], dtype=int)
    first: dict[int, int] = {}
    where = np.array([first.setdefault(s, len(first)) for s in starts.tolist()])
    uniq = np.array(list(first), dtype=int)
    cols = np.concatenate([np.arange(3), (uniq[:, None] + np.arange(2)).ravel()])
    d, p = sensor.dim, len(landmarks)
    angles = tuple(d * i + a for i in range(p) for a in sensor.angle_components)

    def h(pose, maps):
        m = maps.reshape(maps.shape[:-1] + (len(uniq), 2))[..., where, :]
        return sensor.predict(pose[..., None, :], m).reshape(maps.shape[:-1] + (d * p,))

    rel = spatial.Relationship(
        f"{sensor.kind} over {p} landmarks", h, None, (3, 2 * len(uniq)), d * p, angles, (2,)
    )
    x, P = state.mean, state.cov
    P_ss = P[np.ix_(cols, cols)]
    try:
        out = unscented_transform(rel, x[cols], P_ss)
    except (ModelError, SpatialError) as exc:
        raise EKFError(f"landmarks {list(landmarks)}: {exc}") from None
    z_hat = out.mean.reshape(p, d)
    nu = sensor.residual(z, z_hat).ravel()
    S = out.cov.copy()
    for i, R_i in enumerate(R):
        S[d * i : d * i + d, d * i : d * i + d] += R_i
    S = 0.5 * (S + S.T)
    P_sz = out.cross.T  # Cov(x_s, z), (c, dp)
    # the regression through the sigma-point rows; a pseudo-inverse because P_ss is singular
    # where the prior anchors the robot (covariance zero)
    regression = pinv_symmetric(P_ss) @ P_sz  # (c, dp)
    W = P[:, cols] @ regression
    try:
        L = np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        raise EKFError(
            f"unscented innovation covariance of landmarks {list(landmarks)} is not positive "
            "definite"
        ) from None
    L_inv = np.linalg.inv(L)
    V = W @ L_inv.T
    K = V @ L_inv
    y = L_inv @ nu
    x += K @ nu
    x[2] = spatial.wrap_angle(x[2])
    state.subtract_outer(V)
    return Update(nu, S, K, float(y @ y), len(nu), z_hat, cols, regression.T)
