"""How good could any filter be: the information bound of the filtering problem, per step.

The posterior Cramér-Rao bound conditional on the true trajectory (Tichavský, Muravchik &
Nehorai 1998; the map is part of the state): at step ``k`` the inverse of the Fisher
information of ``p(x_k, map | z_1..k)`` with every derivative taken at the true states.  No
unbiased estimator's error covariance over ``(x_k, map)`` is below it.

The DBN's densities make that information a sum of Gaussian terms:

* motion ``x_k = x_{k-1} (+) (u_k + v_k)``: for a fixed ``x_{k-1}`` the map ``v -> x_k`` is a
  rigid motion of the plane (Jacobian determinant 1), so ``p(x_k | x_{k-1})`` is the Gaussian
  ``N(v(x_{k-1}, x_k); 0, Q_k)`` exactly, its derivatives taken at the true pair, i.e. at the
  true control ``u_k + v_k = (-)x_{k-1} (+) x_k``;
* sightings ``z = h(x_k, m) + w``, additive Gaussian.

The landmarks are static, so the process noise of the joint state is singular and Tichavský's
information recursion (which inverts it) does not apply as printed.  The covariance form
does: the EKF's recursion (eqs. 2.16-2.29) with every Jacobian at the truth (``F``, ``G`` at
the true pose and true control, ``H`` at the true pose and landmark, a landmark's first sighting
placed by the inverse model's Jacobians at the true measurement, which is the information
update from a landmark of zero prior information, since ``z`` and ``m`` have the same
dimension).  By the matrix inversion lemma each predict-update pair is the information
recursion ``J_k = (F J_{k-1}^-1 F^T + G Q G^T)^-1 + sum H^T R^-1 H``.  Equivalently, the
bound at step ``k`` is the ``(x_k, map)`` marginal of the inverse of the batch information
of steps ``0..k`` at the truth; the tests check both (GTSAM's ``Marginals`` at the truth, and a
Kalman filter on a linear-Gaussian world).

It needs what makes it exist: the true states (a simulated world), additive Gaussian noise of
known covariance (the simulator's), and every measurement from a known landmark (no clutter).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import models, spatial
from .datasets import UNKNOWN, Dataset
from .errors import DbnslamError
from .joint import JointGaussian

__all__ = [
    "BoundError",
    "FilteringBound",
    "SmoothingBound",
    "check_bound_exists",
    "filtering_bound",
]


class BoundError(DbnslamError, ValueError):
    """A dataset for which the information bound does not exist or is not provided."""


@dataclass(frozen=True)
class FilteringBound:
    """The conditional PCRB of the filtering problem of one dataset.

    ``pose_cov`` ``(K + 1, 3, 3)``: the bound on the pose at every step (m^2, rad^2; global
    frame, as every covariance of the toolkit); ``landmark_ids`` ``(n,)`` in order of first
    sighting; ``final``: the bound over ``(x_K, map)`` at the last step, its mean the truth;
    ``information``: see :func:`filtering_bound`; ``trace_xy`` ``(K + 1,)``: the trace of the
    position block (m^2)."""

    dataset: str
    pose_cov: np.ndarray
    landmark_ids: np.ndarray
    final: JointGaussian
    information: np.ndarray | None = None

    @property
    def trace_xy(self) -> np.ndarray:
        return self.pose_cov[:, 0, 0] + self.pose_cov[:, 1, 1]


@dataclass(frozen=True)
class SmoothingBound:
    """The bound of the smoothing problem (every pose and the map given all the data): the
    inverse of the batch information at the truth (:func:`dbnslam.graph.smoothing_bound`).
    ``pose_cov`` ``(K + 1, 3, 3)``, ``landmark_cov`` ``(n, 2, 2)`` for ``landmark_ids``, and
    ``final`` over ``(x_K, map)`` (the filtering bound's at the last step: both condition on the
    same data); ``information``: see :func:`dbnslam.graph.smoothing_bound`."""

    dataset: str
    pose_cov: np.ndarray
    landmark_ids: np.ndarray
    landmark_cov: np.ndarray
    final: JointGaussian
    information: np.ndarray | None = None


def check_bound_exists(data: Dataset, where: str) -> np.ndarray:
    """The true landmark of every measurement, or :class:`BoundError` saying why the bound
    does not exist for ``data``."""
    if data.truth is None:
        raise BoundError(
            f"{where}: dataset {data.name!r} has no ground truth; the bound is evaluated at the "
            "true states"
        )
    if data.metadata.get("source") != "simulated":
        raise BoundError(
            f"{where}: dataset {data.name!r} is not simulated; the bound needs additive Gaussian "
            "noise of known covariance, which only the simulator guarantees (a real sensor's "
            "noise is what its covariance claims only approximately)"
        )
    if not models.sensor_model(data.sensor).places:
        raise BoundError(
            f"{where}: range-only landmarks are placed from several ranges (delayed "
            "initialization); the bound recursion is provided for relative-position and "
            "range-bearing sensors"
        )
    labels = data.truth.association
    if labels is None:
        labels = data.measurement_landmark
    if np.any(labels == UNKNOWN):
        i = int(np.flatnonzero(labels == UNKNOWN)[0])
        raise BoundError(
            f"{where}: measurement {i} (step {int(data.measurement_step[i])}) is clutter; the "
            "bound assumes every measurement comes from its landmark"
        )
    return np.asarray(labels)


def filtering_bound(data: Dataset, information: bool = False) -> FilteringBound:
    """The conditional posterior Cramér-Rao bound of ``data``'s filtering problem at every step
    (module docstring); raises :class:`BoundError` where it does not exist.

    ``information=True`` also keeps the Fisher information over ``(x_k, every landmark of the
    truth)`` at every step, ``(K + 1, 3 + 2L, 3 + 2L)``, landmarks in the order of
    ``data.truth.landmark_ids`` and zero for those not yet seen (NaN at a step whose bound is
    singular, such as a prior known exactly): averaged over Monte Carlo runs and inverted, it
    gives the unconditional PCRB (:mod:`dbnslam.compare.efficiency`)."""
    labels = check_bound_exists(data, "filtering_bound")
    sensor = models.sensor_model(data.sensor)
    truth = data.truth.poses
    where = {int(j): i for i, j in enumerate(data.truth.landmark_ids)}
    K = data.num_steps
    P = np.array(data.prior_cov, dtype=float)  # eq. 2.16: the state starts as the pose
    order: list[int] = []
    pose_cov = np.empty((K + 1, 3, 3))
    L = len(data.truth.landmark_ids)
    info = np.zeros((K + 1, 3 + 2 * L, 3 + 2 * L)) if information else None
    for k in range(K + 1):
        x = truth[k]
        if k:  # eqs. 2.20-2.22 at the true pose and the true control
            u_true = spatial.compound(spatial.inverse(truth[k - 1]), x)
            F, G = models.motion_jacobians(truth[k - 1], u_true)
            P[:3, :] = F @ P[:3, :]
            P[:, :3] = P[:, :3] @ F.T
            P[:3, :3] += G @ data.odometry_cov[k - 1] @ G.T
        rows = data.measurement_slice(k)
        known = set(order)  # the sightings of mapped landmarks: one stacked update (2.23-2.29)
        stacked = [i for i in range(rows.start, rows.stop) if int(labels[i]) in known]
        if stacked:
            P = _update(P, sensor, x, data, labels, where, order, stacked)
        column = {j: 3 + 2 * c for c, j in enumerate(order)}
        for i in range(rows.start, rows.stop):
            j = int(labels[i])
            if j in known:
                continue
            if j not in column:  # eqs. 2.17-2.19: a landmark of zero prior information
                m, R, n = data.truth.landmarks[where[j]], data.measurement_cov[i], len(P)
                Gx, Gz = sensor.inverse_jacobians(x, sensor.predict(x, m))
                grown = np.zeros((n + 2, n + 2))
                grown[:n, :n] = P
                cross = Gx @ P[:3, :]
                grown[n:, :n], grown[:n, n:] = cross, cross.T
                grown[n:, n:] = Gx @ P[:3, :3] @ Gx.T + Gz @ R @ Gz.T
                P = grown
                column[j] = n
                order.append(j)
            else:  # seen again in the step that placed it
                P = _update(P, sensor, x, data, labels, where, order, [i])
        pose_cov[k] = P[:3, :3]
        if info is not None:
            index = np.r_[0:3, [3 + 2 * where[j] + a for j in order for a in (0, 1)]].astype(int)
            try:
                root = np.linalg.inv(np.linalg.cholesky(P))  # P^-1 = root^T root
                info[k][np.ix_(index, index)] = root.T @ root
            except np.linalg.LinAlgError:  # singular: some state known exactly
                info[k] = np.nan
    ids = np.array(order, dtype=int)
    mean = np.concatenate([truth[K]] + [data.truth.landmarks[where[j]] for j in order])
    final = JointGaussian(K, mean, P, ids)
    return FilteringBound(data.name, pose_cov, ids, final, info)


def _update(P, sensor, x, data, labels, where, order, rows) -> np.ndarray:
    """``P`` after the sightings ``rows`` (of landmarks in the state), stacked, with every
    Jacobian at the truth (eqs. 2.23-2.29; the information adds the same in any order)."""
    n, d = len(P), sensor.dim
    H = np.zeros((d * len(rows), n))
    R = np.zeros((d * len(rows), d * len(rows)))
    landmarks = [int(labels[i]) for i in rows]
    Hx, Hm = sensor.jacobians(x, data.truth.landmarks[[where[j] for j in landmarks]])  # at once
    for r, (i, j) in enumerate(zip(rows, landmarks, strict=True)):
        col = 3 + 2 * order.index(j)
        H[d * r : d * r + d, :3] = Hx[r]
        H[d * r : d * r + d, col : col + 2] = Hm[r]
        R[d * r : d * r + d, d * r : d * r + d] = data.measurement_cov[i]
    PHt = P @ H.T
    S = H @ PHt + R
    gain = np.linalg.solve(S, PHt.T).T
    P = P - gain @ PHt.T
    return 0.5 * (P + P.T)
