"""The one estimate type every estimator's result is compared as, whoever produced it.

An :class:`Estimate` holds what a SLAM estimator claims about the DBN of a dataset, in the
toolkit's global coordinates (``[x, y, theta]`` in metres and radians, landmarks ``[mx, my]``,
every covariance global; DESIGN.md): the pose at every step it covers, the landmarks, the
joint over the last pose and the landmarks, and optionally joints at chosen steps and the NIS
of each step's updates.  The built-in EKF and smoothers provide one (``result.estimate()``);
so does a file written by another program (:mod:`dbnslam.estimates.files`), or any Python
callable.  :mod:`dbnslam.compare` consumes only this type.

Rows and steps: row ``i`` of the per-pose arrays is the pose ``pose_ids[i]``; rows are matched to
a dataset by pose id (:func:`align`), so an estimate may cover a subset of the dataset's poses, in
the dataset's order.  "Step" inside an estimate (``joints``, the final joint's ``step``) means a
row index of ``pose_ids``; for an estimate over every pose it is the dataset's step.
"""

from __future__ import annotations

import weakref
from collections import defaultdict
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from ..blas import one_thread
from ..datasets import UNKNOWN
from ..errors import EstimateError
from ..exports import export_estimate
from ..joint import JointGaussian
from ..numerics import covariance_problem, first_bad_covariance
from ..tables import landmark_table, pose_table, with_columns
from .correspondence import check_association
from .formats import DISTRIBUTIONS, POSE_COV_NAMES
from .writers import save_estimate

__all__ = ["DISTRIBUTIONS", "MAX_COORDINATE", "MAX_NIS", "MAX_NIS_DOF", "Estimate", "align"]

#: The largest magnitude of a mean coordinate (m): beyond it squared errors overflow.
MAX_COORDINATE = 1e12
#: The most degrees of freedom of one step's updates.
MAX_NIS_DOF = 10**7
#: The largest NIS of one step: sums and squares of standardized NIS over 10^7 steps stay
#: finite (1e308 per step made ``nis_mean`` inf).
MAX_NIS = 1e100

#: What the per-step poses are: the filtering distribution ``p(x_k | z_1..k)`` (what a filter
#: claims after step ``k``) or the smoothed one ``p(x_k | z_1..K)``.

# the ids that name the rows of each per-row field, for error messages
_ROWS_OF = {
    "pose_mean": "pose_ids",
    "pose_cov": "pose_ids",
    "nis": "pose_ids",
    "nis_dof": "pose_ids",
    "landmark_mean": "landmark_ids",
    "landmark_cov": "landmark_ids",
}


#: The covariance arrays already validated, by role (``pose_cov``, ``final_cov``, ...): read-only
#: arrays an estimate holds, so a ``dataclasses.replace`` that keeps them is not checked again
#: (an eigendecomposition of the final joint each time: 7 s at load 8 on Victoria Park's 305 x
#: 305).  Weak: an array no estimate holds any more drops out.
_VALIDATED: defaultdict[str, weakref.WeakValueDictionary] = defaultdict(weakref.WeakValueDictionary)


def _validated(role: str, value) -> bool:
    """Whether ``value`` is an array validated as ``role`` and read-only since."""
    return (
        isinstance(value, np.ndarray)
        and not value.flags.writeable
        and _VALIDATED[role].get(id(value)) is value
    )


def _mark_validated(role: str, array: np.ndarray) -> None:
    _VALIDATED[role][id(array)] = array


def _array(value, dtype, shape: tuple, what: str, where) -> np.ndarray:
    """``value`` as a read-only array of ``dtype`` whose shape matches ``shape`` (``None`` for
    any length), or :class:`EstimateError` naming ``what``."""
    try:
        raw = np.asarray(value)
        if dtype is int and raw.size and raw.dtype.kind not in "iu":
            if (
                raw.dtype.kind == "b"
                or not np.all(np.isfinite(raw))
                or np.any(raw != np.round(raw))
            ):
                raise EstimateError(f"{where(what)} must hold integers, got dtype {raw.dtype}")
        out = np.array(raw, dtype=np.int64 if dtype is int else float)
    except (TypeError, ValueError, OverflowError) as exc:
        if isinstance(exc, EstimateError):
            raise
        raise EstimateError(f"{where(what)} is not numeric ({exc})") from None
    if raw.size == 0 and out.ndim == 1 and len(shape) > 1:
        out = out.reshape((0,) + tuple(shape[1:]))
    if out.ndim != len(shape) or any(
        s is not None and s != d for s, d in zip(shape, out.shape, strict=False)
    ):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise EstimateError(f"{where(what)} must have shape {want}, got {out.shape}")
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Estimate:
    """What one estimator claims about a dataset's DBN, in global coordinates.

    Attributes
    ----------
    name
        The estimator's name, used as its row of the comparison's tables.
    distribution
        ``"filtering"`` (pose ``k`` given the data up to step ``k``) or ``"smoothed"`` (given
        all the data); see :data:`DISTRIBUTIONS`.
    pose_ids
        ``(P,)`` the dataset's pose ids the estimate covers, in the dataset's order.
    pose_mean, pose_cov
        ``(P, 3)`` ``[x, y, theta]`` (m, m, rad) and ``(P, 3, 3)`` covariances, global frame.
        A covariance that is all NaN means "not computed" (its NEES is NaN).
    landmark_ids, landmark_mean, landmark_cov
        ``(n,)`` ids, ``(n, 2)`` positions (m) and ``(n, 2, 2)`` covariances (m^2) at the end.
    final_cov
        ``(3 + 2n, 3 + 2n)`` joint covariance over (last pose, landmarks in ``landmark_ids``
        order), or ``None`` when the estimator does not report it (then ``final`` is ``None``).
    joints
        ``{row: JointGaussian}``: joints over (pose at that row, some landmarks) kept along the
        way; may be empty.
    nis, nis_dof
        ``(P,)`` normalized innovation squared of each step's updates and its degrees of
        freedom (``nis`` NaN where ``nis_dof`` is 0), or both ``None``.
    association
        ``(M,)`` the landmark id each of the dataset's measurements was associated with
        (``-1``: none), or ``None``; how its landmarks are matched to the dataset's
        (:mod:`dbnslam.estimates.correspondence`), needed when the estimator names landmarks
        itself, and what its association is scored by.
    runtime_s
        Wall time of the estimator in seconds (NaN if unknown).
    metadata
        Free-form details (options, source program); saved with the estimate.
    source
        The file the estimate was read from, named in error messages (``None`` in memory).
    lines
        Where the rows came from in CSV files: ``{"pose_ids": (file, (P,) line numbers),
        "landmark_ids": (file, (n,) line numbers)}``, so that errors found later (a pose id
        not in the dataset) can name the file and line.
    """

    name: str
    distribution: str
    pose_ids: np.ndarray
    pose_mean: np.ndarray
    pose_cov: np.ndarray
    landmark_ids: np.ndarray
    landmark_mean: np.ndarray
    landmark_cov: np.ndarray
    final_cov: np.ndarray | None = None
    joints: Mapping[int, JointGaussian] = field(default_factory=dict)
    nis: np.ndarray | None = None
    nis_dof: np.ndarray | None = None
    association: np.ndarray | None = None
    runtime_s: float = float("nan")
    metadata: Mapping = field(default_factory=dict)
    source: str | None = None
    lines: Mapping = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        with one_thread():  # its covariance checks are mid-size LAPACK (dbnslam.blas)
            self._validate()

    def _validate(self) -> None:  # noqa: C901 - one validation pass, in field order
        put = object.__setattr__
        where = self.where
        if not isinstance(self.name, str) or not self.name.strip():
            raise EstimateError(f"{where('name')} must be a non-empty string, got {self.name!r}")
        if self.distribution not in DISTRIBUTIONS:
            raise EstimateError(
                f"{where('distribution')} must be one of {DISTRIBUTIONS}, got {self.distribution!r}"
            )
        ids = _array(self.pose_ids, int, (None,), "pose_ids", where)
        P = len(ids)
        if P == 0:
            raise EstimateError(
                f"{where('pose_ids')} is empty: an estimate covers one pose or more"
            )
        put(self, "pose_ids", ids)
        self._unique("pose_ids", ids)
        put(self, "pose_mean", _array(self.pose_mean, float, (P, 3), "pose_mean", where))
        self._finite("pose_mean", self.pose_mean)
        if _validated("pose_cov", self.pose_cov) and self.pose_cov.shape == (P, 3, 3):
            cov = self.pose_cov  # held by the estimate this one was replaced from
        else:
            cov = _array(self.pose_cov, float, (P, 3, 3), "pose_cov", where)
            missing = np.all(np.isnan(cov), axis=(1, 2))
            self._covariances("pose_cov", cov[~missing], np.flatnonzero(~missing), "pose_ids")
            _mark_validated("pose_cov", cov)
        put(self, "pose_cov", cov)
        lm = _array(self.landmark_ids, int, (None,), "landmark_ids", where)
        n = len(lm)
        put(self, "landmark_ids", lm)
        self._unique("landmark_ids", lm)
        if n and lm.min() < 0:
            i = int(np.argmin(lm))
            raise EstimateError(
                f"{where('landmark_ids', i, 'landmark_ids')} is {lm[i]}: ids are >= 0"
            )
        mean = _array(self.landmark_mean, float, (n, 2), "landmark_mean", where)
        self._finite("landmark_mean", mean, "landmark_ids")
        put(self, "landmark_mean", mean)
        if _validated("landmark_cov", self.landmark_cov) and self.landmark_cov.shape == (n, 2, 2):
            lcov = self.landmark_cov
        else:
            lcov = _array(self.landmark_cov, float, (n, 2, 2), "landmark_cov", where)
            self._covariances("landmark_cov", lcov, np.arange(n), "landmark_ids")
            _mark_validated("landmark_cov", lcov)
        put(self, "landmark_cov", lcov)
        if self.final_cov is not None:
            d = 3 + 2 * n
            if _validated("final_cov", self.final_cov) and self.final_cov.shape == (d, d):
                final = self.final_cov
            else:
                final = _array(self.final_cov, float, (d, d), "final_cov", where)
                if (why := covariance_problem(final)) is not None:
                    raise EstimateError(f"{where('final_cov')} {why}")
                _mark_validated("final_cov", final)
            put(self, "final_cov", final)
        if (self.nis is None) != (self.nis_dof is None):
            raise EstimateError(f"{where('nis')} and nis_dof must be given together")
        if self.nis is not None:
            nis = _array(self.nis, float, (P,), "nis", where)
            dof = _array(self.nis_dof, int, (P,), "nis_dof", where)
            if np.any(dof < 0):
                i = int(np.argmin(dof))
                raise EstimateError(f"{where('nis_dof', i)} is {dof[i]}, expected >= 0")
            if np.any(dof > MAX_NIS_DOF):
                i = int(np.argmax(dof))
                raise EstimateError(
                    f"{where('nis_dof', i)} is {dof[i]}, expected at most {MAX_NIS_DOF} (the "
                    "measurement dimensions of one step's updates)"
                )
            bad = (dof > 0) & ~(np.isfinite(nis) & (nis >= 0) & (nis <= MAX_NIS))
            if np.any(bad):
                i = int(np.argmax(bad))
                raise EstimateError(
                    f"{where('nis', i)} is {nis[i]:g}: a NIS is a number in "
                    f"[0, {MAX_NIS:g}] where nis_dof > 0"
                )
            put(self, "nis", nis)
            put(self, "nis_dof", dof)
        joints = {}
        known = set(lm.tolist())
        for row, joint in dict(self.joints).items():
            if not isinstance(joint, JointGaussian) or not 0 <= int(row) < P:
                raise EstimateError(
                    f"{where('joints')}: entry {row!r} must be a JointGaussian at a row 0..{P - 1}"
                )
            if not _validated("joint", joint.cov):
                if (why := covariance_problem(joint.cov)) is not None:
                    raise EstimateError(f"{where(f'joint at row {row}')}: covariance {why}")
                joint.cov.setflags(write=False)  # held by an immutable estimate, as its arrays
                _mark_validated("joint", joint.cov)
            if extra := sorted(set(joint.landmark_ids.tolist()) - known):
                raise EstimateError(
                    f"{where(f'joint at row {row}')}: landmarks {extra[:5]} are not in landmark_ids"
                )
            joints[int(row)] = joint
        put(self, "joints", dict(sorted(joints.items())))
        if self.association is not None:
            assoc = _array(self.association, int, (None,), "association", where)
            if assoc.size and assoc.min() < UNKNOWN:
                raise EstimateError(f"{where('association')} holds ids below -1")
            put(self, "association", assoc)
        try:
            runtime = float(self.runtime_s)
        except (TypeError, ValueError):
            raise EstimateError(f"{where('runtime_s')} must be a number of seconds") from None
        if runtime < 0 or np.isinf(runtime):
            raise EstimateError(f"{where('runtime_s')} must be >= 0 seconds, got {runtime}")
        put(self, "runtime_s", runtime)
        put(self, "metadata", dict(self.metadata))
        put(self, "lines", dict(self.lines))

    # ------------------------------------------------------------------ error locations

    def where(self, key: str, row: int | None = None, lines_of: str | None = None) -> str:
        """``file:line`` (CSV), ``file: key[row]`` (NPZ) or ``estimate 'name': key[row]``."""
        origin = self.lines.get(lines_of or _ROWS_OF.get(key, key))
        if origin is not None and row is not None:
            file, lines = origin
            return f"{file}:{int(lines[row])}: {key}"
        place = self.source if self.source is not None else f"estimate {self.name!r}"
        return f"{place}: {key}" + ("" if row is None else f"[{row}]")

    def _unique(self, key: str, ids: np.ndarray) -> None:
        _, first, counts = np.unique(ids, return_index=True, return_counts=True)
        if np.any(counts > 1):
            dup = ids[first[counts > 1]][0]
            i = int(np.flatnonzero(ids == dup)[1])
            raise EstimateError(f"{self.where(key, i)} = {dup} appears twice")

    def _finite(self, key: str, values: np.ndarray, lines_of: str | None = None) -> None:
        if not np.all(np.isfinite(values)):
            i = int(np.argmin(np.all(np.isfinite(values.reshape(len(values), -1)), axis=1)))
            raise EstimateError(f"{self.where(key, i, lines_of)} is not finite")
        if values.size and np.max(np.abs(values)) > MAX_COORDINATE:  # squares stay finite
            i = int(np.argmax(np.max(np.abs(values.reshape(len(values), -1)), axis=1)))
            raise EstimateError(
                f"{self.where(key, i, lines_of)} is beyond {MAX_COORDINATE:g} m in magnitude"
            )

    def __setstate__(self, state: dict) -> None:
        """Unpickled and deep-copied estimates keep read-only arrays, as the original."""
        for key, value in state.items():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(self, key, value)

    def _covariances(self, key: str, stack: np.ndarray, rows: np.ndarray, lines_of: str) -> None:
        if (bad := first_bad_covariance(stack)) is not None:
            i, why = bad
            raise EstimateError(f"{self.where(key, int(rows[i]), lines_of)} {why}")

    # ------------------------------------------------------------------ views

    @property
    def num_poses(self) -> int:
        """``P``: the poses the estimate covers."""
        return len(self.pose_ids)

    @property
    def final(self) -> JointGaussian | None:
        """The joint over (last pose, landmarks) as a :class:`JointGaussian` at row ``P - 1``."""
        if self.final_cov is None:
            return None
        mean = np.concatenate([self.pose_mean[-1], self.landmark_mean.ravel()])
        return JointGaussian(self.num_poses - 1, mean, self.final_cov, self.landmark_ids)

    def to_frame(self) -> pd.DataFrame:
        """One row per pose: mean, standard deviations, correlations, the six covariance
        entries (the CSV estimate format's columns) and, when present, NIS."""
        frame = pose_table(self.name, self.pose_ids, self.pose_mean, self.pose_cov)
        frame.insert(1, "distribution", self.distribution)
        upper = zip(POSE_COV_NAMES, *np.triu_indices(3), strict=True)
        more = {name: self.pose_cov[:, i, j] for name, i, j in upper}
        if self.nis is not None:
            more["nis"], more["nis_dof"] = self.nis, self.nis_dof
        return with_columns(frame, more)

    def landmarks_frame(self) -> pd.DataFrame:
        """One row per landmark: mean and covariance entries."""
        return landmark_table(self.name, self.landmark_ids, self.landmark_mean, self.landmark_cov)

    # ------------------------------------------------------------------ derived estimates

    def renamed(self, name: str) -> Estimate:
        """The same estimate under another name."""
        return replace(self, name=name)

    def scaled(self, factor: float, name: str | None = None) -> Estimate:
        """Every covariance multiplied by ``factor`` (means unchanged): ``factor < 1`` makes an
        over-confident estimator, whose NEES is the original's divided by ``factor``."""
        if not (np.isfinite(factor) and factor > 0):
            raise EstimateError(f"scaled: factor must be a finite number > 0, got {factor}")
        return replace(
            self,
            name=name or f"{self.name} x{factor:g}",
            pose_cov=self.pose_cov * factor,
            landmark_cov=self.landmark_cov * factor,
            final_cov=None if self.final_cov is None else self.final_cov * factor,
            joints={
                k: JointGaussian(j.step, j.mean, j.cov * factor, j.landmark_ids)
                for k, j in self.joints.items()
            },
            nis=None,
            nis_dof=None,
            source=None,
            lines={},
        )

    def to_tum(self, path, stamps=None) -> list[Path]:
        """Write the poses as a TUM file evo reads, and their covariances to the sidecar
        ``path.cov.csv`` when every one was computed (:mod:`dbnslam.exports`); ``stamps``
        ``(P,)`` are the timestamps (default: the pose ids).  Returns the paths written."""
        return export_estimate(self, path, "tum", stamps)

    def to_kitti(self, path) -> list[Path]:
        """Write the poses as a KITTI pose file (:mod:`dbnslam.exports`)."""
        return export_estimate(self, path, "kitti")

    def save(self, path, overwrite: bool = False) -> list:
        """Write to ``path``: ``.npz`` (everything) or ``.csv`` (poses, and the landmarks beside
        it as ``<stem>.landmarks.csv``); see :mod:`dbnslam.estimates.files`.  A file there
        that the toolkit did not write (a user's ``x.csv``) is refused with
        :class:`~dbnslam.errors.EstimateError` unless ``overwrite=True``; one it wrote (its
        folder's record, :mod:`dbnslam.owned`) is replaced.  Returns the paths written."""
        return save_estimate(self, path, overwrite)

    def __repr__(self) -> str:
        return (
            f"Estimate({self.name!r}, {self.distribution}, poses={self.num_poses}, "
            f"landmarks={len(self.landmark_ids)}, "
            f"final={'no' if self.final_cov is None else 'yes'})"
        )


def align(estimate: Estimate, data) -> np.ndarray:
    """``(P,)`` the dataset step of each row of ``estimate``, checking that it fits ``data``.

    Raises :class:`EstimateError` naming the file and key or line when a pose id is not one of
    the dataset's, rows are out of the dataset's order, a landmark id is unknown to the dataset
    (known association, no association log), or the association log does not fit
    (:func:`~dbnslam.estimates.correspondence.check_association`).
    """
    step_of = {int(p): k for k, p in enumerate(data.pose_ids)}
    steps = np.empty(estimate.num_poses, dtype=int)
    for i, pid in enumerate(estimate.pose_ids.tolist()):
        if pid not in step_of:
            raise EstimateError(
                f"{estimate.where('pose_ids', i)} = {pid} is not a pose of dataset {data.name!r}"
            )
        steps[i] = step_of[pid]
    if np.any(np.diff(steps) <= 0):
        i = int(np.argmax(np.diff(steps) <= 0)) + 1
        raise EstimateError(
            f"{estimate.where('pose_ids', i)} = {estimate.pose_ids[i]} comes after pose "
            f"{estimate.pose_ids[i - 1]}, which is later in dataset {data.name!r}: rows must be "
            "in the dataset's order"
        )
    check_association(estimate, data)
    if estimate.association is None and data.known_association:
        known = set(data.landmark_ids.tolist())
        for i, j in enumerate(estimate.landmark_ids.tolist()):
            if j not in known:
                raise EstimateError(
                    f"{estimate.where('landmark_ids', i)} = {j} is not a landmark of dataset "
                    f"{data.name!r} (an estimator naming its own landmarks gives its "
                    "association log, Estimate.association)"
                )
    return steps
