"""The Plaza range-only data sets (Djugash, Singh et al., CMU), read into a :class:`Dataset`.

A robot drove on a plaza with wheel odometry, heard 4 radio beacons (ranges only) and carried
an RTK GPS for ground truth; the beacons' positions were surveyed.  The gtsam wheel ships them
as ``Plaza1_.mat`` and ``Plaza2_.mat`` with these variables (times in seconds):

=======  ==========  =====================================================================
``GT``   ``(N, 4)``  time, x, y, heading: the robot's true poses (RTK GPS), one per pose
``DR``   ``(N-1, 3)`` time, distance travelled (m), heading change (rad): odometry from pose
                     ``k`` to pose ``k + 1`` (its time is that of pose ``k + 1``)
``TD``   ``(M, 4)``  time, sender (the robot's radio), beacon id, range (m)
``TL``   ``(4, 3)``  beacon id, x, y: the surveyed beacon positions
=======  ==========  =====================================================================

Mapped onto the DBN: odometry ``u_k = [distance, 0, heading change]`` (a straight move
along the heading, then the turn, as gtsam's ``RangeISAMExample_plaza2``); each range goes to
the pose nearest it in time; the range sensor of :class:`~dbnslam.models.RangeSensor`.  Plaza2's
``GT`` heading points backwards (the direction of travel is ``GT``'s heading plus pi), so the
true heading is ``GT``'s plus the multiple of pi that best aligns it with the direction of
travel (measured on the data, printed in the metadata).  The prior is the true first pose with
covariance zero, so estimates live in the survey frame.

The files carry no noise model.  :func:`truth_residuals` gives the odometry and range residuals
against the truth and :func:`noise_from_truth` the standard deviations of the noise and the
range scale they imply; the loader uses them (the metadata says so and holds the values).  The
ranges are about 7 % long on both sets (a scale error of the radios, the same for every beacon):
the loader divides them by the scale fitted on the truth.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DatasetError
from ..spatial import tail_to_tail, wrap_angle
from .schema import Dataset, GroundTruth
from .textio import require_regular_file

__all__ = ["PlazaNoise", "heading_drift_sigma", "noise_from_truth", "read_plaza", "truth_residuals"]

_VARIABLES = {"GT": 4, "DR": 3, "TD": 4, "TL": 3}


@dataclass(frozen=True)
class PlazaNoise:
    """Noise estimated from the truth residuals: odometry standard deviations ``(3,)``
    ``[distance m, lateral m, heading rad]`` per step, the range standard deviation (m) after
    dividing the ranges by ``range_scale`` (measured / true range, least squares)."""

    odometry_sigma: np.ndarray
    range_sigma: float
    range_scale: float


@dataclass(frozen=True)
class _Raw:
    path: Path
    times: np.ndarray  # (N,) pose times
    truth: np.ndarray  # (N, 3) true poses, heading aligned with the direction of travel
    heading_offset: float
    odometry: np.ndarray  # (N - 1, 3) [distance, 0, heading change]
    range_step: np.ndarray  # (M,) pose index of each range
    range_beacon: np.ndarray  # (M,) beacon id
    ranges: np.ndarray  # (M,) m, as measured
    beacons: np.ndarray  # (4,) ids
    beacon_xy: np.ndarray  # (4, 2)


#: The most values a ``.mat`` file may declare (Plaza1 holds about 0.2 million).
MAX_MAT_CELLS = 50_000_000


def _variables(path: Path) -> dict[str, np.ndarray]:
    from scipy.io import loadmat, whosmat  # scipy.io only for this reader
    from scipy.io.matlab import MatReadError

    require_regular_file(path)
    try:
        declared = whosmat(path)  # the shapes the file declares, read before inflating it
        cells = sum(int(np.prod(shape, dtype=np.float64)) for _, shape, _ in declared)
        if cells > MAX_MAT_CELLS:
            raise DatasetError(
                f"{path}: declares {cells} values, more than {MAX_MAT_CELLS}; refusing to load it"
            )
        mat = loadmat(path, variable_names=list(_VARIABLES))
    except FileNotFoundError:
        raise DatasetError(f"{path}: no such file") from None
    except (OSError, ValueError, TypeError, NotImplementedError, MatReadError) as exc:
        raise DatasetError(f"{path}: not a readable MATLAB file ({exc})") from None
    out = {}
    for name, cols in _VARIABLES.items():
        if name not in mat:
            raise DatasetError(f"{path}: variable {name!r} is missing")
        arr = mat[name]
        if not isinstance(arr, np.ndarray) or arr.ndim != 2 or arr.shape[1] != cols:
            shape = getattr(arr, "shape", None)
            raise DatasetError(
                f"{path}: variable {name!r} must have shape (n, {cols}), got {shape}"
            )
        try:
            arr = np.asarray(arr, dtype=float)
        except (TypeError, ValueError):
            raise DatasetError(f"{path}: variable {name!r} is not numeric") from None
        if not np.all(np.isfinite(arr)):
            row = int(np.flatnonzero(~np.all(np.isfinite(arr), axis=1))[0])
            raise DatasetError(f"{path}: variable {name!r} row {row + 1} is not finite")
        out[name] = arr
    return out


def _read_raw(path: Path) -> _Raw:
    v = _variables(path)
    GT, DR, TD, TL = v["GT"], v["DR"], v["TD"], v["TL"]
    if len(GT) < 2 or len(DR) != len(GT) - 1:
        raise DatasetError(
            f"{path}: variable 'DR' must have one row per step between the {len(GT)} poses of "
            f"'GT' ({len(GT) - 1}), got {len(DR)}"
        )
    times = GT[:, 0]
    if np.any(np.diff(times) <= 0):
        row = int(np.flatnonzero(np.diff(times) <= 0)[0]) + 2
        raise DatasetError(f"{path}: variable 'GT' row {row}: times must increase")
    if not np.allclose(DR[:, 0], times[1:], rtol=0, atol=1e-6):
        row = int(np.flatnonzero(~np.isclose(DR[:, 0], times[1:], rtol=0, atol=1e-6))[0]) + 1
        raise DatasetError(f"{path}: variable 'DR' row {row}: its time is not that of pose {row}")
    ids = TL[:, 0]
    if np.any(ids != np.round(ids)) or np.any(ids < 0) or len(set(ids)) != len(ids):
        raise DatasetError(f"{path}: variable 'TL': beacon ids must be distinct whole numbers")
    unknown = ~np.isin(TD[:, 2], ids)
    if np.any(unknown):
        row = int(np.flatnonzero(unknown)[0]) + 1
        raise DatasetError(
            f"{path}: variable 'TD' row {row}: beacon {TD[row - 1, 2]:g} is not in 'TL'"
        )
    if np.any(TD[:, 3] <= 0):
        row = int(np.flatnonzero(TD[:, 3] <= 0)[0]) + 1
        raise DatasetError(f"{path}: variable 'TD' row {row}: range must be positive")
    # the heading that points along the direction of travel (Plaza2's GT points backwards)
    move = np.diff(GT[:, 1:3], axis=0)
    moving = np.hypot(move[:, 0], move[:, 1]) > 0.05
    if not np.any(moving):
        raise DatasetError(f"{path}: variable 'GT': the robot never moves")
    travel = np.arctan2(move[moving, 1], move[moving, 0])
    offset = np.pi * np.round(np.median(wrap_angle(travel - GT[:-1][moving, 3])) / np.pi)
    truth = GT[:, 1:4].copy()
    truth[:, 2] = wrap_angle(truth[:, 2] + offset)
    # each range at the pose nearest in time
    after = np.clip(np.searchsorted(times, TD[:, 0]), 1, len(times) - 1)
    nearer_before = TD[:, 0] - times[after - 1] < times[after] - TD[:, 0]
    step = np.where(nearer_before, after - 1, after)
    order = np.argsort(step, kind="stable")
    odometry = np.column_stack([DR[:, 1], np.zeros(len(DR)), DR[:, 2]])
    return _Raw(
        path,
        times,
        truth,
        float(offset),
        odometry,
        step[order],
        TD[order, 2].astype(int),
        TD[order, 3],
        ids.astype(int),
        TL[:, 1:3],
    )


def truth_residuals(raw: _Raw) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Odometry residuals ``(N - 1, 3)`` (the true motion in the frame of the previous true
    pose minus ``u_k``, heading wrapped), and measured and true ranges ``(M,)``."""
    v = tail_to_tail(raw.truth[:-1], raw.truth[1:]) - raw.odometry
    v[:, 2] = wrap_angle(v[:, 2])
    xy = {int(j): p for j, p in zip(raw.beacons, raw.beacon_xy, strict=True)}
    beacon = np.array([xy[int(j)] for j in raw.range_beacon])
    true = np.hypot(*(beacon - raw.truth[raw.range_step, :2]).T)
    return v, raw.ranges, true


def heading_drift_sigma(raw: _Raw, chord: float = 1.0, lags=(50, 100, 200, 400, 800)) -> float:
    """Per-step standard deviation of the odometry's heading noise, from the truth positions.

    ``GT``'s heading is the odometry's own heading integrated (its residuals vanish), so the
    heading noise is measured against the direction of travel instead: ``e_i`` = direction of
    the chord of ``chord`` metres of true path starting at pose ``i`` minus the mean heading
    along it.  A random walk of per-step variance ``q`` under white direction noise gives
    ``var(e_{i+n} - e_i) = c + n q``; ``q`` is the least-squares slope over ``lags``."""
    xy, theta = raw.truth[:, :2], raw.truth[:, 2]
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    start = np.arange(len(xy))
    end = np.searchsorted(along, along + chord)
    keep = end < len(xy)
    start, end = start[keep], end[keep]
    direction = np.arctan2(*(xy[end] - xy[start]).T[::-1])
    c = np.concatenate([[0.0], np.cumsum(np.cos(theta))])
    s = np.concatenate([[0.0], np.cumsum(np.sin(theta))])
    heading = np.arctan2(s[end + 1] - s[start], c[end + 1] - c[start])
    e = wrap_angle(direction - heading)
    lags = np.array([n for n in lags if n < len(e) // 2], dtype=float)
    if len(lags) < 2:
        raise DatasetError(f"{raw.path}: too short a path to measure the heading noise")
    var = np.array([np.var(wrap_angle(e[int(n) :] - e[: -int(n)])) for n in lags])
    slope = np.polyfit(lags, var, 1)[0]
    return float(np.sqrt(max(slope, 1e-8)))  # floor: 1e-4 rad per step


def noise_from_truth(raw: _Raw) -> PlazaNoise:
    """Noise of odometry and ranges, estimated from the residuals against the truth
    (:func:`truth_residuals`): standard deviations of the distance and lateral residuals of
    the odometry; its heading noise from the drift of the heading against the true direction
    of travel (:func:`heading_drift_sigma`); the range scale ``s`` minimizing
    ``sum (r - s r_true)^2`` and the standard deviation of ``r / s - r_true``."""
    v, measured, true = truth_residuals(raw)
    scale = float(measured @ true / (true @ true))
    sigma = np.array([v[:, 0].std(), v[:, 1].std(), heading_drift_sigma(raw)])
    return PlazaNoise(sigma, float(np.std(measured / scale - true)), scale)


def read_plaza(
    path: str | os.PathLike, name: str | None = None, noise: PlazaNoise | None = None
) -> Dataset:
    """Read a Plaza ``.mat`` file (module docstring) into a range-only :class:`Dataset` with
    ground truth.  ``noise`` defaults to :func:`noise_from_truth` of the file itself.

    Raises :class:`~dbnslam.errors.DatasetError` naming the file and the variable (and row)
    when a variable is missing, has the wrong shape or inconsistent contents."""
    path = Path(path)
    raw = _read_raw(path)
    noise = noise if noise is not None else noise_from_truth(raw)
    K, M = len(raw.odometry), len(raw.ranges)
    Q = np.diag(np.square(noise.odometry_sigma))
    truth = GroundTruth(poses=raw.truth, landmark_ids=raw.beacons, landmarks=raw.beacon_xy)
    return Dataset(
        name=name or path.stem,
        sensor="range",
        prior_mean=raw.truth[0],
        prior_cov=np.zeros((3, 3)),
        odometry=raw.odometry,
        odometry_cov=np.broadcast_to(Q, (K, 3, 3)),
        measurement_step=raw.range_step,
        measurement_value=(raw.ranges / noise.range_scale)[:, None],
        measurement_cov=np.full((M, 1, 1), noise.range_sigma**2),
        measurement_landmark=raw.range_beacon,
        truth=truth,
        metadata={
            "source": str(path),
            "format": "plaza",
            "noise": "estimated from the truth residuals (dbnslam.datasets.plaza.noise_from_truth)",
            "odometry_sigma": noise.odometry_sigma.tolist(),
            "range_sigma": noise.range_sigma,
            "range_scale": noise.range_scale,
            "heading_offset": raw.heading_offset,
        },
    )
