"""Validation of a :class:`~dbnslam.datasets.schema.Dataset`, kept apart from the schema: the one
pass that normalises and checks a dataset's fields when it is built (covariances by the
toolkit's one check, :func:`dbnslam.numerics.covariance_problem`)."""

from __future__ import annotations

from dataclasses import replace
from types import MappingProxyType

import numpy as np

from ..errors import DatasetError
from ..models import sensor_kinds, sensor_model
from ..numerics import covariance_problem, first_bad_covariance

#: The largest id a ``gtsam.Symbol`` key holds (56 bits of index beside the 8-bit character);
#: the loaders refuse larger ids at their line, a Dataset built in Python here.
MAX_ID = 2**56 - 1

__all__ = ["covariance_problem", "first_bad_covariance", "validate"]

#: Landmark id stored for a measurement whose association is unknown.
UNKNOWN = -1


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


def validate(data) -> None:  # noqa: C901 - one validation pass, in reading order
    """Normalise and check every field of the :class:`Dataset` ``data`` (called by its
    ``__post_init__``); the first problem raises :class:`DatasetError` naming the dataset."""
    name = data.name
    put = object.__setattr__  # frozen dataclass: normalise fields once, here
    if data.sensor not in sensor_kinds():
        raise DatasetError(f"dataset {name!r}: unknown sensor {data.sensor!r}")
    d = sensor_model(data.sensor).dim  # measurement dimension
    put(data, "prior_mean", _frozen([data.prior_mean], float, (3,), "prior_mean", name)[0])
    put(data, "prior_cov", _frozen([data.prior_cov], float, (3, 3), "prior_cov", name)[0])
    put(data, "odometry", _frozen(data.odometry, float, (3,), "odometry", name))
    put(data, "odometry_cov", _frozen(data.odometry_cov, float, (3, 3), "odometry_cov", name))
    put(
        data,
        "measurement_step",
        _frozen(data.measurement_step, int, (), "measurement_step", name),
    )
    put(
        data,
        "measurement_value",
        _frozen(data.measurement_value, float, (d,), "measurement_value", name),
    )
    put(
        data,
        "measurement_cov",
        _frozen(data.measurement_cov, float, (d, d), "measurement_cov", name),
    )
    put(
        data,
        "measurement_landmark",
        _frozen(data.measurement_landmark, int, (), "measurement_landmark", name),
    )
    K, M = len(data.odometry), len(data.measurement_step)
    ids = np.arange(K + 1) if data.pose_ids is None else data.pose_ids
    put(data, "pose_ids", _frozen(ids, int, (), "pose_ids", name))
    put(data, "metadata", MappingProxyType(dict(data.metadata)))

    def fail(what: str):
        raise DatasetError(f"dataset {name!r}: {what}")

    if not np.all(np.isfinite(data.prior_mean)):
        fail("prior_mean is not finite")
    if (why := covariance_problem(data.prior_cov)) is not None:
        fail(f"prior_cov {why}")
    if len(data.odometry_cov) != K:
        fail(f"{K} odometry steps but {len(data.odometry_cov)} odometry covariances")
    if not np.all(np.isfinite(data.odometry)):
        fail(f"odometry[{_first_false(np.isfinite(data.odometry))}] is not finite")
    if (bad := first_bad_covariance(data.odometry_cov)) is not None:
        fail(f"odometry_cov[{bad[0]}] (step {bad[0] + 1}) {bad[1]}")
    if len(data.pose_ids) != K + 1:
        fail(f"{len(data.pose_ids)} pose ids for {K + 1} poses")
    if len(np.unique(data.pose_ids)) != K + 1:
        fail("pose ids are not unique")
    if not (
        len(data.measurement_value)
        == len(data.measurement_cov)
        == len(data.measurement_landmark)
        == M
    ):
        fail("measurement arrays have different lengths")
    if M:
        if data.measurement_step.min() < 0 or data.measurement_step.max() > K:
            fail(f"measurement step outside 0..{K}")
        if np.any(np.diff(data.measurement_step) < 0):
            fail("measurements are not ordered by step")
        if not np.all(np.isfinite(data.measurement_value)):
            fail(
                f"measurement_value[{_first_false(np.isfinite(data.measurement_value))}] "
                "is not finite"
            )
        if (bad := first_bad_covariance(data.measurement_cov)) is not None:
            fail(f"measurement_cov[{bad[0]}] {bad[1]}")
        if data.measurement_landmark.min() < UNKNOWN:
            fail("landmark ids must be >= 0 (or -1 for unknown association)")
        if data.measurement_landmark.max() > MAX_ID:
            i = int(np.argmax(data.measurement_landmark))
            fail(
                f"measurement_landmark[{i}] is {int(data.measurement_landmark[i])}, above the "
                f"largest id a GTSAM key holds ({MAX_ID})"
            )
    if data.truth is not None:
        _validate_truth(data, fail, K, M)
    if data.reference_association is not None:
        ref = _frozen(data.reference_association, int, (), "reference_association", data.name)
        if len(ref) != M:
            fail(f"reference_association has {len(ref)} entries for {M} measurements")
        if M and ref.min() < UNKNOWN:
            fail(f"reference_association[{int(np.argmin(ref))}] is below -1")
        object.__setattr__(data, "reference_association", ref)


def _validate_truth(data, fail, K: int, M: int) -> None:
    t, name = data.truth, data.name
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
    known = data.measurement_landmark[data.measurement_landmark != UNKNOWN]
    if missing := sorted(set(known.tolist()) - set(lm_ids.tolist())):
        fail(f"landmarks {missing[:5]} are measured but have no ground truth")
    if assoc is not None and len(assoc) != M:
        fail(f"truth.association has {len(assoc)} entries for {M} measurements")
    truth = replace(t, poses=poses, landmark_ids=lm_ids, landmarks=lms, association=assoc)
    object.__setattr__(data, "truth", truth)
