"""Delayed initialization of range-only landmarks (the EKF's side of
:mod:`dbnslam.trilateration`).

A range cannot place a landmark, so the EKF cannot run the initialization stage (2.16-2.19) on
the first one.  Instead the ranges of a landmark that is not yet in the state are buffered with
the robot's estimate at the time (position mean and covariance); once :func:`trilaterate` finds
the landmark determined and unique (Kantor & Singh 2002: delayed batch initialization), it joins
the state with the fit's mean and covariance and no cross-covariance, and later ranges update
it as usual.  The buffered ranges are used for the fit only (not again as updates), and the
correlation between the fit and the robot is dropped: the two approximations of the method,
which is why with this initialization the EKF does not reproduce the smoother exactly on
range-only data, unlike with the other sensors.  ``EKFOptions(range_initialization="cloning")``
(:mod:`.cloning`) keeps both and does.
"""

from __future__ import annotations

import numpy as np

from ..trilateration import Trilateration, trilaterate
from .state import ROBOT, EKFState

__all__ = ["DelayedRanges", "insert_landmark"]


class DelayedRanges:
    """Ranges of landmarks not yet in the state, until each can be placed."""

    keeps_clones = False  # the ranges wait outside the state (no clones)

    def __init__(self):
        self._buffer: dict[int, list[tuple[np.ndarray, np.ndarray, float, float]]] = {}

    def add(self, state: EKFState, landmark: int, z, R) -> Trilateration | None:
        """Buffer range ``z`` ``(1,)`` (variance ``R`` ``(1, 1)``) of ``landmark`` from the
        robot's current estimate; the placed landmark once it is determined, else ``None``."""
        x_r, P_rr = state.mean[ROBOT], state.cov[ROBOT, ROBOT]
        ranges = self._buffer.setdefault(int(landmark), [])
        ranges.append((x_r[:2].copy(), P_rr[:2, :2].copy(), float(z[0]), float(R[0, 0])))
        placed = trilaterate(
            [r[0] for r in ranges],
            [r[2] for r in ranges],
            [r[3] for r in ranges],
            [r[1] for r in ranges],
        )
        if placed is not None:
            del self._buffer[int(landmark)]
        return placed

    def waiting(self) -> dict[int, int]:
        """``{landmark: buffered ranges}`` of the landmarks not placed yet."""
        return {j: len(r) for j, r in self._buffer.items()}


def insert_landmark(state: EKFState, landmark: int, placed: Trilateration) -> int:
    """Append ``landmark`` to the state with the fit's mean and covariance and zero
    cross-covariance (module docstring); its first state row."""
    start = state.append_landmark(landmark)
    x, P = state.mean, state.cov  # the buffer may have grown
    x[start : start + 2] = placed.mean
    P[start : start + 2, :start] = 0.0
    P[:start, start : start + 2] = 0.0
    P[start : start + 2, start : start + 2] = placed.cov
    return start
