"""The compiled engine: :func:`dbnslam.ekf.run`'s steps on the kernels of :mod:`.kernels`.

The readable stages (:mod:`dbnslam.ekf.stages`, driven by :meth:`Filter.step
<dbnslam.ekf.Filter.step>`) are the definition.  This engine drives the *same*
:class:`~dbnslam.ekf.Filter` - its state, its linearization points, its association log - and
runs a step on the kernels where the step is made only of what they compute: the prediction,
the update with sightings of landmarks in the state, and the initialization of landmarks one
sighting places.  Every other step (a landmark whose sightings wait for more, a measurement
without an id, a landmark first seen twice in one step) runs the readable
:meth:`Filter.step <dbnslam.ekf.Filter.step>` on that same state, so the run is the readable
run's to rounding (tests/test_compiled_ekf.py holds them to 1e-10).

What has kernels (:func:`unsupported` names what has not): first-order propagation, the
standard update (at the estimate, the truth, the first estimates, or observability-constrained),
the iterated and the right-invariant updates, all in the Cholesky form, with known
association, for the sensors with a :attr:`~dbnslam.models.Sensor.kernel`.  The stage times of
a compiled step are its prediction and its update with the initializations (association is not
timed apart).
"""

from __future__ import annotations

import math
import sys
import threading
import time

import numpy as np

from ..datasets import UNKNOWN
from ..errors import EKFOptionError
from ..lazy import lazy_import
from .association import AssociationRecord, Decision
from .filter import Filter
from .invariant import _headings
from .stages import individual_d2
from .state import ROBOT

__all__ = ["ENGINES", "CompiledSteps", "compiled_engine", "unsupported", "warm_up"]

#: :func:`dbnslam.ekf.run`'s engines: the readable stages, the kernels, or the kernels where
#: the options have them (the readable stages elsewhere).
ENGINES = ("readable", "compiled", "auto")

_kernels = lazy_import("dbnslam.ekf.kernels")  # numba, loaded by the first compiled run
_NO_POINTS, _NO_NULLSPACE = np.zeros((0, 2)), np.zeros((0, 5, 3))


def compiled_engine(filt: Filter, engine: str, progress: bool | None, where: str) -> bool:
    """Whether ``filt`` runs on the kernels with ``engine`` (:data:`ENGINES`), the kernels
    loaded (:func:`warm_up`) when it does; :class:`EKFOptionError` for an unknown engine, and
    for ``"compiled"`` with options the kernels do not cover (:func:`unsupported`)."""
    if engine not in ENGINES:
        raise EKFOptionError(f"{where}: unknown engine {engine!r}; choose from {ENGINES}")
    if engine == "readable":
        return False
    missing = unsupported(filt)
    if engine == "compiled" and missing:
        raise EKFOptionError(
            f"{where}: the compiled engine has no kernel for {missing}; use engine='readable'"
        )
    if missing is None:
        warm_up(progress)
    return missing is None


def unsupported(filt: Filter) -> str | None:
    """What in ``filt``'s options or data the kernels do not compute, ``None`` if nothing."""
    o = filt.options
    if filt.sensor.kernel is None:
        return f"sensor {filt.sensor.kind!r} (it has no kernel)"
    if o.propagation != "first-order":
        return f"propagation {o.propagation!r}"
    if o.update not in ("standard", "iterated", "invariant"):
        return f"update {o.update!r}"
    if o.covariance_form != "cholesky":
        return f"covariance_form {o.covariance_form!r}"
    if o.association != "known":
        return f"association {o.association!r}"
    return None


class CompiledSteps:
    """The steps of one run of ``filt`` on the kernels (:meth:`step`); made once per run (it
    keeps writable copies of the data's arrays: numba compiles one version per array flag,
    and a dataset's arrays are read-only)."""

    def __init__(self, filt: Filter):
        data, o = filt.data, filt.options
        self.filt, self.state, self.lin = filt, filt.state, filt._linearization
        self.kind, self.places = filt.sensor.kernel, filt.sensor.places
        self.z, self.R = _own(data.measurement_value), _own(data.measurement_cov)
        self.u, self.Q = _own(data.odometry), _own(data.odometry_cov)
        self.ids = data.measurement_landmark
        self.iterations, self.tolerance = int(o.iterations or 1), float(o.tolerance or 0.0)
        self.invariant, self.batch = o.update == "invariant", o.batch

    def step(self, k: int) -> bool:
        """Step ``k`` on the kernels; ``False`` (nothing done) where it needs the readable
        stages (module docstring)."""
        filt, state = self.filt, self.state
        rows = filt.data.measurement_slice(k)
        ids = self.ids[rows].tolist()
        new = [j for j in ids if j not in state]
        if UNKNOWN in ids or (self.places and len(set(new)) < len(new)):
            return False
        laps = filt.stage_seconds[k]
        t0 = time.perf_counter()
        state.make_symmetric()  # the kernels read the whole matrix (a readable step's stale half)
        if filt._clones:  # what the clones' placement test reads (as Filter.step)
            filt._previous_rr = state.cov[0:2, 0:2].copy()
        if k:
            self._predict(k)
        t1 = time.perf_counter()
        laps[0] += t1 - t0
        if not ids:
            filt._check_finite(robot_only=True)
            return True
        z, R = self.z[rows], self.R[rows]
        d2 = [math.nan] * len(ids)
        if used := [i for i, j in enumerate(ids) if j not in new]:
            self._updates(k, ids, used, z, R, d2)
        records = [
            AssociationRecord(k, rows.start + i, j, d2[i], Decision.NEW if j in new else _KNOWN)
            for i, j in enumerate(ids)
        ]
        t2 = time.perf_counter()
        laps[2] += t2 - t1
        if new and self.places:
            for i in (i for i, j in enumerate(ids) if j in new):
                self._initialize(k, ids[i], z[i], R[i])
        elif new:  # sightings that wait for more (readable: trilateration, clones)
            filt._initialize(k, records, z, R)
        laps[3] += time.perf_counter() - t2
        filt.log.extend(records)
        if not _kernels.finite(state._x, state._P, state.size):
            filt._check_finite()  # names what is not finite
        return True

    def _predict(self, k: int) -> None:
        """Eqs. 2.20-2.22 with ``u_k`` (the variants' ``F``, ``G`` from the linearization)."""
        state, lin, u = self.state, self.lin, self.u[k - 1]
        given = None if lin.standard else lin.motion(k, state.mean[ROBOT].copy(), u)
        F, G = (_SCRATCH_F, _SCRATCH_G) if given is None else map(_own, given)
        _kernels.predict(state._x, state._P, state.size, u, self.Q[k - 1], F, G, given is not None)

    def _updates(self, k: int, ids: list, used: list[int], z, R, d2: list) -> None:
        """Eqs. 2.23-2.29 with the sightings ``used``, together or one at a time (as
        :meth:`Filter._updates`); each sighting's own distance into ``d2``."""
        groups = [used] if self.batch else [[i] for i in used]
        total, dof = 0.0, 0
        for g in groups:
            whole = len(g) == len(z)
            z_g, R_g = (z, R) if whole else (z[g], R[g])
            nis, found = self._update(k, z_g, R_g, ids if whole else [ids[i] for i in g])
            total, dof = total + nis, dof + z_g.size
            for i, value in zip(g, found, strict=True):
                d2[i] = value
        self.filt.nis[k], self.filt.nis_dof[k] = total, dof

    def _update(self, k: int, z, R, landmarks: list[int]) -> tuple[float, list]:
        """One update on the kernel, ``(nis, individual d2 (p,))``; where the kernel declines
        (a Jacobian undefined, ``S`` not finite or not positive definite) the readable update
        runs on the untouched state and raises the error it names."""
        state, lin = self.state, self.lin
        n = state.size
        at = nullspace = None
        if not lin.standard:
            pose = state.mean[ROBOT]
            at = lin.measurement(k, pose, landmarks)
            nullspace = lin.nullspace(k, pose, landmarks)
        at_pose, at_m = (_SCRATCH_POSE, _NO_POINTS) if at is None else map(_own, at)
        heading = np.zeros(n, dtype=bool)
        if state.heading_ids:
            heading[_headings(state)] = True
        slot = state._slot
        starts = np.array([slot[j] for j in landmarks], dtype=np.int64)
        d2 = np.empty(len(landmarks))
        status, nis = _kernels.update(
            state._x, state._P, n, self.kind, z, R, starts, at_pose, at_m, at is not None,
            _NO_NULLSPACE if nullspace is None else _own(nullspace), nullspace is not None,
            self.iterations, self.tolerance, self.invariant, heading, d2,
        )  # fmt: skip
        if status != _OK:  # the readable stage names the problem (or, at a rounding's edge,
            filt = self.filt  # updates)
            out = filt._update(state, filt.sensor, z, R, landmarks, lin, k)
            return out.nis, individual_d2(out).tolist()
        return nis, d2.tolist()

    def _initialize(self, k: int, landmark: int, z, R) -> None:
        """Eqs. 2.16-2.19 for a landmark one sighting places."""
        state, lin = self.state, self.lin
        at = None if lin.standard else lin.initialization(k, self.filt.sensor, landmark)
        start = state.append_landmark(landmark)
        at_pose, at_z = (_SCRATCH_POSE, z) if at is None else map(_own, at)
        mean = _kernels.initialize(
            state._x, state._P, start, self.kind, z, R, at_pose, at_z, at is not None
        )
        lin.added(landmark, mean)


_KNOWN = Decision.KNOWN
_OK = 0  # kernels.OK, without loading numba to read it
_SCRATCH_F, _SCRATCH_G, _SCRATCH_POSE = np.empty((3, 3)), np.empty((3, 3)), np.empty(3)


def _own(a) -> np.ndarray:
    """A writable C-ordered float copy (numba compiles a version per array flag: a dataset's
    read-only arrays would be a second one)."""
    return np.array(a, dtype=float, order="C")


def warm_up(progress: bool | None = None) -> float:
    """Load the kernels (compiled once per machine into :func:`.kernels.cache_directory`,
    then read from it); returns the seconds it took.  When it takes longer than a second
    (the first time), ``compiling the EKF kernels (once)`` is said on stderr (``progress``:
    default when stderr is a terminal; ``True`` always; ``False`` never).  Once they are
    loaded in this process it returns at once (every run of a Monte Carlo calls it)."""
    if _LOADED:
        return 0.0
    say = sys.stderr.isatty() if progress is None else progress
    started = time.perf_counter()
    timer = threading.Timer(
        1.0, lambda: print("compiling the EKF kernels (once) ...", file=sys.stderr, flush=True)
    )
    if say:
        timer.start()
    try:
        _exercise()
    finally:
        timer.cancel()
    _LOADED.append(True)
    return time.perf_counter() - started


_LOADED: list[bool] = []  # non-empty once warm_up has loaded the kernels in this process


def _exercise() -> None:
    """Call every kernel once with the argument types the engine passes (numba compiles one
    version per type signature: these are the only ones)."""
    k = _kernels
    x, P = np.zeros(7), np.eye(7)
    F, G = np.eye(3), np.eye(3)
    k.predict(x, P, 3, np.zeros(3), np.eye(3), F, G, False)
    k.finite(x, P, 3)
    z, R = np.array([[0.1, 1.0]]), np.eye(2)[None] * 0.01
    k.initialize(x, P, 3, k.RANGE_BEARING, z[0], R[0], x[:3].copy(), z[0], False)
    k.update(
        x, P, 5, k.RANGE_BEARING, z, R, np.array([3], dtype=np.int64), x[:3].copy(),
        _NO_POINTS, False, _NO_NULLSPACE, False, 1, 0.0, False, np.zeros(5, dtype=bool),
        np.empty(1),
    )  # fmt: skip
