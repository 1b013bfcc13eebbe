"""The right-invariant EKF-SLAM of Barrau & Bonnabel, written in the global coordinates of every
other estimate (the ``invariant-ekf`` variant).

Barrau & Bonnabel ("An EKF-SLAM algorithm with consistency properties", arXiv:1510.06263,
2015) put the robot's rotation ``R``, its position ``x`` and the landmarks ``p_i`` into one
element of the group ``SE_{1+L}(2)`` and track the *right-invariant* error
``eta = X_hat X^-1 = (R_hat R^T, x_hat - R_hat R^T x, p_hat_i - R_hat R^T p_i)``.  To first
order ``eta = exp(xi)`` with (in this toolkit's ``[x, y, theta]`` order)

    xi_theta = dtheta,   xi_x = dx - dtheta J x_hat,   xi_i = dp_i - dtheta J p_hat_i,

a linear change of variables ``xi = T(x_hat) d`` of the global additive error ``d = x_hat - x``
(``J`` the rotation by +90 degrees).  In ``xi`` the filter's equations are those of the EKF with

* prediction ``xi <- xi + Ad w``: the error Jacobian is the identity, because the
  odometry multiplies the group element on the right and the error is right-invariant (the
  adjoint ``Ad`` of the new mean carries the noise into every component: a turn of the robot
  turns its view of every landmark);
* update with ``H_xi = dh/dy R_hat^T [0, I, -I]`` (heading, robot position, landmark): its
  kernel, the global rotation ``(1, 0, 0)`` and translation ``(0, e, e)``, does not depend on
  the estimate - the unobservable directions are those of the true system, which is what makes
  the filter consistent (their main result);
* the correction applied on the group, ``X_hat <- exp(K nu) X_hat``.

Reported in global coordinates (``P = T^-1 P_xi T^-T`` at the current estimate), the
prediction, the gain, the NIS and the landmark initialization are exactly the standard EKF's
(``T_{k+1}^-1 T_k`` *is* the compounding Jacobian ``grad1(+)``, eq. 2.22, and ``H_xi T`` is
``grad h``, eq. 2.26).  What differs is the update's last step (:func:`update`, :func:`retract`):
the mean moves along the group's exponential, and the covariance is carried from the error
coordinates of the prior estimate to those of the new one, ``P <- A P A^T`` with
``A = T(x_plus)^-1 T(x_minus)``: the identity plus a heading column ``J (p_plus - p_minus)`` in
every position block, a symmetric rank-2 change of ``P`` that :func:`update` folds into the
update's own in-place pass (``O(n^2)``, at the cost of the standard update).  On
noise-free data the correction is zero, ``A = I``, and the filter is the smoother of the same
DBN, as the standard EKF is.
"""

from __future__ import annotations

import numpy as np

from .. import spatial
from .stages import Update, _gain, _update
from .state import EKFState

__all__ = ["retract", "update"]


_J = np.array([[0.0, -1.0], [1.0, 0.0]])


def _left_jacobian(omega: float) -> np.ndarray:
    """``V(omega)``: the translation part of SE(2)'s exponential, ``exp(omega, v) = (R(omega),
    V(omega) v)``, with its series near zero."""
    if abs(omega) < 1e-6:
        s, c = 1.0 - omega**2 / 6.0, omega / 2.0 - omega**3 / 24.0
    else:
        s, c = np.sin(omega) / omega, (1.0 - np.cos(omega)) / omega
    return np.array([[s, -c], [c, s]])


def _group_step(
    prior_mean: np.ndarray, correction: np.ndarray, headings=()
) -> tuple[np.ndarray, np.ndarray]:
    """The mean ``exp(T(prior) correction) X(prior)`` ``(n,)`` and the heading column ``c``
    ``(n,)`` of ``A = T(new)^-1 T(prior) = I + c e_theta^T``.  ``headings``: the first rows of
    the blocks that hold ``[heading, 0]`` (pose clones, :mod:`.cloning`): an angle's error has
    no position coupling, so it moves by its own correction and its ``c`` entries are zero."""
    n = len(prior_mean)
    blocks = np.arange(3, n).reshape(-1, 2)
    if len(headings):
        blocks = blocks[~np.isin(blocks[:, 0], headings)]
    positions = np.vstack([np.arange(2)[None], blocks])  # (1 + L, 2): robot, then points
    omega = float(correction[2])
    before = prior_mean[positions]  # (1 + L, 2): robot position, then every landmark
    v = correction[positions] - omega * before @ _J.T  # xi = T(x_minus) d
    R, V = spatial.rotation(omega), _left_jacobian(omega)
    after = before @ R.T + v @ V.T  # exp(xi) applied on the left
    mean = prior_mean.copy()
    mean[positions] = after
    mean[2] = spatial.wrap_angle(prior_mean[2] + omega)
    for r in headings:  # an angle of a pose clone, beside a zero nothing touches
        mean[r] = spatial.wrap_angle(prior_mean[r] + correction[r])
    c = np.zeros(n)
    c[positions] = (after - before) @ _J.T
    return mean, c


def _headings(state: EKFState) -> list[int]:
    """The first rows of the state's heading-clone blocks (``state.heading_ids``)."""
    return sorted(state.landmark_start(j) for j in state.heading_ids)


def retract(state: EKFState, prior_mean: np.ndarray, correction: np.ndarray) -> None:
    """Finish an update of the right-invariant EKF in place (module docstring).

    ``state`` holds the standard update's result: covariance ``(I - K grad h) P`` in global
    coordinates about ``prior_mean`` ``(n,)`` (the mean before the update), and
    ``correction = K nu`` ``(n,)``, the additive step.  The mean becomes
    ``exp(T(prior_mean) correction) X(prior_mean)`` and the covariance ``A P A^T`` with
    ``A = T(new)^-1 T(prior_mean)``.
    """
    state.mean[:], c = _group_step(prior_mean, correction, _headings(state))
    P = state.cov
    s = P[:, 2] + 0.5 * P[2, 2] * c  # A P A^T = P + c s^T + s c^T
    state.add_symmetric(c, s)


def update(state: EKFState, sensor, z, R, landmarks, form: str = "cholesky") -> Update:
    """The right-invariant EKF's update (eqs. 2.23-2.29 in the error coordinates, module
    docstring), in place; returns what :func:`~dbnslam.ekf.stages.update` returns.

    In the Cholesky form the covariance update and the transport are one pass over ``P``:
    ``A (P - V V^T) A^T = P - V V^T + c s^T + s c^T`` with ``s`` the heading column of
    ``P - V V^T`` (plus ``c`` times half its diagonal entry), known before ``P`` changes.  The
    Joseph form runs the standard update, then :func:`retract`.
    """
    if form != "cholesky":
        prior = state.mean.copy()
        out = _update(state, sensor, z, R, landmarks, form)
        retract(state, prior, out.K @ out.innovation)
        return out
    z_hat, cols, H, nu, S, W, L_inv = _gain(state, sensor, z, R, landmarks)
    y = L_inv @ nu
    V = W @ L_inv.T  # W L^-T: (2.28) is P - V V^T
    K = V @ L_inv  # (2.29)
    state.mean[:], c = _group_step(state.mean, K @ nu, _headings(state))
    theta = state.storage[2] - V @ V[2]  # heading column of P - V V^T (its row: P symmetric)
    s = theta + 0.5 * theta[2] * c
    state.add_outer(np.column_stack([-V, c, s]), np.column_stack([V, s, c]))
    return Update(nu, S, K, float(y @ y), len(nu), z_hat, cols, H)
