"""Running the EKF over a dataset: the four stages per step, results in global coordinates."""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from .. import checks, models
from ..datasets import UNKNOWN, Dataset
from ..errors import EKFError, EKFOptionError, InvalidArgument
from ..joint import JointGaussian, select_steps
from ..progress import progress_bar
from .association import AssociationOptions, AssociationRecord, Decision, LandmarkIds, associate
from .delayed import DelayedRanges, insert_landmark
from .invariant import ERRORS
from .invariant import update as invariant_update
from .linearization import Linearization
from .result import EKFResult
from .stages import (
    COVARIANCE_FORMS,
    PROPAGATIONS,
    _initialize,
    _predict,
    _update,
    individual_d2,
)
from .state import ROBOT, EKFState
from .unscented import unscented_update

__all__ = ["run", "stages"]


def _joint_steps(K: int, joint_every, joint_steps) -> set[int]:
    try:
        return select_steps(K, joint_every, joint_steps)
    except InvalidArgument as exc:
        raise EKFOptionError(f"ekf.run: {exc}") from None


@dataclass(frozen=True, kw_only=True)
class _Settings:
    """The options of one run, as :func:`run` documents them."""

    propagation: str
    association: AssociationOptions
    batch: bool
    covariance_form: str
    delayed: DelayedRanges | None = None  # range-only: landmarks wait for trilateration
    linearization: Linearization | None = None  # where the Jacobians are evaluated
    iterations: int = 1  # of the update (Bell & Cathey's iterated EKF when > 1)
    unscented_update: bool = False  # UKF-SLAM's update (unscented.unscented_update)
    error: str = "additive"  # or "right-invariant" (invariant.update)
    tolerance: float = 1e-10


@dataclass
class _Record:
    """What the run writes per step: NIS and its dof, stage times, the association log."""

    nis: np.ndarray
    dof: np.ndarray
    timing: np.ndarray  # predict, associate, update, initialize
    log: list[AssociationRecord] = field(default_factory=list)


def _snapshot(state: EKFState, step: int) -> JointGaussian:
    return JointGaussian(
        step, state.mean.copy(), state.cov.copy(), np.array(state.landmark_ids, dtype=int)
    )


def run(
    data: Dataset,
    *,
    propagation: str = "first-order",
    association: str | None = None,
    gate: float = 0.99,
    new_landmark: float = 0.9999,
    batch: bool = True,
    covariance_form: str = "cholesky",
    linearization: str = "estimate",
    iterations: int = 1,
    tolerance: float = 1e-10,
    unscented_update: bool = False,
    error: str = "additive",
    joint_every: int | None = None,
    joint_steps: Iterable[int] | None = None,
    progress: bool | None = None,
) -> EKFResult:
    """Run the dissertation's EKF-SLAM over ``data``.

    Per step ``k``: predict with ``u_k`` (k >= 1), associate the measurements taken at ``x_k``,
    update with the associated ones (in one batch, or one at a time with ``batch=False``), then
    initialize the new landmarks.  With the range-only sensor a landmark cannot be initialized
    from one range: its ranges wait in :class:`~dbnslam.ekf.delayed.DelayedRanges` until they
    place it (:mod:`dbnslam.trilateration`), and association must be ``"known"``.

    Parameters
    ----------
    propagation
        ``"first-order"`` (the dissertation) or ``"unscented"`` for prediction and landmark
        initialization.
    association
        ``"known"`` (default when every measurement has an id), ``"nn"`` or ``"jcbb"`` (the
        default otherwise); ``gate`` and ``new_landmark`` are its chi-square confidences.
    linearization
        Where the Jacobians are evaluated (:mod:`dbnslam.ekf.linearization`):
        ``"estimate"`` (the dissertation's EKF), ``"truth"`` (the ideal EKF, simulation only),
        ``"first-estimates"`` (the FEJ-EKF) or ``"observability-constrained"`` (the OC-EKF);
        first-order propagation only.
    unscented_update
        With ``propagation="unscented"``, the UKF-SLAM of Martinez-Cantin & Castellanos (2005):
        the update from sigma points over the robot and the landmarks involved
        (:func:`~dbnslam.ekf.unscented.unscented_update`), still one ``O(n^2)`` covariance update.
    error
        ``"additive"`` (the dissertation's EKF) or ``"right-invariant"``: the invariant EKF-SLAM
        of Barrau & Bonnabel (2015), whose update moves the mean along the group's exponential
        and carries the covariance to the new estimate's error coordinates
        (:mod:`dbnslam.ekf.invariant`); reported in global coordinates like every run.
        First-order propagation, the estimate's linearization and one iteration only.
    iterations, tolerance
        ``iterations > 1`` iterates each update (the iterated EKF of Bell & Cathey 1993,
        :func:`~dbnslam.ekf.stages._update`) until the step is below ``tolerance``.
    covariance_form
        ``"cholesky"`` (default, the Joseph form in its Cholesky factor) or ``"joseph"`` (the
        literal Joseph product), see :func:`~dbnslam.ekf.stages.update`.
    joint_every, joint_steps
        Also keep the full joint Gaussian every ``joint_every`` steps and at ``joint_steps``
        (the final step is always kept).
    progress
        Progress bar on stderr; default: only when stderr is a terminal.

    Raises
    ------
    EKFError
        naming the step and landmark when an innovation covariance is not positive definite,
        the state is no longer finite, or the dataset is inconsistent with the options.
    """
    settings, sensor = _configure(
        data,
        propagation=propagation,
        association=association,
        gate=gate,
        new_landmark=new_landmark,
        batch=batch,
        covariance_form=covariance_form,
        linearization=linearization,
        iterations=iterations,
        tolerance=tolerance,
        unscented_update=unscented_update,
        error=error,
    )
    K = data.num_steps
    keep = _joint_steps(K, joint_every, joint_steps)
    state, record, ids = _start(data)
    pose_mean, pose_cov = np.empty((K + 1, 3)), np.empty((K + 1, 3, 3))
    joints: dict[int, JointGaussian] = {}
    bar = progress_bar(K + 1, f"EKF {data.name}", progress)
    started = time.perf_counter()
    # overflow in a diverging run is caught by the finiteness checks, which name the step
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            for k in range(K + 1):
                try:
                    for _ in stages(data, k, state, sensor, settings, record, ids):
                        pass
                except EKFError as exc:
                    raise EKFError(f"step {k} (pose id {data.pose_ids[k]}): {exc}") from None
                pose_mean[k], pose_cov[k] = state.mean[ROBOT], state.cov[ROBOT, ROBOT]
                if k in keep:
                    joints[k] = _snapshot(state, k)
                bar.update()
        finally:
            bar.close()
    elapsed = time.perf_counter() - started
    return EKFResult(
        dataset=data.name,
        sensor=data.sensor,
        pose_ids=data.pose_ids.copy(),
        pose_mean=pose_mean,
        pose_cov=pose_cov,
        nis=record.nis,
        nis_dof=record.dof,
        association=tuple(record.log),
        final=joints[K],
        joints=joints,
        stage_seconds=record.timing,
        seconds=elapsed,
        options=asdict(settings),
    )


def _configure(
    data: Dataset,
    *,
    propagation,
    association,
    gate,
    new_landmark,
    batch,
    covariance_form,
    linearization,
    iterations,
    tolerance,
    unscented_update,
    error,
) -> tuple[_Settings, models.Sensor]:
    """:func:`run`'s options checked against ``data`` (the errors it documents)."""
    checks.dataset(data, "ekf.run")
    if association is None:
        association = "known" if data.known_association else "jcbb"
    for name, value, choices in (
        ("propagation", propagation, PROPAGATIONS),
        ("covariance_form", covariance_form, COVARIANCE_FORMS),
        ("error", error, ERRORS),
    ):
        if value not in choices:
            raise EKFOptionError(f"ekf.run: unknown {name} {value!r}; choose from {choices}")
    sensor = models.sensor_model(data.sensor)
    options = AssociationOptions(association, gate, new_landmark)  # validated once, here
    delayed = None
    if sensor.kind == "range":
        if association != "known":
            raise EKFOptionError(
                f"ekf.run: range-only data need known association (got {association!r}): a "
                "single range cannot tell which beacon it came from"
            )
        delayed = DelayedRanges()
    lin = Linearization(linearization, data)
    if not lin.standard and propagation != "first-order":
        raise EKFOptionError(
            f"ekf.run: linearization {linearization!r} needs propagation='first-order'"
        )
    if (
        isinstance(iterations, bool)
        or not isinstance(iterations, int | np.integer)
        or (iterations < 1)
    ):
        raise EKFOptionError(f"ekf.run: iterations must be a whole number >= 1, got {iterations!r}")
    if not (isinstance(tolerance, int | float) and tolerance > 0):
        raise EKFOptionError(f"ekf.run: tolerance must be a positive number, got {tolerance!r}")
    if unscented_update and (propagation != "unscented" or not lin.standard or iterations > 1):
        raise EKFOptionError(
            "ekf.run: unscented_update needs propagation='unscented', the estimate's "
            "linearization and one iteration"
        )
    if error != "additive" and (
        propagation != "first-order" or not lin.standard or iterations > 1 or unscented_update
    ):
        raise EKFOptionError(
            f"ekf.run: error {error!r} needs propagation='first-order', the estimate's "
            "linearization and one iteration"
        )
    return _Settings(
        propagation=propagation,
        association=options,
        batch=batch,
        covariance_form=covariance_form,
        delayed=delayed,
        linearization=lin,
        iterations=int(iterations),
        tolerance=tolerance,
        unscented_update=bool(unscented_update),
        error=error,
    ), sensor


def _start(data: Dataset) -> tuple[EKFState, _Record, LandmarkIds]:
    """The state at the prior, an empty record and the id source for new landmarks."""
    K = data.num_steps
    capacity = max(data.num_landmarks or 0, 16)
    state = EKFState(data.prior_mean, data.prior_cov, capacity=capacity)
    record = _Record(np.full(K + 1, np.nan), np.zeros(K + 1, dtype=int), np.zeros((K + 1, 4)))
    ids = LandmarkIds.after(data.measurement_landmark[data.measurement_landmark != UNKNOWN])
    return state, record, ids


def stages(
    data, k, state, sensor, settings: _Settings, record: _Record, ids: LandmarkIds
) -> Iterator[tuple[str, object]]:
    """Step ``k`` of :func:`run`, one stage at a time: yields ``(stage, what it computed)``
    after each stage that did something, with the state changed in place - ``("prediction",
    Prediction)`` (k >= 1), ``("data association", [AssociationRecord])`` (when a measurement
    is matched to a landmark of the map), ``("update",
    [Update])`` and ``("initialization", [Initialization])``.  The step is finished (and the
    state checked) when the generator is exhausted; :func:`run` exhausts it at every step, so a
    consumer that stops after a stage sees exactly the run's numbers up to there."""
    t0 = time.perf_counter()
    lin = settings.linearization
    if k:
        u = data.odometry[k - 1]
        jac = None if lin.standard else lin.motion(k, state.mean[ROBOT].copy(), u)
        prediction = _predict(state, u, data.odometry_cov[k - 1], settings.propagation, jac)
        yield "prediction", prediction
    t1 = time.perf_counter()
    record.timing[k, 0] = t1 - t0
    rows = data.measurement_slice(k)
    if rows.stop > rows.start:
        z, R = data.measurement_value[rows], data.measurement_cov[rows]
        method = settings.association.method
        records = associate(
            state,
            sensor,
            z,
            R,
            [None if j == UNKNOWN else int(j) for j in data.measurement_landmark[rows]],
            options=settings.association,
            ids=ids,
            step=k,
            first_measurement=rows.start,
            distances=method != "known",
        )
        t2 = time.perf_counter()
        used = [
            i for i, r in enumerate(records) if r.decision in (Decision.KNOWN, Decision.MATCHED)
        ]
        if used:  # a stage of its own once something is matched to the map (fig. 2.10)
            yield "data association", records
            t2 = time.perf_counter()
        updates, initializations = [], []
        if used:
            groups = [used] if settings.batch else [[i] for i in used]
            total, n = 0.0, 0
            for g in groups:
                landmarks = [records[i].landmark for i in g]
                at = null = None
                if not lin.standard:
                    at = lin.measurement(k, state.mean[ROBOT], landmarks)
                    null = lin.nullspace(k, state.mean[ROBOT], landmarks)
                if settings.unscented_update:
                    out = unscented_update(
                        state, sensor, z[g], R[g], landmarks, settings.covariance_form
                    )
                elif settings.error == "right-invariant":
                    out = invariant_update(
                        state, sensor, z[g], R[g], landmarks, settings.covariance_form
                    )
                else:
                    out = _update(
                        state,
                        sensor,
                        z[g],
                        R[g],
                        landmarks,
                        settings.covariance_form,
                        at,
                        settings.iterations,
                        settings.tolerance,
                        null,
                    )
                updates.append(out)
                total, n = total + out.nis, n + out.dof
                if method == "known":  # individual compatibility, from S
                    for i, d2 in zip(g, individual_d2(out), strict=True):
                        records[i] = replace(records[i], d2=float(d2))
            record.nis[k], record.dof[k] = total, n
            yield "update", updates
        t3 = time.perf_counter()
        new = [i for i, r in enumerate(records) if r.decision is Decision.NEW]
        seen = set()
        for i in new:
            lm = records[i].landmark
            if settings.delayed is not None:  # range-only: placed once its ranges determine it
                if (placed := settings.delayed.add(state, lm, z[i], R[i])) is not None:
                    insert_landmark(state, lm, placed)
                    lin.added(lm, placed.mean)
                    initializations.append(placed)
                continue
            if lm in seen:
                raise EKFError(f"landmark {lm} is first seen twice in one step (inconsistent ids)")
            seen.add(lm)
            at = None if lin.standard else lin.initialization(k, sensor, lm)
            init = _initialize(state, sensor, z[i], R[i], lm, settings.propagation, at)
            lin.added(lm, init.mean)
            initializations.append(init)
        if initializations:
            yield "initialization", initializations
        record.timing[k, 1:] = t2 - t1, t3 - t2, time.perf_counter() - t3
        record.log.extend(records)
    x, P = state.mean, state.cov
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P[ROBOT]))):
        bad = np.flatnonzero(~np.isfinite(x))
        where = (
            "robot"
            if bad.size == 0 or bad[0] < 3
            else f"landmark {state.landmark_ids[(bad[0] - 3) // 2]}"
        )
        raise EKFError(f"the state is not finite ({where})")
