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
``grad h``, eq. 2.26).  What differs is the update's last step, done here by :func:`retract`:
the mean moves along the group's exponential, and the covariance is carried from the error
coordinates of the prior estimate to those of the new one, ``P <- A P A^T`` with
``A = T(x_plus)^-1 T(x_minus)``: the identity plus a heading column ``J (p_plus - p_minus)`` in
every position block, a symmetric rank-2 change of ``P`` (``O(n^2)``, like the update).  On
noise-free data the correction is zero, ``A = I``, and the filter is the smoother of the same
DBN, as the standard EKF is.
"""

from __future__ import annotations

import numpy as np

from .. import spatial
from .state import EKFState

__all__ = ["ERRORS", "retract"]

#: The error the filter linearizes: ``"additive"`` (the dissertation's EKF, ``x = x_hat + d``)
#: or ``"right-invariant"`` (Barrau & Bonnabel 2015).
ERRORS = ("additive", "right-invariant")

_J = np.array([[0.0, -1.0], [1.0, 0.0]])


def _left_jacobian(omega: float) -> np.ndarray:
    """``V(omega)``: the translation part of SE(2)'s exponential, ``exp(omega, v) = (R(omega),
    V(omega) v)``, with its series near zero."""
    if abs(omega) < 1e-6:
        s, c = 1.0 - omega**2 / 6.0, omega / 2.0 - omega**3 / 24.0
    else:
        s, c = np.sin(omega) / omega, (1.0 - np.cos(omega)) / omega
    return np.array([[s, -c], [c, s]])


def retract(state: EKFState, prior_mean: np.ndarray, correction: np.ndarray) -> None:
    """Finish an update of the right-invariant EKF in place (module docstring).

    ``state`` holds the standard update's result: covariance ``(I - K grad h) P`` in global
    coordinates about ``prior_mean`` ``(n,)`` (the mean before the update), and
    ``correction = K nu`` ``(n,)``, the additive step.  The mean becomes
    ``exp(T(prior_mean) correction) X(prior_mean)`` and the covariance ``A P A^T`` with
    ``A = T(new)^-1 T(prior_mean)``.
    """
    n = state.size
    positions = np.concatenate([np.arange(2), np.arange(3, n)]).reshape(-1, 2)  # (1 + L, 2)
    omega = float(correction[2])
    before = prior_mean[positions]  # (1 + L, 2): robot position, then every landmark
    v = correction[positions] - omega * before @ _J.T  # xi = T(x_minus) d
    R, V = spatial.rotation(omega), _left_jacobian(omega)
    after = before @ R.T + v @ V.T  # exp(xi) applied on the left
    x = state.mean
    x[positions] = after
    x[2] = spatial.wrap_angle(prior_mean[2] + omega)
    c = np.zeros(n)
    c[positions] = (after - before) @ _J.T  # A = I + c e_theta^T
    P = state.cov
    s = P[:, 2] + 0.5 * P[2, 2] * c  # A P A^T = P + c s^T + s c^T
    state.add_symmetric(c, s)
