"""How a landmark joins the incremental smoothers' graph: the sensor's part of the step loop.

The step loop (:func:`~.incremental.smooth_incremental`) asks one strategy, chosen by the
sensor (:func:`arrivals_for`), two questions at every step:

* :meth:`~PlacedOnSight.factors`: which of the step's sighting factors go into the graph now;
* :meth:`~PlacedOnSight.arriving`: which landmarks become variables now, where they start,
  and which factors held back come with them.

:class:`PlacedOnSight` is for a sensor one measurement of which places a landmark (an inverse,
eq. 2.18): the landmark joins at its first sighting, started from that sighting seen from the
pose's guess (or from the caller's start).  :class:`HeldSightings` is for the others (range-only,
bearing-only): one range or bearing leaves a landmark's variable undetermined, so its factors
wait until its sightings place it (``Sensor.place``).
Both keep ``seen`` (the landmarks in the graph, in order of joining).
"""

from __future__ import annotations

import numpy as np

from .. import models
from ..datasets import UNKNOWN, Dataset

__all__ = ["HeldSightings", "PlacedOnSight", "arrivals_for"]


class PlacedOnSight:
    """A landmark joins at its first sighting: ``sensor.inverse(guess, z)`` from the pose's
    guess (or ``start[j]`` when the caller gave a start).  Reads no filtering estimate."""

    reads_filter = False

    def __init__(self, data: Dataset, landmarks: np.ndarray, start: dict | None):
        self.data, self.landmarks, self.start = data, landmarks, start
        self.sensor = models.sensor_model(data.sensor)
        self.seen: list[int] = []  # landmarks in order of first sighting
        self._in_map: set[int] = set()

    def factors(self, k: int, sightings: list) -> list:
        """Every sighting factor of step ``k`` goes in at once."""
        return sightings

    def arriving(self, k: int, guess, filt_mean, filt_cov) -> list[tuple[int, np.ndarray, list]]:
        """``(landmark, start, [])`` for each landmark first sighted at step ``k``."""
        out = []
        rows = self.data.measurement_slice(k)
        for i in range(rows.start, rows.stop):
            j = int(self.landmarks[i])
            if j == UNKNOWN or j in self._in_map:
                continue
            self.seen.append(j)
            self._in_map.add(j)
            m = (
                self.start[j]
                if self.start is not None
                else self.sensor.inverse(guess, self.data.measurement_value[i])
            )
            out.append((j, np.asarray(m, dtype=float), []))
        return out


class HeldSightings:
    """Data whose one measurement does not place a landmark (range-only, bearing-only): the
    factors of a landmark are held back until its sightings place it (``sensor.place``:
    :mod:`dbnslam.trilateration`, :mod:`dbnslam.triangulation`, from the filtering estimates
    of the poses they were taken at), then added with the landmark's variable in one update;
    one range or bearing alone would leave the variable undetermined.  With a fixed lag only
    the sightings from poses still in the window are held (older poses have been marginalized
    out of the smoother).  The placement
    reads the filtering estimate of every step (``reads_filter``)."""

    reads_filter = True

    def __init__(
        self, data: Dataset, landmarks: np.ndarray, start: dict | None, lag: float | None = None
    ):
        self.data, self.landmarks, self.start, self.lag = data, landmarks, start, lag
        self.sensor = models.sensor_model(data.sensor)
        self.held: dict[int, list] = {}  # landmark -> [(step, row, factor)]
        self.seen: list[int] = []  # beacons in order of placement
        self._in_map: set[int] = set()

    def factors(self, k: int, sightings: list) -> list:
        """The step's range factors of placed beacons; the others are held."""
        rows = [
            i
            for i in range(*self.data.measurement_slice(k).indices(len(self.landmarks)))
            if self.landmarks[i] != UNKNOWN
        ]
        out = []
        for i, f in zip(rows, sightings, strict=True):
            j = int(self.landmarks[i])
            if j in self._in_map:
                out.append(f)
            else:
                self.held.setdefault(j, []).append((k, i, f))
        return out

    def arriving(self, k: int, guess, filt_mean, filt_cov) -> list[tuple[int, np.ndarray, list]]:
        """``(beacon, start, its held factors)`` of each beacon that its held ranges now
        place, with pose ``k`` at ``guess`` (its filtering estimate is not known yet); the
        start is the caller's where given, else the fit."""
        placed = []
        for j in [j for j, h in self.held.items() if h[-1][0] == k]:
            fit = self._fit(j, k, guess, filt_mean, filt_cov)
            if fit is not None:
                self.seen.append(j)
                self._in_map.add(j)
                m = self.start[j] if self.start is not None else fit.mean
                placed.append((j, np.asarray(m, dtype=float), [f for _, _, f in self.held[j]]))
                del self.held[j]
        return placed

    def _fit(self, j: int, k: int, guess, filt_mean, filt_cov):
        """Where landmark ``j``'s held sightings place it (``sensor.place``: trilateration
        of ranges, triangulation of bearings; ``None`` while they do not)."""
        if self.lag is not None:  # the oldest pose of the window is k - lag + 1 or later
            self.held[j] = [h for h in self.held[j] if h[0] > k - self.lag]
        held = self.held[j]
        steps = np.array([s for s, _, _ in held])
        rows = np.array([i for _, i, _ in held])
        poses = np.where((steps == k)[:, None], np.asarray(guess, dtype=float), filt_mean[steps])
        prev = np.maximum(steps - 1, 0)
        covs = np.where(
            (steps == k)[:, None, None], filt_cov[prev, :2, :2], filt_cov[steps, :2, :2]
        )
        return self.sensor.place(
            poses,
            self.data.measurement_value[rows],
            self.data.measurement_cov[rows, 0, 0],
            covs if k else None,
        )


def arrivals_for(data: Dataset, landmarks: np.ndarray, start: dict | None, lag: float | None):
    """The strategy of ``data``'s sensor: :class:`PlacedOnSight` where one measurement places
    a landmark (``Sensor.places``), else :class:`HeldSightings`."""
    if models.sensor_model(data.sensor).places:
        return PlacedOnSight(data, landmarks, start)
    return HeldSightings(data, landmarks, start, lag)
