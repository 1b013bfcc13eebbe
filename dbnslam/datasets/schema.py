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

from ..errors import DatasetError, InvalidType
from ..spatial import compound
from .validation import UNKNOWN, covariance_problem, first_bad_covariance, validate

__all__ = [
    "UNKNOWN",
    "Dataset",
    "GroundTruth",
    "Measurement",
    "Step",
    "check_dataset",
    "covariance_problem",
    "first_bad_covariance",
]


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
        Dataset name; sensor kind (``"relative-position"``, ``"range-bearing"``, ``"range"``
        or any registered with :func:`dbnslam.models.register`), whose model
        (:func:`~dbnslam.models.sensor_model`) gives the measurement's dimension ``d``.
    prior_mean, prior_cov
        ``p(x_0)``: ``(3,)`` ``[x, y, theta]`` and ``(3, 3)``, global frame.
    odometry, odometry_cov
        ``(K, 3)`` odometry ``u_k = [dx, dy, dtheta]`` in the frame of ``x_{k-1}`` and
        ``(K, 3, 3)`` covariances ``Q_k`` of its additive noise.
    measurement_step, measurement_value, measurement_cov, measurement_landmark
        ``(M,)`` step index (non-decreasing), ``(M, d)`` values in the sensor's components
        (``Sensor.components``: ``[forward, left]`` m, ``[bearing, range]`` rad and m,
        ``[range]`` m), ``(M, d, d)`` covariances and ``(M,)`` landmark ids (:data:`UNKNOWN`
        = -1 when association is unknown).
    pose_ids
        ``(K + 1,)`` the source's pose ids (default ``0 .. K``).
    truth
        :class:`GroundTruth` or ``None``.
    metadata
        Source and generation details (read-only mapping).
    reference_association
        ``(M,)`` or ``None``: a landmark id for every measurement (``-1``: clutter) that scores
        an estimator's association where there is no truth of it, e.g. the file's own ids hidden
        by :meth:`without_association` (a reference association, not ground truth).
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
    reference_association: np.ndarray | None = None

    def __post_init__(self) -> None:
        validate(self)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["metadata"] = dict(self.metadata)  # a mappingproxy does not pickle
        state.pop("landmark_ids", None)  # cached views, rebuilt on demand
        state.pop("_bounds", None)
        return state

    def __setstate__(self, state: dict) -> None:
        for key, value in state.items():
            if isinstance(value, np.ndarray):  # read-only, as the original's
                value.setflags(write=False)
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
            reference_association=None
            if self.reference_association is None
            else self.reference_association[:m],
        )

    def without_association(self) -> Dataset:
        """The same data with every landmark id replaced by unknown.  The ids are kept to
        score association: as the truth's association when the dataset has ground truth (and
        none of its own), else as :attr:`reference_association`."""
        truth, reference = self.truth, self.reference_association
        if truth is not None and truth.association is None:
            truth = replace(truth, association=self.measurement_landmark)
        elif truth is None and reference is None:
            reference = self.measurement_landmark
        return replace(
            self,
            measurement_landmark=np.full(self.num_measurements, UNKNOWN),
            truth=truth,
            reference_association=reference,
        )

    def association_labels(self) -> tuple[np.ndarray | None, str]:
        """``((M,) labels, basis)``: the landmark each measurement comes from, what estimated
        landmarks are matched to and association is scored against (``-1``: clutter).  The
        truth's association (``basis`` ``"truth"``), else the dataset's own ids when every
        measurement has one (``"dataset ids"``), else :attr:`reference_association`
        (``"reference ids"``), else ``(None, "none")``."""
        if self.truth is not None and self.truth.association is not None:
            return self.truth.association, "truth"
        if self.known_association:
            return self.measurement_landmark, "dataset ids"
        if self.reference_association is not None:
            return self.reference_association, "reference ids"
        return None, "none"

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
            columns = {
                "step": self.measurement_step,
                "pose_id": self.pose_ids[self.measurement_step],
                "landmark": lm,
            }
            d = z.shape[1]  # the sensor's dimension: 2, or 1 for ranges
            columns.update({f"z_{i}": z[:, i] for i in range(d)})
            columns.update({f"r_{i}{j}": r[:, i, j] for i in range(d) for j in range(i, d)})
            return pd.DataFrame(columns)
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


def check_dataset(data, where: str) -> Dataset:
    """``data`` if it is a :class:`Dataset`, else the error naming ``where`` (every function
    that takes a dataset starts with this)."""
    if not isinstance(data, Dataset):
        raise InvalidType(
            f"{where}: data must be a dbnslam Dataset (datasets.load or datasets.simulate), "
            f"not {type(data).__name__}"
        )
    return data
