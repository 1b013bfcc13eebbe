"""The EKF-SLAM stages of Wang (2004) sec. 2.2: initialize, predict, update.

Each stage changes the :class:`~dbnslam.ekf.state.EKFState` in place (that is the filter) and
returns what it computed, with the dissertation's symbols.  Data association, the third
stage, is in :mod:`dbnslam.ekf.association`.

Costs, with ``n`` the state size: :func:`predict` touches only the robot rows and columns,
``O(n)``; :func:`initialize` adds two rows and columns, ``O(n)``; :func:`update` works on the
non-zero columns of ``grad h`` (robot and observed landmarks) and ends in one rank-``2p``
covariance update, ``O(n^2 p)`` for ``p`` measurements; no ``n x n x n`` product anywhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from .. import checks, models, spatial
from ..errors import (
    EKFError,
    EKFOptionError,
    InvalidArgument,
    InvalidType,
    ModelError,
)
from ..numerics import mahalanobis2, pinv_symmetric, wrapped_difference
from ..propagation import unscented_transform
from .sightings import measurement_jacobian, sightings_layout
from .state import ROBOT, EKFState

__all__ = [
    "COVARIANCE_FORMS",
    "PROPAGATIONS",
    "Initialization",
    "Prediction",
    "Update",
    "initialize",
    "predict",
    "individual_d2",
    "update",
]

PROPAGATIONS = ("first-order", "unscented")
COVARIANCE_FORMS = ("cholesky", "joseph")


def _check_propagation(propagation: str) -> None:
    if propagation not in PROPAGATIONS:
        raise EKFOptionError(f"unknown propagation {propagation!r}; choose from {PROPAGATIONS}")


def _block_diagonal(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``blkdiag(A, B)`` (``scipy.linalg.block_diag``'s numbers at a fifth of its cost)."""
    a, b = len(A), len(B)
    out = np.zeros((a + b, a + b))
    out[:a, :a], out[a:, a:] = A, B
    return out


def _regression(cross_r: np.ndarray, P_rr: np.ndarray) -> np.ndarray:
    """Statistical linearization ``Cov(y, x_r) P_rr^+`` (the unscented stand-in for a Jacobian)."""
    return cross_r @ pinv_symmetric(P_rr)


# -------------------------------------------------------------------------- prediction


@dataclass(frozen=True)
class Prediction:
    """What :func:`predict` computed: ``F = grad1(+)`` and ``G = grad2(+)`` (2.22) at the old
    pose (for the unscented option ``F`` is the statistical linearization and ``G`` is None),
    and the predicted pose mean and covariance."""

    F: np.ndarray
    G: np.ndarray | None
    pose_mean: np.ndarray
    pose_cov: np.ndarray


def predict(state: EKFState, u, Q, propagation: str = "first-order") -> Prediction:
    """Prediction stage, eqs. (2.20)-(2.22): move the robot by odometry ``u`` ``(3,)``
    ``[dx, dy, dtheta]`` (frame of the previous pose) with noise covariance ``Q`` ``(3, 3)``.

    Only the robot's rows and columns change: ``x_r <- x_r (+) u`` (2.21),
    ``P_rr <- F P_rr F^T + G Q G^T`` and ``P_rm <- F P_rm`` (2.22).  ``O(n)``.

    Raises :class:`~dbnslam.errors.InvalidArgument` for a ``u`` or ``Q`` of the wrong shape
    (for instance the vector ``np.diag(Q)``), not finite, or a ``Q`` that is not a covariance.
    """
    _check_propagation(propagation)
    u = checks.vector(u, 3, "u", "predict")
    Q = checks.covariance(Q, 3, "Q", "predict")
    return _predict(state, u, Q, propagation)


def _predict(state: EKFState, u, Q, propagation: str, jacobians=None) -> Prediction:
    """:func:`predict` without the argument checks (the run checked the dataset once).

    ``jacobians``: ``(F, G)`` evaluated elsewhere than at the estimate (the variants of
    :mod:`dbnslam.ekf.linearization`); the mean is always ``x_r (+) u``.  Only the robot's rows
    are read: ``P`` as stored (:attr:`EKFState.storage`)."""
    x, P = state.mean, state.storage
    x_r = x[ROBOT].copy()
    if propagation == "first-order":
        # (2.21) and grad1(+), grad2(+) at (x_{k-1}, u_k)
        x[ROBOT], F, G = models.motion_linearization(x_r, u)
        if jacobians is not None:
            F, G = jacobians
        P_rr = F @ P[ROBOT, ROBOT] @ F.T + G @ Q @ G.T  # (2.22), top-left block
    else:
        joint = _block_diagonal(P[ROBOT, ROBOT], Q)
        out = unscented_transform(spatial.COMPOUND, np.concatenate([x_r, u]), joint)
        F, G = _regression(out.cross[:, :3], P[ROBOT, ROBOT]), None
        x[ROBOT], P_rr = out.mean, out.cov
    P[ROBOT, 3:] = F @ P[ROBOT, 3:]  # (2.22): Sigma_{x1 m} = grad1(+) Sigma_{x0 m}
    P[3:, ROBOT] = P[ROBOT, 3:].T
    P[ROBOT, ROBOT] = 0.5 * (P_rr + P_rr.T)
    return Prediction(F, G, x[ROBOT].copy(), P[ROBOT, ROBOT].copy())


# ---------------------------------------------------------------------- initialization


@dataclass(frozen=True)
class Initialization:
    """What :func:`initialize` computed for one new landmark: its id, first state row, mean
    ``(+)(x_r, z)`` (2.18), and the Jacobians ``G_x = grad1(+)``, ``G_z = grad2(+)`` of (2.19)
    (statistical linearizations for the unscented option)."""

    landmark: int
    start: int
    mean: np.ndarray
    G_x: np.ndarray
    G_z: np.ndarray | None


def _inverse_relationship(sensor: models.Sensor) -> spatial.Relationship:
    return spatial.Relationship(
        f"{sensor.kind} inverse", sensor.inverse, sensor.inverse_jacobians, (3, 2), 2, (), (2,)
    )


def initialize(
    state: EKFState,
    sensor: models.Sensor,
    z,
    R,
    landmark: int,
    propagation: str = "first-order",
) -> Initialization:
    """Initialization stage, eqs. (2.16)-(2.19): add landmark ``landmark`` seen as ``z`` (``R``).

    The new mean is ``g(x_r, z)`` (for the dissertation's sensor ``(+)(x_r, z)``, 2.18).  Its
    covariance rows are ``G_x P_{r,:}`` against the robot and *every* landmark already in the
    state, and ``G_x P_rr G_x^T + G_z R G_z^T`` on the diagonal (2.19).

    Note on (2.19): the excerpt prints 0 for ``Sigma_{m1 m2}`` between two landmarks added in
    the same step.  That holds only when ``Sigma_xx = 0``; the correct block is
    ``G_x1 Sigma_xx G_x2^T``.  Adding same-step landmarks one after the other with the
    general rows above gives exactly that block.

    ``z`` is ``(2,)`` in the sensor's components, ``R`` its ``(2, 2)`` covariance; a wrong shape
    or a matrix that is not a covariance raises :class:`~dbnslam.errors.InvalidArgument`.
    """
    _check_propagation(propagation)
    z = checks.vector(z, 2, "z", "initialize")
    R = checks.covariance(R, 2, "R", "initialize")
    return _initialize(state, sensor, z, R, landmark, propagation)


def _initialize(
    state, sensor, z, R, landmark: int, propagation: str, jacobian_at=None
) -> Initialization:
    """:func:`initialize` without the argument checks; ``jacobian_at`` = ``(pose, z)`` where
    the Jacobians of (2.19) are evaluated instead of the estimate (the ideal EKF)."""
    if landmark in state:
        raise EKFError(f"landmark {landmark} is in the state already")
    x, P = state.mean, state.storage  # the robot's rows are read, new rows written
    x_r, P_rr = x[ROBOT].copy(), P[ROBOT, ROBOT]
    try:
        if propagation == "first-order":
            m = sensor.inverse(x_r, z)  # (2.18)
            G_x, G_z = sensor.inverse_jacobians(*((x_r, z) if jacobian_at is None else jacobian_at))
            P_mm = G_x @ P_rr @ G_x.T + G_z @ R @ G_z.T  # (2.19), diagonal block
        else:
            joint = _block_diagonal(P_rr, R)
            out = unscented_transform(
                _inverse_relationship(sensor), np.concatenate([x_r, z]), joint
            )
            m, P_mm = out.mean, out.cov
            G_x, G_z = _regression(out.cross[:, :3], P_rr), None
    except ModelError as exc:
        raise EKFError(f"landmark {landmark}: {exc}") from None
    cross = G_x @ P[ROBOT, :]  # (2.19), off-diagonal: against the robot and every landmark
    start = state.append_landmark(landmark)
    x, P = state.mean, state.storage  # the buffer may have grown
    n = start
    x[start : start + 2] = m
    P[start : start + 2, :n] = cross
    P[:n, start : start + 2] = cross.T
    P[start : start + 2, start : start + 2] = 0.5 * (P_mm + P_mm.T)
    return Initialization(landmark, start, np.array(m), G_x, G_z)


# ------------------------------------------------------------------------------ update


@dataclass(frozen=True)
class Update:
    """What :func:`update` computed (eqs. 2.23-2.29) for ``p`` measurements.

    With ``d`` the sensor's measurement dimension (2, or 1 for ranges): ``innovation``
    ``(dp,)`` measured minus predicted, ``S`` ``(dp, dp)`` innovation covariance, ``K``
    ``(n, dp)`` gain, ``nis`` the normalized innovation squared ``nu^T S^-1 nu`` with
    ``dof = dp`` degrees of freedom, ``predicted`` ``(p, d)`` the predicted measurements,
    ``columns`` the state rows where ``grad h`` is non-zero and ``H`` ``(dp, c)`` ``grad h``
    restricted to them.
    """

    innovation: np.ndarray
    S: np.ndarray
    K: np.ndarray
    nis: float
    dof: int
    predicted: np.ndarray
    columns: np.ndarray
    H: np.ndarray | None = None


def update(
    state: EKFState,
    sensor: models.Sensor,
    z,
    R,
    landmarks,
    form: str = "cholesky",
) -> Update:
    """Update stage, eqs. (2.23)-(2.29), with ``p`` measurements of landmarks in the state.

    ``z`` is ``(p, d)``, ``R`` ``(p, d, d)`` (``d = sensor.dim``: 2, or 1 for ranges),
    ``landmarks`` ``(p,)`` ids.  The innovation is
    ``nu = z - h(x)``, *measured minus predicted* (the excerpt's (2.23) prints the reverse,
    which would move the mean the wrong way), ``S = grad h P grad h^T + R`` (2.24),
    ``K = P grad h^T S^-1`` (2.29), ``x <- x + K nu`` (2.27).

    The covariance (2.28) is updated in ``form``:

    ``"cholesky"`` (default)
        ``P - V V^T`` with ``W = P grad h^T``, ``S = L L^T`` and ``V = W L^-T``: the Joseph
        form with the optimal gain written in its Cholesky factor (with ``K = V L^-1`` and
        ``W = V L^T`` every term of ``P - K W^T - W K^T + K S K^T`` is ``V V^T``).  It subtracts
        a positive semi-definite rank-``2p`` term, stays exactly symmetric, and is applied in
        place in one BLAS pass (:meth:`EKFState.subtract_outer`).
    ``"joseph"``
        ``(I - K grad h) P (I - K grad h)^T + K R K^T`` evaluated literally on the non-zero
        columns of ``grad h`` as ``P - K W^T - W K^T + K S K^T`` (first-order insensitive to
        errors in ``K``), added as an exactly symmetric increment; a slower reference.
    """
    if form not in COVARIANCE_FORMS:
        raise EKFOptionError(f"unknown covariance form {form!r}; choose from {COVARIANCE_FORMS}")
    landmarks, d = list(landmarks), sensor.dim
    try:
        z = np.asarray(z, dtype=float)
    except (TypeError, ValueError):
        raise InvalidType(f"update: z must be (p, {d}) numbers") from None
    z = z.reshape(1, d) if z.shape == (d,) else z
    if z.ndim != 2 or z.shape != (len(landmarks), d) or not np.all(np.isfinite(z)):
        raise InvalidArgument(
            f"update: z must be finite with shape ({len(landmarks)}, {d}) for {len(landmarks)} "
            f"landmarks, got shape {z.shape}"
        )
    R = checks.covariances(R, d, "R", "update")
    if len(R) != len(landmarks):
        raise InvalidArgument(f"update: {len(R)} covariances R for {len(landmarks)} landmarks")
    if missing := [j for j in landmarks if j not in state]:
        raise EKFError(f"update: landmarks {missing[:5]} are not in the state; initialize them")
    return _update(state, sensor, z, R, landmarks, form)


def _gain(state, sensor, z, R, landmarks, mean=None, at=None, nullspace=None, layout=None):
    """``(z_hat, columns, H, nu, S, W, L_inv)`` of one linearization: (2.23), (2.24), and
    ``W = P grad h^T``, ``S = L L^T`` (``layout``: see :func:`measurement_jacobian`)."""
    lay = sightings_layout(state, landmarks) if layout is None else layout
    try:
        z_hat, cols, H = measurement_jacobian(state, sensor, landmarks, mean, at, nullspace, lay)
    except ModelError as exc:
        raise EKFError(f"landmarks {list(landmarks)}: {exc}") from None
    nu = sensor.residual(z, z_hat).ravel()  # (2.23), measured - predicted
    W = state.columns(cols) @ H.T  # P grad h^T, (n, 2p), from the non-zero columns only
    S = H @ W[cols]  # (2.24): grad h P grad h^T + R
    d, p = sensor.dim, len(R)
    S.reshape(p, d, p, d)[lay.each, :, lay.each, :] += R  # measurement i's block, + R_i
    S = 0.5 * (S + S.T)
    if not math.isfinite(nu.sum() + S.sum()) and not (
        np.isfinite(nu).all() and np.isfinite(S).all()
    ):  # (the sum is the fast test: finite entries, unless it overflowed)
        what = "innovation" if not np.all(np.isfinite(nu)) else "innovation covariance"
        raise EKFError(f"the {what} of landmarks {list(landmarks)} is not finite")
    L, info = lapack.dpotrf(S, lower=1, clean=1)  # S = L L^T (LAPACK's Cholesky, as numpy's)
    if info != 0:
        raise EKFError(
            f"innovation covariance of landmarks {list(landmarks)} is not positive "
            f"definite (eigenvalues {np.linalg.eigvalsh(S).round(12).tolist()})"
        )
    L_inv, _ = lapack.dtrtri(L, lower=1)  # L^-1: 2p x 2p, small, triangular
    return z_hat, cols, H, nu, S, W, L_inv


def _update(
    state,
    sensor,
    z,
    R,
    landmarks,
    form: str,
    at=None,
    iterations: int = 1,
    tol: float = 1e-10,
    nullspace=None,
) -> Update:
    """:func:`update` without the argument checks.

    ``at``: where ``grad h`` is evaluated (see :func:`measurement_jacobian`).  ``iterations >
    1``: the iterated update of Bell & Cathey (1993), Gauss-Newton on the measurement:
    ``x_{i+1} = x + K_i (z - h(x_i) - grad h_i (x - x_i))`` with ``K_i`` at ``x_i``, until the
    step is below ``tol``; the covariance is updated with the last ``K_i`` (the Joseph form at
    the last iterate).  One iteration is the dissertation's update."""
    layout = sightings_layout(state, landmarks)
    z_hat, cols, H, nu, S, W, L_inv = _gain(
        state, sensor, z, R, landmarks, at=at, nullspace=nullspace, layout=layout
    )
    x = state.mean
    y = L_inv @ nu  # the NIS is that of the prior innovation, whatever the iterations
    nis, record = float(y @ y), (nu, S, z_hat, cols, H)
    if iterations > 1:
        prior = x.copy()
        iterate = prior + W @ (L_inv.T @ y)
        for _ in range(iterations - 1):
            iterate[2] = spatial.wrap_angle(iterate[2])
            _, cols, H, nu_i, S, W, L_inv = _gain(
                state, sensor, z, R, landmarks, mean=iterate, layout=layout
            )
            delta = wrapped_difference(prior[cols], iterate[cols], (2,))  # x - x_i
            new = prior + W @ (L_inv.T @ (L_inv @ (nu_i - H @ delta)))
            step = float(np.max(np.abs(wrapped_difference(new, iterate, (2,)))))
            iterate = new
            if step < tol:
                break
        x[:] = iterate
    V = W @ L_inv.T  # W L^-T
    K = V @ L_inv  # (2.29): W S^-1 = P grad h^T S^-1
    if iterations <= 1:
        x += K @ nu  # (2.27)
    x[2] = spatial.wrap_angle(x[2])
    if form == "cholesky":
        state.subtract_outer(V)  # (2.28) as P - W S^-1 W^T = P - V V^T
    else:
        A = K @ (0.5 * (S @ K.T) - W.T)  # A + A^T = K S K^T - K W^T - W K^T
        state.cov[:] += A + A.T
    nu, S, z_hat, cols, H = record
    return Update(nu, S, K, nis, len(nu), z_hat, cols, H)


def individual_d2(out: Update) -> np.ndarray:
    """``(p,)`` squared Mahalanobis distance of each measurement alone, from an update's
    innovation and the ``d x d`` diagonal blocks of its ``S`` (individual compatibility)."""
    p = len(out.predicted)
    d = len(out.innovation) // p
    nu = out.innovation.reshape(p, d)
    if d == 1:  # ranges: nu^2 / S_ii (S is positive definite: the update factored it)
        return nu[:, 0] ** 2 / np.diagonal(out.S)
    if d == 2:  # closed form of the 2x2 blocks (mahalanobis2's, without its generic checks)
        diagonal = np.diagonal(out.S)
        a, b, c = diagonal[0::2], np.diagonal(out.S, 1)[0::2], diagonal[1::2]
        det = a * c - b * b
        if (det > 0).all():  # blocks of a positive definite S, unless rounding says otherwise
            e0, e1 = nu[:, 0], nu[:, 1]
            return (c * e0**2 - 2 * b * e0 * e1 + a * e1**2) / det
    blocks = out.S.reshape(p, d, p, d)[np.arange(p), :, np.arange(p), :]
    return mahalanobis2(nu, blocks)
