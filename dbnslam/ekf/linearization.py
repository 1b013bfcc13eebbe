"""Where the EKF evaluates its Jacobians: the variants of the literature that differ only there.

The standard EKF (the dissertation's) evaluates every Jacobian at its current estimate.  Huang,
Mourikis & Roumeliotis showed that this gives the filter spurious information about the
unobservable heading and makes it over-confident, and proposed two benchmarks/fixes that keep
the filter's equations and change only the linearization points:

``"estimate"``
    the standard EKF (Wang 2004, eqs. 2.19, 2.22, 2.26).
``"truth"``
    the *ideal* EKF (Huang, Mourikis & Roumeliotis, "Observability-based rules for designing
    consistent EKF SLAM estimators", IJRR 29(5), 2010, sec. 5): every Jacobian at the true
    state - motion (2.22) at the true poses, measurement (2.26) at the true pose and landmarks,
    initialization (2.19) at the true pose and the noise-free measurement.  Simulation only;
    the means still come from the estimate.
``"first-estimates"``
    the first-estimates Jacobian EKF (Huang, Mourikis & Roumeliotis, "Analysis and
    improvement of the consistency of extended Kalman filter based SLAM", ICRA 2008; IJRR
    2010, eqs. 42-43): the motion Jacobian ``[[I, J (p_{k|k-1} - p_{k-1|k-2})], [0, 1]]`` from
    the two *predicted* positions, and the measurement Jacobian at the predicted pose and each
    landmark's first estimate (its value when initialized), so that every Jacobian of a
    variable is evaluated at the same point and the filter keeps the observability of the
    true system.
``"observability-constrained"``
    the OC-EKF (Huang, Mourikis & Roumeliotis, IJRR 2010, sec. 6): the motion Jacobian of the
    FEJ-EKF, and each measurement Jacobian ``[H_x, H_m]``, evaluated at the current estimate,
    projected onto the constraint ``H N = 0`` with ``N = [[I, J p_R], [0, 1], [I, J p_L]]`` the
    unobservable directions (global translation and rotation) at the predicted robot position
    ``p_R`` and the landmark's first estimate ``p_L``, the points the nullspace is propagated
    with: ``H <- H - H N (N^T N)^-1 N^T``, the closest Jacobian in the Frobenius norm that keeps
    the unobservable subspace of the true system.

The means are always propagated with the estimates (``x (+) u``, ``h(x)``); only ``F``, ``G``
and ``grad h`` move.  On noise-free data started at the truth every variant evaluates at the
same points as the standard EKF, and so equals the smoother of the same DBN.
"""

from __future__ import annotations

import numpy as np

from .. import models
from ..errors import EKFOptionError

__all__ = ["LINEARIZATIONS", "Linearization"]

LINEARIZATIONS = ("estimate", "truth", "first-estimates", "observability-constrained")

_J = np.array([[0.0, -1.0], [1.0, 0.0]])  # rotation by +90 degrees


def _motion_from_positions(p_from, p_to) -> np.ndarray:
    """``grad1(+)`` written with the displacement: ``[[I, J (p_to - p_from)], [0, 1]]``."""
    F = np.eye(3)
    F[:2, 2] = _J @ (np.asarray(p_to[:2]) - np.asarray(p_from[:2]))
    return F


class Linearization:
    """The linearization points of one run (module docstring); ``mode`` in
    :data:`LINEARIZATIONS`."""

    def __init__(self, mode: str, data, where: str = "ekf.run"):
        if mode not in LINEARIZATIONS:
            raise EKFOptionError(f"unknown linearization {mode!r}; choose from {LINEARIZATIONS}")
        if mode == "truth":
            if data.truth is None:
                raise EKFOptionError(
                    f"{where}: linearization 'truth' (the ideal EKF) needs ground truth; "
                    f"dataset {data.name!r} has none"
                )
            if not data.known_association:
                raise EKFOptionError(
                    f"{where}: linearization 'truth' needs known association (true landmarks by id)"
                )
        self.mode, self.truth = mode, data.truth
        self._true_rows = (
            {} if data.truth is None else {int(j): i for i, j in enumerate(data.truth.landmark_ids)}
        )
        self.first: dict[int, np.ndarray] = {}  # first estimate of every landmark
        self.predicted: np.ndarray = np.asarray(data.prior_mean, dtype=float).copy()

    @property
    def standard(self) -> bool:
        return self.mode == "estimate"

    def motion(self, k: int, x_prev: np.ndarray, u) -> tuple[np.ndarray, np.ndarray] | None:
        """``(F, G)`` of the prediction into step ``k``, or ``None`` for the estimate's."""
        if self.mode == "truth":
            t0, t1 = self.truth.poses[k - 1], self.truth.poses[k]
            return _motion_from_positions(t0, t1), models.motion_jacobians(t0, u)[1]
        if self.mode in ("first-estimates", "observability-constrained"):
            predicted = models.motion_mean(x_prev, u)  # x_{k|k-1}
            F = _motion_from_positions(self.predicted, predicted)  # against x_{k-1|k-2}
            self.predicted = predicted
            return F, models.motion_jacobians(x_prev, u)[1]
        return None

    def measurement(self, k: int, pose: np.ndarray, landmarks) -> tuple | None:
        """``(pose, landmark positions (p, 2))`` at which ``grad h`` is evaluated at step ``k``,
        or ``None`` for the estimate's."""
        if self.mode == "truth":
            return self.truth.poses[k], self._true_landmarks(landmarks)
        if self.mode == "first-estimates":
            pose = self.predicted if k else pose
            return pose, np.array([self.first[j] for j in landmarks]).reshape(-1, 2)
        return None

    def nullspace(self, k: int, pose: np.ndarray, landmarks) -> np.ndarray | None:
        """``(p, 5, 3)`` unobservable directions over (robot, landmark) per measurement (the
        OC-EKF), or ``None``."""
        if self.mode != "observability-constrained":
            return None
        p_r = (self.predicted if k else pose)[:2]
        N = np.zeros((len(landmarks), 5, 3))
        N[:, 0, 0] = N[:, 1, 1] = N[:, 2, 2] = N[:, 3, 0] = N[:, 4, 1] = 1.0  # the identities
        N[:, 0:2, 2] = _J @ p_r
        first = np.array([self.first[j] for j in landmarks]).reshape(-1, 2)
        N[:, 3, 2], N[:, 4, 2] = -first[:, 1], first[:, 0]  # J p_L
        return N

    def _true_landmarks(self, landmarks) -> np.ndarray:
        """``(p, 2)`` true positions of ``landmarks`` (ids)."""
        rows = self._true_rows
        if all(j in rows for j in landmarks):
            return self.truth.landmarks[[rows[j] for j in landmarks]].reshape(-1, 2)
        return np.array([self.truth.landmark(j) for j in landmarks])  # raises, naming it

    def initialization(self, k: int, sensor, landmark: int) -> tuple | None:
        """``(pose, z)`` at which the initialization Jacobians (2.19) are evaluated."""
        if self.mode == "truth":
            pose = self.truth.poses[k]
            return pose, sensor.predict(pose, self._true_landmarks([landmark])[0])
        return None

    def added(self, landmark: int, mean) -> None:
        """Record a landmark's first estimate."""
        self.first[int(landmark)] = np.array(mean[:2], dtype=float)
