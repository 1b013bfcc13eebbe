"""One schema for every dataset: the DBN's inputs (prior, odometry, sightings) and optional truth.

Steps are indexed ``k = 0 .. K``: pose ``x_0`` carries the prior; odometry ``u_k`` with its
covariance ``Q_k`` (in the previous robot frame, DESIGN.md) moves ``x_{k-1}`` to ``x_k`` for
``k = 1 .. K``; measurements are taken at any pose, ``x_0`` included.  The file's own pose ids
are kept in :attr:`Dataset.pose_ids` (Victoria Park's are not contiguous); step indices are
separate.

Measurements are stored as flat arrays ordered by step (fast for long runs); :attr:`Dataset.steps`
and :meth:`Dataset.measurements_at` give the per-step view with :class:`Measurement` objects.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from types import MappingProxyType

import numpy as np
import pandas as pd

from ..errors import DatasetError
from ..models import SENSOR_KINDS
from ..spatial import compound

__all__ = [
    "UNKNOWN",
    "Dataset",
    "GroundTruth",
    "Measurement",
    "Step",
    "covariance_problem",
    "first_bad_covariance",
]

#: Landmark id stored for a measurement whose association is unknown.
UNKNOWN = -1


def covariance_problem(cov: np.ndarray) -> str | None:
    """Why ``cov`` (``(d, d)``) is not a symmetric PSD covariance, or ``None`` if it is."""
    if not np.all(np.isfinite(cov)):
        return "is not finite"
    scale = max(1.0, float(np.max(np.abs(cov)))) if cov.size else 1.0
    if np.max(np.abs(cov - cov.T), initial=0.0) > 1e-9 * scale:
        return "is not symmetric"
    if cov.size and np.linalg.eigvalsh(cov)[0] < -1e-9 * max(float(np.trace(cov)), 1e-300):
        return "is not positive semi-definite"
    return None


def first_bad_covariance(stack: np.ndarray) -> tuple[int, str] | None:
    """Index and reason of the first non-PSD matrix in a ``(n, d, d)`` stack (vectorized)."""
    if stack.shape[0] == 0:
        return None
    finite = np.all(np.isfinite(stack), axis=(1, 2))
    scale = np.maximum(1.0, np.max(np.abs(np.where(np.isfinite(stack), stack, 0.0)), axis=(1, 2)))
    sym = np.max(np.abs(stack - np.swapaxes(stack, 1, 2)), axis=(1, 2)) <= 1e-9 * scale
    ok = finite & sym
    eig_min = np.full(stack.shape[0], -np.inf)
    eig_min[ok] = np.linalg.eigvalsh(stack[ok])[:, 0]
    trace = np.trace(stack, axis1=1, axis2=2)
    ok &= eig_min >= -1e-9 * np.maximum(np.where(np.isfinite(trace), trace, 0.0), 1e-300)
    if np.all(ok):
        return None
    i = int(np.argmin(ok))
    return i, covariance_problem(stack[i]) or "is not a covariance"


def _first_false(mask: np.ndarray) -> int:
    """Row index of the first row of ``mask`` that is not all true."""
    return int(np.argmin(np.all(mask.reshape(len(mask), -1), axis=1)))


def _frozen(arr, dtype, shape_tail: tuple[int, ...], what: str, name: str) -> np.ndarray:
    try:
        out = np.array(arr, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"dataset {name!r}: {what} is not numeric ({exc})") from None
    if out.ndim != 1 + len(shape_tail) or out.shape[1:] != shape_tail:
        tail = ", ".join(str(d) for d in shape_tail)
        raise DatasetError(f"dataset {name!r}: {what} must have shape (n, {tail}), got {out.shape}")
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class Measurement:
    """One sighting: ``value`` ``(2,)`` in the sensor's components, ``cov`` ``(2, 2)``,
    ``landmark`` id or ``None`` when association is unknown."""

    value: np.ndarray
    cov: np.ndarray
    landmark: int | None


@dataclass(frozen=True)
class Step:
    """Step ``k``: odometry into pose ``k`` (``None`` at ``k = 0``) and the sightings there."""

    index: int
    pose_id: int
    odometry: np.ndarray | None
    odometry_cov: np.ndarray | None
    measurements: tuple[Measurement, ...]


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """True poses ``(K + 1, 3)``, landmark ids ``(L,)`` and positions ``(L, 2)`` (world frame),
    and optionally the true landmark of every measurement ``(M,)``."""

    poses: np.ndarray
    landmark_ids: np.ndarray
    landmarks: np.ndarray
    association: np.ndarray | None = None

    def landmark(self, landmark_id: int) -> np.ndarray:
        """True position of one landmark."""
        hit = np.flatnonzero(self.landmark_ids == landmark_id)
        if hit.size == 0:
            raise DatasetError(f"no ground truth for landmark {landmark_id}")
        return self.landmarks[hit[0]]


@dataclass(frozen=True, eq=False)
class Dataset:
    """A SLAM dataset for the DBN of Wang (2004) fig. 2.5, validated when built.

    Attributes
    ----------
    name, sensor
        Dataset name; sensor kind (``"relative-position"`` or ``"range-bearing"``).
    prior_mean, prior_cov
        ``p(x_0)``: ``(3,)`` ``[x, y, theta]`` and ``(3, 3)``, global frame.
    odometry, odometry_cov
        ``(K, 3)`` odometry ``u_k = [dx, dy, dtheta]`` in the frame of ``x_{k-1}`` and
        ``(K, 3, 3)`` covariances ``Q_k`` of its additive noise.
    measurement_step, measurement_value, measurement_cov, measurement_landmark
        ``(M,)`` step index (non-decreasing), ``(M, 2)`` values, ``(M, 2, 2)`` covariances and
        ``(M,)`` landmark ids (:data:`UNKNOWN` = -1 when association is unknown).
    pose_ids
        ``(K + 1,)`` the source's pose ids (default ``0 .. K``).
    truth
        :class:`GroundTruth` or ``None``.
    metadata
        Source and generation details (read-only mapping).
    """

    name: str
    sensor: str
    prior_mean: np.ndarray
    prior_cov: np.ndarray
    odometry: np.ndarray
    odometry_cov: np.ndarray
    measurement_step: np.ndarray
    measurement_value: np.ndarray
    measurement_cov: np.ndarray
    measurement_landmark: np.ndarray
    pose_ids: np.ndarray | None = None
    truth: GroundTruth | None = None
    metadata: Mapping = field(default_factory=dict)

    def __post_init__(self) -> None:  # noqa: C901 - one validation pass, in reading order
        name = self.name
        put = object.__setattr__  # frozen dataclass: normalise fields once, here
        if self.sensor not in SENSOR_KINDS:
            raise DatasetError(f"dataset {name!r}: unknown sensor {self.sensor!r}")
        put(self, "prior_mean", _frozen([self.prior_mean], float, (3,), "prior_mean", name)[0])
        put(self, "prior_cov", _frozen([self.prior_cov], float, (3, 3), "prior_cov", name)[0])
        put(self, "odometry", _frozen(self.odometry, float, (3,), "odometry", name))
        put(self, "odometry_cov", _frozen(self.odometry_cov, float, (3, 3), "odometry_cov", name))
        put(
            self,
            "measurement_step",
            _frozen(self.measurement_step, int, (), "measurement_step", name),
        )
        put(
            self,
            "measurement_value",
            _frozen(self.measurement_value, float, (2,), "measurement_value", name),
        )
        put(
            self,
            "measurement_cov",
            _frozen(self.measurement_cov, float, (2, 2), "measurement_cov", name),
        )
        put(
            self,
            "measurement_landmark",
            _frozen(self.measurement_landmark, int, (), "measurement_landmark", name),
        )
        K, M = len(self.odometry), len(self.measurement_step)
        ids = np.arange(K + 1) if self.pose_ids is None else self.pose_ids
        put(self, "pose_ids", _frozen(ids, int, (), "pose_ids", name))
        put(self, "metadata", MappingProxyType(dict(self.metadata)))

        def fail(what: str):
            raise DatasetError(f"dataset {name!r}: {what}")

        if not np.all(np.isfinite(self.prior_mean)):
            fail("prior_mean is not finite")
        if (why := covariance_problem(self.prior_cov)) is not None:
            fail(f"prior_cov {why}")
        if len(self.odometry_cov) != K:
            fail(f"{K} odometry steps but {len(self.odometry_cov)} odometry covariances")
        if not np.all(np.isfinite(self.odometry)):
            fail(f"odometry[{_first_false(np.isfinite(self.odometry))}] is not finite")
        if (bad := first_bad_covariance(self.odometry_cov)) is not None:
            fail(f"odometry_cov[{bad[0]}] (step {bad[0] + 1}) {bad[1]}")
        if len(self.pose_ids) != K + 1:
            fail(f"{len(self.pose_ids)} pose ids for {K + 1} poses")
        if len(np.unique(self.pose_ids)) != K + 1:
            fail("pose ids are not unique")
        if not (
            len(self.measurement_value)
            == len(self.measurement_cov)
            == len(self.measurement_landmark)
            == M
        ):
            fail("measurement arrays have different lengths")
        if M:
            if self.measurement_step.min() < 0 or self.measurement_step.max() > K:
                fail(f"measurement step outside 0..{K}")
            if np.any(np.diff(self.measurement_step) < 0):
                fail("measurements are not ordered by step")
            if not np.all(np.isfinite(self.measurement_value)):
                fail(
                    f"measurement_value[{_first_false(np.isfinite(self.measurement_value))}] "
                    "is not finite"
                )
            if (bad := first_bad_covariance(self.measurement_cov)) is not None:
                fail(f"measurement_cov[{bad[0]}] {bad[1]}")
            if self.measurement_landmark.min() < UNKNOWN:
                fail("landmark ids must be >= 0 (or -1 for unknown association)")
        if self.truth is not None:
            self._validate_truth(fail, K, M)

    def _validate_truth(self, fail, K: int, M: int) -> None:
        t, name = self.truth, self.name
        poses = _frozen(t.poses, float, (3,), "truth.poses", name)
        lm_ids = _frozen(t.landmark_ids, int, (), "truth.landmark_ids", name)
        lms = _frozen(t.landmarks, float, (2,), "truth.landmarks", name)
        assoc = (
            None
            if t.association is None
            else _frozen(t.association, int, (), "truth.association", name)
        )
        if len(poses) != K + 1:
            fail(f"truth has {len(poses)} poses for {K + 1} steps")
        if len(lm_ids) != len(lms) or len(np.unique(lm_ids)) != len(lm_ids):
            fail("truth landmark ids are not unique or do not match the positions")
        if not (np.all(np.isfinite(poses)) and np.all(np.isfinite(lms))):
            fail("truth is not finite")
        known = self.measurement_landmark[self.measurement_landmark != UNKNOWN]
        if missing := sorted(set(known.tolist()) - set(lm_ids.tolist())):
            fail(f"landmarks {missing[:5]} are measured but have no ground truth")
        if assoc is not None and len(assoc) != M:
            fail(f"truth.association has {len(assoc)} entries for {M} measurements")
        object.__setattr__(self, "truth", GroundTruth(poses, lm_ids, lms, assoc))

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["metadata"] = dict(self.metadata)  # a mappingproxy does not pickle
        state.pop("landmark_ids", None)  # cached views, rebuilt on demand
        state.pop("_bounds", None)
        return state

    def __setstate__(self, state: dict) -> None:
        for key, value in state.items():
            object.__setattr__(self, key, value)
        object.__setattr__(self, "metadata", MappingProxyType(dict(state["metadata"])))

    # ------------------------------------------------------------------ sizes and views

    @property
    def num_steps(self) -> int:
        """``K``: the number of odometry steps."""
        return len(self.odometry)

    @property
    def num_poses(self) -> int:
        """``K + 1``."""
        return len(self.odometry) + 1

    @property
    def num_measurements(self) -> int:
        return len(self.measurement_step)

    @property
    def known_association(self) -> bool:
        """True when every measurement carries a landmark id."""
        return bool(np.all(self.measurement_landmark != UNKNOWN))

    @cached_property
    def landmark_ids(self) -> np.ndarray:
        """Ids of the landmarks named by measurements, in order of first sighting."""
        lm = self.measurement_landmark[self.measurement_landmark != UNKNOWN]
        _, first = np.unique(lm, return_index=True)
        return lm[np.sort(first)]

    @property
    def num_landmarks(self) -> int | None:
        """Landmarks named by measurements (or by the truth when association is unknown)."""
        if self.known_association or self.truth is None:
            return len(self.landmark_ids)
        return len(self.truth.landmark_ids)

    @cached_property
    def _bounds(self) -> np.ndarray:
        return np.searchsorted(self.measurement_step, np.arange(self.num_poses + 1))

    def measurement_slice(self, k: int) -> slice:
        """Rows of the measurement arrays taken at step ``k``."""
        if not 0 <= k <= self.num_steps:
            raise DatasetError(f"dataset {self.name!r}: step {k} outside 0..{self.num_steps}")
        return slice(int(self._bounds[k]), int(self._bounds[k + 1]))

    def measurements_at(self, k: int) -> tuple[Measurement, ...]:
        """The sightings taken at pose ``k``."""
        rows = range(*self.measurement_slice(k).indices(self.num_measurements))
        return tuple(
            Measurement(
                self.measurement_value[i],
                self.measurement_cov[i],
                None
                if self.measurement_landmark[i] == UNKNOWN
                else int(self.measurement_landmark[i]),
            )
            for i in rows
        )

    @property
    def steps(self) -> tuple[Step, ...]:
        """Per-step view: ``steps[0]`` has no odometry; ``steps[k]`` moves into pose ``k``."""
        return tuple(
            Step(
                k,
                int(self.pose_ids[k]),
                None if k == 0 else self.odometry[k - 1],
                None if k == 0 else self.odometry_cov[k - 1],
                self.measurements_at(k),
            )
            for k in range(self.num_poses)
        )

    def prefix(self, steps: int) -> Dataset:
        """The first ``steps`` odometry steps (poses ``0 .. steps``) and their sightings."""
        if not 0 <= steps <= self.num_steps:
            raise DatasetError(
                f"dataset {self.name!r}: prefix of {steps} steps outside 0..{self.num_steps}"
            )
        m = int(self._bounds[steps + 1])
        truth = None
        if self.truth is not None:
            t = self.truth
            truth = replace(
                t,
                poses=t.poses[: steps + 1],
                association=None if t.association is None else t.association[:m],
            )
        return replace(
            self,
            odometry=self.odometry[:steps],
            odometry_cov=self.odometry_cov[:steps],
            measurement_step=self.measurement_step[:m],
            measurement_value=self.measurement_value[:m],
            measurement_cov=self.measurement_cov[:m],
            measurement_landmark=self.measurement_landmark[:m],
            pose_ids=self.pose_ids[: steps + 1],
            truth=truth,
        )

    def without_association(self) -> Dataset:
        """The same data with every landmark id replaced by unknown (truth keeps the ids)."""
        truth = self.truth
        if truth is not None and truth.association is None:
            truth = replace(truth, association=self.measurement_landmark)
        return replace(
            self, measurement_landmark=np.full(self.num_measurements, UNKNOWN), truth=truth
        )

    def dead_reckoning(self) -> np.ndarray:
        """``(K + 1, 3)`` poses from the prior mean compounded with the odometry means."""
        poses = np.empty((self.num_poses, 3))
        poses[0] = self.prior_mean
        for k, u in enumerate(self.odometry, start=1):
            poses[k] = compound(poses[k - 1], u)
        return poses

    def summary(self) -> dict:
        """Sizes for tables: poses, landmarks, measurements, sensor, ground truth."""
        return {
            "dataset": self.name,
            "poses": self.num_poses,
            "landmarks": self.num_landmarks,
            "measurements": self.num_measurements,
            "sensor": self.sensor,
            "association": "known" if self.known_association else "unknown",
            "ground truth": "yes" if self.truth is not None else "no",
        }

    def to_frame(self, table: str = "steps") -> pd.DataFrame:
        """Tidy tables: ``"steps"`` (row per pose), ``"measurements"``, ``"landmarks"`` (truth)."""
        if table == "steps":
            u = np.vstack([np.full((1, 3), np.nan), self.odometry])
            q = np.concatenate([np.full((1, 3, 3), np.nan), self.odometry_cov])
            frame = pd.DataFrame(
                {
                    "step": np.arange(self.num_poses),
                    "pose_id": self.pose_ids,
                    "u_x": u[:, 0],
                    "u_y": u[:, 1],
                    "u_theta": u[:, 2],
                    "q_xx": q[:, 0, 0],
                    "q_xy": q[:, 0, 1],
                    "q_xtheta": q[:, 0, 2],
                    "q_yy": q[:, 1, 1],
                    "q_ytheta": q[:, 1, 2],
                    "q_thetatheta": q[:, 2, 2],
                    "measurements": np.diff(self._bounds),
                }
            )
            if self.truth is not None:
                for i, c in enumerate(("true_x", "true_y", "true_theta")):
                    frame[c] = self.truth.poses[:, i]
            return frame
        if table == "measurements":
            z, r = self.measurement_value, self.measurement_cov
            lm = pd.array(
                np.where(self.measurement_landmark == UNKNOWN, -1, self.measurement_landmark),
                dtype="Int64",
            )
            lm[self.measurement_landmark == UNKNOWN] = pd.NA
            return pd.DataFrame(
                {
                    "step": self.measurement_step,
                    "pose_id": self.pose_ids[self.measurement_step],
                    "landmark": lm,
                    "z_0": z[:, 0],
                    "z_1": z[:, 1],
                    "r_00": r[:, 0, 0],
                    "r_01": r[:, 0, 1],
                    "r_11": r[:, 1, 1],
                }
            )
        if table == "landmarks":
            if self.truth is None:
                return pd.DataFrame(columns=["landmark", "true_x", "true_y"])
            return pd.DataFrame(
                {
                    "landmark": self.truth.landmark_ids,
                    "true_x": self.truth.landmarks[:, 0],
                    "true_y": self.truth.landmarks[:, 1],
                }
            )
        raise DatasetError(
            f"unknown table {table!r}; choose from 'steps', 'measurements', 'landmarks'"
        )

    def __repr__(self) -> str:
        s = self.summary()
        return (
            f"Dataset({self.name!r}, sensor={self.sensor!r}, poses={s['poses']}, "
            f"landmarks={s['landmarks']}, measurements={s['measurements']}, "
            f"truth={s['ground truth']})"
        )
