"""Where a step's sightings sit in the EKF's state, and ``grad h`` on those columns only
(eqs. 2.24-2.25): the part of the update stage (:mod:`dbnslam.ekf.stages`) and of joint
compatibility (:mod:`dbnslam.ekf.association`) that reads the state's layout."""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from .. import models
from .state import ROBOT, EKFState

__all__ = ["SightingLayout", "measurement_jacobian", "sightings_layout"]


def measurement_jacobian(
    state: EKFState,
    sensor: models.Sensor,
    landmarks,
    mean=None,
    at=None,
    nullspace=None,
    layout: SightingLayout | None = None,
) -> tuple:
    """Predicted measurements ``(p, d)``, the non-zero columns of ``grad h`` and ``grad h``
    restricted to them ``(dp, c)``, for the landmarks ``landmarks`` (ids, ``p`` of them).

    ``mean`` replaces the state's mean (an iterate of the iterated update); ``at`` =
    ``(pose (3,), landmark positions (p, 2))`` is where ``grad h`` is evaluated instead of the
    mean (the variants of :mod:`dbnslam.ekf.linearization`); ``h`` is always at the mean.
    ``nullspace`` ``(p, 5, 3)``: per measurement, the unobservable directions over (robot,
    landmark) that ``[H_x, H_m]`` is projected to respect, ``H <- H (I - N (N^T N)^-1 N^T)``
    (the observability-constrained EKF).  ``layout``: :func:`sightings_layout` of these landmarks,
    when the caller linearizes them more than once."""
    x = state.mean if mean is None else mean
    lay = sightings_layout(state, landmarks) if layout is None else layout
    x_r = x[ROBOT]
    m = x[lay.rows]
    if at is None:
        z_hat, H_x, H_m = sensor.linearize(x_r, m)
    else:
        z_hat, (H_x, H_m) = sensor.predict(x_r, m), sensor.jacobians(*at)
    if nullspace is not None:
        Hi = np.concatenate([H_x, H_m], axis=-1)  # (p, d, 5)
        N = np.asarray(nullspace, dtype=float)
        Hi = Hi - Hi @ N @ np.linalg.solve(np.swapaxes(N, 1, 2) @ N, np.swapaxes(N, 1, 2))
        H_x, H_m = Hi[..., :3], Hi[..., 3:]
    p, d = len(lay.rows), sensor.dim
    H = np.zeros((d * p, len(lay.columns)))
    H[:, :3] = H_x.reshape(d * p, 3)
    H.reshape(p, d, -1)[lay.each[:, None], :, lay.h_columns] = np.swapaxes(H_m, 1, 2)
    return z_hat, lay.columns, H


class SightingLayout(NamedTuple):
    """Where ``p`` sightings sit in the state (:func:`sightings_layout`): ``rows``
    ``(p, 2)`` the state rows of each sighting's landmark, ``columns`` the non-zero columns of
    ``grad h`` (the robot, then each landmark once, in order of appearance), ``h_columns``
    ``(p, 2)`` each sighting's landmark columns within them, ``each`` ``arange(p)``."""

    rows: np.ndarray
    columns: np.ndarray
    h_columns: np.ndarray
    each: np.ndarray


def sightings_layout(state: EKFState, landmarks) -> SightingLayout:
    """The :class:`SightingLayout` of sightings of ``landmarks`` (ids in the state)."""
    slot = state._slot
    starts = [slot[j] for j in landmarks]
    if len(set(starts)) == len(starts):  # each landmark seen once (the usual step)
        rows = np.array(starts, dtype=int)[:, None] + _PAIR
        columns = np.concatenate([_ROBOT_COLUMNS, rows.ravel()])
        return SightingLayout(rows, columns, *_own(len(starts)))
    first: dict[int, int] = {}  # unique landmark rows in order of appearance
    where = np.array([first.setdefault(s, len(first)) for s in starts], dtype=int)
    rows_of = (
        np.array(list(first), dtype=int)[:, None] + _PAIR
    )  # (u, 2) state rows of the landmarks
    columns = np.concatenate([_ROBOT_COLUMNS, rows_of.ravel()])
    h_columns = 3 + 2 * where[:, None] + _PAIR
    return SightingLayout(rows_of[where], columns, h_columns, np.arange(len(where)))


@functools.cache
def _own(p: int) -> tuple[np.ndarray, np.ndarray]:
    """``(h_columns, each)`` of ``p`` sightings of ``p`` different landmarks (read-only)."""
    each = np.arange(p)
    h_columns = 3 + 2 * each[:, None] + _PAIR
    each.flags.writeable = h_columns.flags.writeable = False
    return h_columns, each


_PAIR = np.arange(2)  # a landmark's two state rows, from its first
_ROBOT_COLUMNS = np.arange(3)
