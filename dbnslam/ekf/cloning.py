"""Range-only landmarks by stochastic cloning (Roumeliotis & Burdick 2002): the EKF keeps its
correlations and uses every range once.

A range cannot place a landmark, so its first ranges wait.  With ``range_initialization=
"cloning"`` the robot's position at each waiting range is *cloned* into the state: a copy of
the position rows, fully correlated with the robot then, and static afterwards (later updates
move it and its cross-covariances as they would any state).  Clones are stored as two-row
blocks with negative ids (:data:`CLONE_IDS`), which no landmark has; :meth:`Filter.joint
<dbnslam.ekf.Filter.joint>` leaves them out.

When :func:`~dbnslam.trilateration.trilaterate` finds the landmark determined by its ranges
(from the clones' current means; position covariances as the smoothers' ``_HeldRanges`` take
them: a range's own step's filtering covariance, the previous step's for the current step's
ranges, none at step 0),
every buffered range ``r_i = |m - c_i| + n_i`` is linearized at the clones and the fit
``m0``, whitened by its standard deviation, and split by the QR factorization of its landmark
Jacobian ``H_m = [Q1 Q2] [R1; 0]``:

* ``Q1^T`` (two rows) places the landmark: ``m = m0 + R1^-1 Q1^T (r - h - H_c dc)``, a linear
  function of the clones and of the noise, so the landmark joins with its cross-covariance to
  everything the clones are correlated with (the eq. 2.19 of a two-dimensional measurement);
* ``Q2^T`` (the other ``n - 2`` rows) does not involve the landmark: an EKF update of the state
  (clones included, and through them the new landmark), with noise ``I``.

This is the linearized batch problem reparametrized, so every range counts once; then the
clones are marginalized (their rows dropped).  On noise-free data started at the truth the
filter equals the smoother (tested), unlike the fit-and-insert initialization
(:mod:`.delayed`).
"""

from __future__ import annotations

import numpy as np

from ..trilateration import Trilateration, trilaterate
from .state import EKFState

__all__ = ["CLONE_IDS", "ClonedPoses", "ClonedRanges"]

#: The first clone id; clone ids count down from it, far below every landmark id (>= 0).
CLONE_IDS = -(2**40)


class ClonedRanges:
    """The clones and ranges of landmarks not yet in the state, until each can be placed."""

    keeps_clones = True

    def __init__(self):
        # landmark -> [(clone id, range, variance, step, position covariance when cloned)]
        self._waiting: dict[int, list[tuple[int, float, float, int, np.ndarray]]] = {}
        self._next = CLONE_IDS

    def clone_ids(self) -> list[int]:
        """The ids of every clone in the state now."""
        return [r[0] for ranges in self._waiting.values() for r in ranges]

    def waiting(self) -> dict[int, int]:
        """``{landmark: buffered ranges}`` of the landmarks not placed yet."""
        return {j: len(r) for j, r in self._waiting.items()}

    def add(
        self, state: EKFState, landmark: int, z, R, step: int, previous_cov: np.ndarray
    ) -> Trilateration | None:
        """Clone the robot's position for range ``z`` ``(1,)`` (variance ``R`` ``(1, 1)``) of
        ``landmark`` at ``step``; once its ranges determine it, place it (module docstring) and
        return the fit, else ``None``.  ``previous_cov`` ``(2, 2)``: the robot's position
        covariance at the end of the previous step."""
        clone = self._next
        self._next -= 1
        n = state.size
        start = state.append_landmark(clone)
        x, P = state.mean, state.cov
        x[start : start + 2] = x[0:2]
        P[start : start + 2, :n] = P[0:2, :n]
        P[:n, start : start + 2] = P[:n, 0:2]
        P[start : start + 2, start : start + 2] = P[0:2, 0:2]
        ranges = self._waiting.setdefault(int(landmark), [])
        ranges.append((clone, float(z[0]), float(R[0, 0]), int(step), P[0:2, 0:2].copy()))
        rows = [state.landmark_start(r[0]) for r in ranges]
        covs = np.array([previous_cov if r[3] == step else r[4] for r in ranges])
        placed = trilaterate(
            np.array([x[s : s + 2] for s in rows]),
            [r[1] for r in ranges],
            [r[2] for r in ranges],
            covs if step else None,
        )
        if placed is not None:
            _place(state, int(landmark), placed.mean, ranges)
            state.remove_landmarks([r[0] for r in ranges])
            del self._waiting[int(landmark)]
        return placed


def _place(state: EKFState, landmark: int, m0: np.ndarray, ranges) -> None:
    """Join ``landmark`` from its clones' ``ranges`` at the fit ``m0`` (module docstring)."""
    x = state.mean
    n, count = state.size, len(ranges)
    H = np.zeros((count, n))  # whitened Jacobian of the ranges w.r.t. the state
    Hm = np.empty((count, 2))
    e = np.empty(count)  # whitened residual r - h at the linearization point
    for i, (clone, r, var, _, _) in enumerate(ranges):
        s = state.landmark_start(clone)
        d = m0 - x[s : s + 2]
        h = float(np.hypot(d[0], d[1]))
        w = 1.0 / np.sqrt(var)
        u = d / h
        H[i, s : s + 2] = -u * w
        Hm[i] = u * w
        e[i] = (r - h) * w
    _join(state, landmark, m0, H, Hm, e)


def _join(state: EKFState, landmark: int, m0, H: np.ndarray, Hm: np.ndarray, e: np.ndarray):
    """Join ``landmark`` from ``count`` whitened sightings linearized at the clones and
    ``m0``: ``H`` ``(count, n)`` their Jacobian w.r.t. the state, ``Hm`` ``(count, 2)`` w.r.t.
    the landmark, ``e`` ``(count,)`` the residuals there.  The QR split of ``Hm`` places the
    landmark with its cross-covariances (two rows) and updates the state with the rest, noise
    ``I`` (module docstring)."""
    P = state.cov
    n, count = state.size, len(e)
    Q, Rm = np.linalg.qr(Hm, mode="complete")
    Q1, Q2, R1 = Q[:, :2], Q[:, 2:], Rm[:2, :2]
    A = -np.linalg.solve(R1, Q1.T @ H)  # dm = A dx + R1^-1 Q1^T (e - n)
    mean = m0 + np.linalg.solve(R1, Q1.T @ e)
    R1inv = np.linalg.inv(R1)
    cross = A @ P  # (2, n)
    block = cross @ A.T + R1inv @ R1inv.T
    start = state.append_landmark(landmark)
    x, P = state.mean, state.cov
    x[start : start + 2] = mean
    P[start : start + 2, :n] = cross
    P[:n, start : start + 2] = cross.T
    P[start : start + 2, start : start + 2] = 0.5 * (block + block.T)
    if count > 2:  # the sightings beyond the two that placed it: an update with noise I
        H2 = np.zeros((count - 2, n + 2))
        H2[:, :n] = Q2.T @ H
        e2 = Q2.T @ e
        PHt = P @ H2.T
        S = H2 @ PHt + np.eye(count - 2)
        gain = np.linalg.solve(S, PHt.T).T
        x += gain @ e2
        P -= gain @ PHt.T
        P[:] = 0.5 * (P + P.T)


class ClonedPoses:
    """Landmarks that one sighting does not place, by stochastic cloning of the *pose* each
    sighting was taken at (a bearing depends on the heading; any sensor whose ``places`` is
    false and whose ``initialization`` is not the ranges' own): each clone is two two-row
    blocks with negative ids, its position, and its heading beside a zero that nothing
    touches (no Jacobian has a column there, so it stays zero with zero variance and
    correlation).  When the clones' sightings pass the sensor's placement test
    (``sensor.place``: for bearings the parallax of
    :func:`~dbnslam.triangulation.triangulate`), every buffered sighting is linearized at the
    clones and the placed point (``sensor.linearize``), whitened by its noise, and the
    landmark joins as the ranges' does (module docstring); the clones are then
    marginalized."""

    keeps_clones = True

    def __init__(self, sensor):
        self.sensor = sensor
        # landmark -> [(position clone id, heading clone id, z (d,), R (d, d))]
        self._waiting: dict[int, list[tuple[int, int, np.ndarray, np.ndarray]]] = {}
        self._next = CLONE_IDS

    def clone_ids(self) -> list[int]:
        """The ids of every clone block in the state now."""
        return [c for sightings in self._waiting.values() for s in sightings for c in s[:2]]

    def waiting(self) -> dict[int, int]:
        """``{landmark: buffered sightings}`` of the landmarks not placed yet."""
        return {j: len(s) for j, s in self._waiting.items()}

    def sightings(self, state: EKFState) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """``{landmark: (poses (n, 3), values (n,))}``: each waiting landmark's clones, as the
        state holds them now, and the first component of the sightings taken from them (the
        bearing)."""
        return {
            j: (
                np.array([self._pose(state, s) for s in sightings]),
                np.array([s[2][0] for s in sightings]),
            )
            for j, sightings in self._waiting.items()
        }

    def add(self, state: EKFState, landmark: int, z, R, step: int, previous_cov=None):
        """Clone the robot's pose for sighting ``z`` ``(d,)`` (noise ``R`` ``(d, d)``) of
        ``landmark``; once its sightings place it, join it and return the placement, else
        ``None``."""
        position, heading = self._next, self._next - 1
        self._next -= 2
        n = state.size
        rows = np.array([0, 1, 2])
        state.append_landmark(position)
        state.append_landmark(heading)
        state.heading_ids.add(heading)
        x, P = state.mean, state.cov
        new = np.array([n, n + 1, n + 2])  # x, y, theta of the clone (n + 3 stays zero)
        x[new] = x[rows]
        x[n + 3] = 0.0
        P[np.ix_(new, np.arange(n))] = P[np.ix_(rows, np.arange(n))]
        P[np.ix_(np.arange(n), new)] = P[np.ix_(np.arange(n), rows)]
        P[np.ix_(new, new)] = P[np.ix_(rows, rows)]
        sightings = self._waiting.setdefault(int(landmark), [])
        z = np.array(z, dtype=float).reshape(-1)
        sightings.append((position, heading, z, np.array(R, dtype=float).reshape(len(z), len(z))))
        poses = np.array([self._pose(state, s) for s in sightings])
        values = np.array([s[2] for s in sightings])
        placed = self.sensor.place(poses, values, [s[3][0, 0] for s in sightings])
        if placed is not None:
            self._join(state, int(landmark), placed.mean, sightings)
            state.remove_landmarks([c for s in sightings for c in s[:2]])
            del self._waiting[int(landmark)]
        return placed

    @staticmethod
    def _pose(state: EKFState, sighting) -> np.ndarray:
        s, h = state.landmark_start(sighting[0]), state.landmark_start(sighting[1])
        return np.array([state.mean[s], state.mean[s + 1], state.mean[h]])

    def _join(self, state: EKFState, landmark: int, m0: np.ndarray, sightings) -> None:
        n, d = state.size, self.sensor.dim
        count = d * len(sightings)
        H, Hm, e = np.zeros((count, n)), np.empty((count, 2)), np.empty(count)
        for i, sighting in enumerate(sightings):
            s, h = state.landmark_start(sighting[0]), state.landmark_start(sighting[1])
            z_hat, H_x, H_m = self.sensor.linearize(self._pose(state, sighting), m0)
            W = np.linalg.inv(np.linalg.cholesky(sighting[3]))  # whitens: W R W^T = I
            r = slice(d * i, d * (i + 1))
            H[r][:, [s, s + 1, h]] = W @ H_x
            Hm[r] = W @ H_m
            e[r] = W @ self.sensor.residual(sighting[2], z_hat)
        _join(state, landmark, m0, H, Hm, e)
