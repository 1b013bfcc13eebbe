"""One EKF over one dataset, advanced a step at a time: the engine of :func:`~dbnslam.ekf.run`
and of :class:`~dbnslam.ekf.Stepper`.

:meth:`Filter.step` is step ``k`` of section 2.2 as a generator of its stages, in the section's
order: prediction (eqs. 2.20-2.22), data association (figs. 2.10-2.11), update (2.23-2.29),
initialization of the new landmarks (2.16-2.19).  It yields ``(Stage, what the stage
computed)`` after each stage that did something, with the state already changed, so a consumer
that stops after a stage sees exactly the run's numbers up to there.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np

from .. import models
from ..datasets import UNKNOWN, Dataset, check_dataset
from ..errors import EKFError, EKFOptionError
from ..joint import JointGaussian
from ..stage import Stage
from .association import AssociationRecord, Decision, LandmarkIds, associate
from .cloning import ClonedPoses, ClonedRanges
from .delayed import DelayedRanges, insert_landmark
from .linearization import Linearization
from .options import EKFOptions
from .stages import Initialization, Prediction, _initialize, _predict, individual_d2
from .state import ROBOT, EKFState
from .updates import choose

__all__ = ["Filter"]

_USED = (Decision.KNOWN, Decision.MATCHED)


class Filter:
    """The EKF of ``data`` under ``options`` (an :class:`~dbnslam.ekf.EKFOptions`, default the
    dissertation's), from the prior.

    Attributes
    ----------
    state
        The :class:`~dbnslam.ekf.EKFState`: mean ``(n,)`` and covariance ``(n, n)``, global
        frame, robot first, then landmarks in order of first sighting.
    options
        The options, resolved for ``data`` (``association`` decided, defaults filled in).
    nis, nis_dof
        ``(K + 1,)`` the NIS of each step's updates and its degrees of freedom (NaN, 0 before).
    stage_seconds
        ``(K + 1, 4)`` wall time of prediction, association, update, initialization per step
        (:data:`dbnslam.stage.STEP_ORDER`).
    log
        The :class:`~dbnslam.ekf.AssociationRecord` of every measurement so far.

    Raises
    ------
    EKFOptionError
        when ``options`` is not an EKFOptions or does not fit ``data`` (the ideal EKF without
        truth, range-only data without known association, an option the data would ignore:
        :meth:`EKFOptions.check_applies <dbnslam.ekf.EKFOptions.check_applies>`).
    """

    def __init__(self, data: Dataset, options: EKFOptions | None = None, *, where: str = "ekf"):
        check_dataset(data, where)
        if options is None:
            options = EKFOptions()
        if not isinstance(options, EKFOptions):
            raise EKFOptionError(
                f"{where}: options must be an ekf.EKFOptions, not {type(options).__name__}"
            )
        options.check_applies(data.sensor, data.known_association, data.name)
        self.data = data
        self.options = options.resolved(data.known_association)
        self.sensor = models.sensor_model(data.sensor)
        self._association = options.association_options(data.known_association)
        if (
            self._association.method == "known"
            and data.num_measurements
            and not np.any(data.measurement_landmark != UNKNOWN)
        ):
            raise EKFOptionError(
                f"{where}: association 'known' needs landmark ids, and dataset {data.name!r} "
                "has none; use 'jcbb' or 'nn'"
            )
        self._delayed = self._waiting_sightings(where)
        self._clones = self._delayed is not None and self._delayed.keeps_clones
        self._linearization = Linearization(self.options.linearization, data, where)
        self._update = choose(self.options)
        K = data.num_steps
        capacity = max(data.num_landmarks or 0, 16)
        self.state = EKFState(data.prior_mean, data.prior_cov, capacity=capacity)
        self.nis, self.nis_dof = np.full(K + 1, np.nan), np.zeros(K + 1, dtype=int)
        self.stage_seconds = np.zeros((K + 1, 4))
        self.log: list[AssociationRecord] = []
        known = data.measurement_landmark[data.measurement_landmark != UNKNOWN]
        self._ids = LandmarkIds.after(known)

    def _waiting_sightings(self, where: str) -> DelayedRanges | None:
        if self.sensor.places:  # one measurement places a landmark (eq. 2.18)
            return None
        what = self.sensor.measured  # "range", "bearing"
        if self.options.association != "known":
            raise EKFOptionError(
                f"{where}: {what}-only data need known association (got "
                f"{self.options.association!r}): a single {what} cannot tell which landmark it "
                "came from"
            )
        if self.sensor.initialization != "trilateration":  # the poses wait in the state
            return ClonedPoses(self.sensor)
        if self.options.range_initialization == "cloning":  # the positions wait in the state
            return ClonedRanges()
        return DelayedRanges()  # a landmark waits for its ranges to place it (trilateration)

    def waiting(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """``{landmark: (poses (n, 3), values (n,))}`` of the landmarks (bearing-only) whose
        sightings wait in clones of the poses they were taken at (the clones as the state holds
        them now, global frame; :mod:`.cloning`); empty for other data."""
        if isinstance(self._delayed, ClonedPoses):
            return self._delayed.sightings(self.state)
        return {}

    def joint(self, k: int) -> JointGaussian:
        """A copy of the state as the joint Gaussian after step ``k`` (the clones of
        range-only landmarks still waiting, :mod:`.cloning`, marginalized out)."""
        s = self.state
        ids = np.array(s.landmark_ids, dtype=int)
        if self._clones and np.any(ids < 0):
            kept = ids[ids >= 0]
            rows = np.r_[0:3, [s.landmark_start(j) + a for j in kept for a in (0, 1)]].astype(int)
            return JointGaussian(k, s.mean[rows], s.cov[np.ix_(rows, rows)], kept)
        return JointGaussian(k, s.mean.copy(), s.cov.copy(), ids)

    # ------------------------------------------------------------------------- one step

    def step(self, k: int) -> Iterator[tuple[Stage, object]]:
        """Step ``k``'s stages (module docstring): yields ``(Stage.PREDICTION, Prediction)``
        (``k >= 1``), ``(Stage.ASSOCIATION, [AssociationRecord])`` (when a measurement is
        matched to a landmark of the map), ``(Stage.UPDATE, [Update])`` and
        ``(Stage.INITIALIZATION, [Initialization])`` (also, with an empty or shorter list,
        where sightings of landmarks that one sighting does not place wait for more: the
        DBN's initialization of the landmark, before the state holds it).  The step is
        finished, and the state checked, when the generator is exhausted."""
        laps = _Laps(self.stage_seconds[k])
        if self._clones:  # what the clones' placement test uses
            self._previous_rr = self.state.cov[0:2, 0:2].copy()
        if k:
            prediction = self._predict(k)
            laps.lap(0)
            yield Stage.PREDICTION, prediction
            laps.restart()
        rows = self.data.measurement_slice(k)
        if rows.stop > rows.start:
            z, R = self.data.measurement_value[rows], self.data.measurement_cov[rows]
            records = self._associate(k, rows, z, R)
            laps.lap(1)
            if used := [i for i, r in enumerate(records) if r.decision in _USED]:
                yield Stage.ASSOCIATION, records  # a stage once the map is involved (fig. 2.10)
                laps.restart()
                updates = self._updates(k, records, used, z, R)
                laps.lap(2)
                yield Stage.UPDATE, updates
                laps.restart()
            initializations = self._initialize(k, records, z, R)
            laps.lap(3)
            waited = self._delayed is not None and any(r.decision is Decision.NEW for r in records)
            if initializations or waited:  # a landmark joined, or its sightings wait for more
                yield Stage.INITIALIZATION, initializations
            self.log.extend(records)
            self._check_finite()
        else:  # a prediction alone changes the robot's rows only
            self._check_finite(robot_only=True)

    def _predict(self, k: int) -> Prediction:
        """Eqs. 2.20-2.22 with ``u_k``."""
        u, lin = self.data.odometry[k - 1], self._linearization
        jacobians = None if lin.standard else lin.motion(k, self.state.mean[ROBOT].copy(), u)
        Q = self.data.odometry_cov[k - 1]
        return _predict(self.state, u, Q, self.options.propagation, jacobians)

    def _associate(self, k: int, rows: slice, z, R) -> list[AssociationRecord]:
        """Figs. 2.10-2.11: each measurement of step ``k`` to a landmark, a new one, or none."""
        ids = self.data.measurement_landmark[rows]
        return associate(
            self.state,
            self.sensor,
            z,
            R,
            [None if j == UNKNOWN else int(j) for j in ids],
            options=self._association,
            ids=self._ids,
            step=k,
            first_measurement=rows.start,
            distances=self._association.method != "known",
        )

    def _updates(self, k: int, records: list, used: list[int], z, R) -> list:
        """Eqs. 2.23-2.29 with the associated measurements, together or one at a time; the
        records of known ids get their individual distance from the update's ``S``."""
        groups = [used] if self.options.batch else [[i] for i in used]
        updates, total, dof = [], 0.0, 0
        for g in groups:
            landmarks = [records[i].landmark for i in g]
            lin = self._linearization
            z_g, R_g = (z, R) if len(g) == len(z) else (z[g], R[g])
            out = self._update(self.state, self.sensor, z_g, R_g, landmarks, lin, k)
            updates.append(out)
            total, dof = total + out.nis, dof + out.dof
            if self._association.method == "known":  # individual compatibility, from S
                for i, d2 in zip(g, individual_d2(out).tolist(), strict=True):
                    r = records[i]  # the constructor: dataclasses.replace costs 3x as much
                    records[i] = AssociationRecord(
                        r.step, r.measurement, r.landmark, d2, r.decision
                    )
        self.nis[k], self.nis_dof[k] = total, dof
        return updates

    def _initialize(self, k: int, records: list, z, R) -> list[Initialization]:
        """Eqs. 2.16-2.19 for the measurements that start a landmark (range-only: once its
        buffered ranges place it)."""
        out, seen, lin = [], set(), self._linearization
        for i in (i for i, r in enumerate(records) if r.decision is Decision.NEW):
            lm = records[i].landmark
            if self._delayed is not None:
                if self._clones:
                    placed = self._delayed.add(self.state, lm, z[i], R[i], k, self._previous_rr)
                else:
                    placed = self._delayed.add(self.state, lm, z[i], R[i])
                    if placed is not None:
                        insert_landmark(self.state, lm, placed)
                if placed is not None:
                    lin.added(lm, self.state.mean[self.state.landmark_slice(lm)].copy())
                    out.append(placed)
                continue
            if lm in seen:
                raise EKFError(f"landmark {lm} is first seen twice in one step (inconsistent ids)")
            seen.add(lm)
            at = None if lin.standard else lin.initialization(k, self.sensor, lm)
            propagation = self.options.propagation
            init = _initialize(self.state, self.sensor, z[i], R[i], lm, propagation, at)
            lin.added(lm, init.mean)
            out.append(init)
        return out

    def _check_finite(self, robot_only: bool = False) -> None:
        """:class:`EKFError` naming the first part of the state that is not finite (the mean,
        and the robot's covariance rows; ``robot_only``: only the robot's mean changed)."""
        x, P = self.state.mean, self.state.storage  # the robot's rows: current as stored
        head = x[0] + x[1] + x[2] if robot_only else x.sum()  # inf - inf is nan: caught too
        if math.isfinite(head + P[ROBOT].sum()):  # finite entries, unless the sum overflowed
            return
        if np.all(np.isfinite(x)) and np.all(np.isfinite(P[ROBOT])):
            return
        bad = np.flatnonzero(~np.isfinite(x))
        ids = self.state.landmark_ids
        where = "robot" if bad.size == 0 or bad[0] < 3 else f"landmark {ids[(bad[0] - 3) // 2]}"
        raise EKFError(f"the state is not finite ({where})")


class _Laps:
    """Wall time per stage into one row of ``stage_seconds``; the time a consumer of the
    generator spends between stages is not counted."""

    def __init__(self, row: np.ndarray):
        self.row, self.last = row, time.perf_counter()

    def lap(self, column: int) -> None:
        now = time.perf_counter()
        self.row[column] += now - self.last
        self.last = now

    def restart(self) -> None:
        self.last = time.perf_counter()
