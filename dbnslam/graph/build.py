"""The DBN as a GTSAM factor graph: a prior, an odometry factor per step, a factor per sighting.

Association comes from the dataset's landmark ids, or from an association array (for
instance the EKF's log replayed) so that both estimators solve the same DBN when association
was unknown.  Initial values come from dead reckoning and first sightings, or from a given
estimate.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

import gtsam
import numpy as np

from .. import models
from ..datasets import UNKNOWN, Dataset
from ..errors import GraphError
from .factors import L, X, between_factor, is_pose, prior_factor, sighting_factor

__all__ = [
    "build",
    "check_determined",
    "has_constraints",
    "key_name",
    "measurement_landmarks",
    "step_factors",
]


def key_name(key: int) -> str:
    """``X(3)`` or ``L(17)`` for a GTSAM key."""
    sym = gtsam.Symbol(key)
    return f"{chr(sym.chr()).upper()}({sym.index()})"


def measurement_landmarks(data: Dataset, association=None) -> np.ndarray:
    """``(M,)`` landmark id of every measurement (-1: not used) from ``association`` or the data.

    ``association`` may be an array of ids (``-1`` or ``None`` for unused measurements) or a
    sequence of records with ``measurement`` and ``landmark`` attributes (the EKF's log).
    """
    M = data.num_measurements
    if association is None:
        if not data.known_association:
            raise GraphError(
                f"dataset {data.name!r} has measurements without landmark ids; "
                "pass association= (for instance the EKF's association log)"
            )
        return np.asarray(data.measurement_landmark)
    items = list(association)
    if items and hasattr(items[0], "measurement"):
        ids = np.full(M, UNKNOWN)
        for r in items:
            ids[r.measurement] = UNKNOWN if r.landmark is None else r.landmark
        return ids
    ids = np.array([UNKNOWN if a is None else a for a in items], dtype=int)
    if ids.shape != (M,):
        raise GraphError(f"association has {len(ids)} entries for {M} measurements")
    return ids


def has_constraints(data: Dataset) -> bool:
    """Whether a covariance of ``data`` is singular, so that its factor gets a constrained noise
    model (:func:`~.factors.noise_model`): an exact anchor, noise-free odometry or sightings."""

    def singular(covs) -> bool:
        covs = np.asarray(covs, dtype=float).reshape(-1, *np.shape(covs)[-2:])
        if not len(covs):
            return False
        w = np.linalg.eigvalsh(covs)
        return bool(np.any(w[:, 0] <= 1e-12 * np.maximum(w[:, -1], 1e-300)))

    return singular(data.prior_cov) or singular(data.odometry_cov) or singular(data.measurement_cov)


def step_factors(data: Dataset, k: int, landmarks: np.ndarray) -> list[gtsam.NonlinearFactor]:
    """The factors that step ``k`` adds: the prior (``k = 0``) or odometry, then its sightings."""
    factors = [
        prior_factor(data.prior_mean, data.prior_cov)
        if k == 0
        else between_factor(k, data.odometry[k - 1], data.odometry_cov[k - 1], validated=True)
    ]
    rows = data.measurement_slice(k)
    for i in range(rows.start, rows.stop):
        if landmarks[i] != UNKNOWN:
            factors.append(
                sighting_factor(
                    data.sensor,
                    k,
                    int(landmarks[i]),
                    data.measurement_value[i],
                    data.measurement_cov[i],
                    validated=True,  # the Dataset checked its covariances once
                )
            )
    return factors


def _initial_guess(data: Dataset, landmarks: np.ndarray, initial) -> tuple[np.ndarray, dict]:
    """Pose ``(K + 1, 3)`` and landmark ``{id: (2,)}`` guesses."""
    if initial is not None:
        poses, lms = initial
        poses = np.asarray(poses, dtype=float)
        if poses.shape != (data.num_poses, 3):
            raise GraphError(
                f"initial poses have shape {poses.shape}, expected ({data.num_poses}, 3)"
            )
        guess = {int(j): np.asarray(m, dtype=float) for j, m in dict(lms).items()}
        if not models.sensor_model(data.sensor).places:  # the filter may not have placed all
            guess.update(_waiting_guesses(data, landmarks, poses, set(guess)))
        return poses, guess
    poses = data.dead_reckoning()
    if not models.sensor_model(data.sensor).places:
        return poses, _waiting_guesses(data, landmarks, poses, set())
    sensor = models.sensor_model(data.sensor)
    guess = {}
    for i, j in enumerate(landmarks):
        if j != UNKNOWN and int(j) not in guess:
            guess[int(j)] = sensor.inverse(
                poses[data.measurement_step[i]], data.measurement_value[i]
            )
    return poses, guess


def _waiting_guesses(data: Dataset, landmarks: np.ndarray, poses, known: set) -> dict:
    """Starting values of the landmarks not in ``known`` whose one sighting does not place
    them (range-only, bearing-only): where all their sightings from ``poses`` place them at
    all (``Sensor.place(strict=False)``: no uniqueness or parallax test, the solver refines
    it)."""
    sensor = models.sensor_model(data.sensor)
    guess = {}
    for j in sorted(set(landmarks.tolist()) - {UNKNOWN} - known):
        rows = np.flatnonzero(landmarks == j)
        placed = sensor.place(
            poses[data.measurement_step[rows]],
            data.measurement_value[rows],
            data.measurement_cov[rows, 0, 0],
            strict=False,
        )
        if placed is None:
            raise GraphError(
                f"L({j}): its {len(rows)} {sensor.measured}(s) cannot "
                "place it (ranges: at least 3, taken from positions at least 1 m apart; "
                "bearings: at least 2 crossing rays)"
            )
        guess[j] = placed.mean
    return guess


def initial_values(data: Dataset, landmarks: np.ndarray, initial=None) -> tuple[np.ndarray, dict]:
    """Initial poses and landmarks for every variable of the graph (see :func:`build`)."""
    if isinstance(initial, gtsam.Values):
        poses = np.array(
            [
                [p.x(), p.y(), p.theta()]
                for p in (initial.atPose2(X(k)) for k in range(data.num_poses))
            ]
        )
        lms = {int(j): initial.atPoint2(L(int(j))) for j in set(landmarks.tolist()) - {UNKNOWN}}
        return poses, lms
    if initial is not None and not isinstance(initial, tuple | list | Mapping):
        raise GraphError("initial must be gtsam.Values or (poses (K+1, 3), {landmark id: xy})")
    if isinstance(initial, Mapping):
        initial = (initial["poses"], initial["landmarks"])
    poses, lms = _initial_guess(data, landmarks, initial)
    missing = sorted(set(landmarks.tolist()) - {UNKNOWN} - set(lms))
    if missing:
        raise GraphError(f"no initial value for landmarks {missing[:5]}")
    return poses, lms


def build(data: Dataset, steps: int | None = None, initial=None, association=None):
    """The factor graph of the DBN over the first ``steps`` steps (all by default).

    Returns ``(gtsam.NonlinearFactorGraph, gtsam.Values)``.  ``initial`` is ``None`` (dead
    reckoning and first sightings), ``gtsam.Values``, or ``(poses, {landmark id: xy})`` (for
    example the EKF's estimates).  ``association`` is described in
    :func:`measurement_landmarks`.
    """
    landmarks = measurement_landmarks(data, association)
    if steps is not None:
        m = data.measurement_slice(steps).stop if steps < data.num_steps else data.num_measurements
        data, landmarks = data.prefix(steps), landmarks[:m]
    return graph_and_values(data, landmarks, initial)


def graph_and_values(data: Dataset, landmarks: np.ndarray, initial=None):
    """:func:`build` for landmark ids already resolved (``(M,)``, see
    :func:`measurement_landmarks`): the factor graph and its initial values."""
    graph = gtsam.NonlinearFactorGraph()
    for k in range(data.num_poses):
        for f in step_factors(data, k, landmarks):
            graph.add(f)
    poses, lms = initial_values(data, landmarks, initial)
    values = gtsam.Values()
    for k, p in enumerate(poses):
        values.insert(X(k), gtsam.Pose2(*p))
    for j in sorted(set(landmarks.tolist()) - {UNKNOWN}):
        values.insert(L(j), np.asarray(lms[j], dtype=float))
    check_determined(graph, values)
    return graph, values


def check_determined(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
    """Raise :class:`GraphError` naming a variable that no factor constrains."""
    used = set(graph.keyVector())
    for key in values.keys():
        if key not in used:
            raise GraphError(f"variable {key_name(key)} is constrained by no factor")


_NEAR = re.compile(r"near variable\s+(\d+)")


def explain_indeterminant(exc: Exception, data: Dataset | None = None, landmarks=None):
    """GTSAM's indeterminant-system error as a :class:`GraphError` naming the variable, and,
    given the ``data`` and the ``landmarks`` of its measurements, why: a landmark whose
    sightings cannot place it (one bearing puts it on a ray, one range on a circle: the DBN's
    landmark node has too few parent edges), said rather than left to GTSAM's exception."""
    found = _NEAR.search(str(exc))
    key = int(found.group(1)) if found else None
    where = key_name(key) if key is not None else "an unknown variable"
    why = "a landmark or pose lacks enough constraints"
    if key is not None and data is not None and landmarks is not None and not is_pose(key):
        why = _why_undetermined(gtsam.Symbol(key).index(), data, np.asarray(landmarks))
    return GraphError(
        f"the problem is under-determined near {where} (GTSAM: indeterminate linear system); " + why
    )


def _why_undetermined(j: int, data: Dataset, landmarks: np.ndarray) -> str:
    """Why landmark ``j``'s sightings leave it undetermined, in the sensor's terms."""
    sensor = models.sensor_model(data.sensor)
    count = int(np.sum(landmarks == j))
    if sensor.places:
        return f"L({j}) has {count} sighting(s), each of which places it: look at the poses"
    what = sensor.measured
    return (
        f"L({j}) has {count} {what}(s); one {what} puts a landmark {sensor.lone_sighting()}, so "
        f"it is determined only by several {what}s from places apart (they wait until they "
        f"place it: dbnslam.graph.arrivals)"
    )
