"""Probe worlds: small noise-free worlds, started at the truth, that isolate one stage each.

On noise-free data a filter of this DBN started at the truth linearizes where the smoother does,
so every number it reports is the smoother's (DESIGN.md, "What proves the two sides agree"): its
pose and covariance at step ``k`` are iSAM2's filtering marginal, its final joint is batch's.
Each probe below is built so that only one stage of section 2.2 acts, in the order the stages
first act in a run, so the first probe whose result differs names the stage that is wrong:

``prediction``
    odometry only, 24 steps turning 15 deg each, with a sideways component, so that the heading
    goes all round the circle (a process noise added in the wrong frame, a motion Jacobian that
    ignores the heading, show at some heading); eqs. 2.20-2.22.
``initialization``
    five steps of odometry, then one landmark seen once: the final joint over (pose, landmark)
    holds the new landmark's mean, covariance and cross-covariance with the pose; eqs.
    2.16-2.19.
``same-step landmarks``
    the same, with two landmarks first seen in the same step: their cross-covariance, which the
    seed's (2.19) prints as zero (it is ``G_x1 P_xx G_x2^T``).
``update``
    a landmark seen at step 2 and seen again at step 6 only: the final joint after that one
    update (Jacobians, noise, linearization point); eqs. 2.23-2.29.
``update mean``
    the same, the re-sighting offset by a fifth of its standard deviation: how far the update
    moves the mean (the innovation's sign, the gain).  Compared with the smoother's response to
    the same offset, to 5 % of the move (the two differ at second order in the offset).
``wrapping``
    the heading crosses +-pi, and the last sighting's true bearing is just under pi while the
    measured one, offset as in ``update mean``, is just past it (wrapped to near -pi): an
    innovation that is not wrapped moves the mean by about 2 pi worth (range-bearing; with the
    relative-position sensor only the heading crosses).

Range-only data have no one-sighting initialization: their probes are ``prediction`` only
(the others are reported as skipped, with the reason).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import models
from ..datasets import Dataset, GroundTruth
from ..spatial import compound

__all__ = ["OFFSET", "PROBES", "Probe", "probe_worlds"]

#: The probes in the order they run; the stage each one isolates.
PROBES = {
    "prediction": "prediction",
    "initialization": "initialization",
    "same-step landmarks": "initialization",
    "update": "update",
    "update mean": "update",
    "wrapping": "update",
}

#: The offset of the last sighting in the ``update mean`` and ``wrapping`` probes, in standard
#: deviations of each component.
OFFSET = 0.2


@dataclass(frozen=True)
class Probe:
    """One probe: ``name`` (a key of :data:`PROBES`), the ``stage`` it isolates, ``what`` it
    does in words, its noise-free :class:`~dbnslam.datasets.Dataset` (``data``, with the truth),
    and ``offset``: the measurement row offset from its noise-free value (``None``: none)."""

    name: str
    stage: str
    what: str
    data: Dataset
    offset: int | None = None


def _world(
    name: str,
    sensor: str,
    start: np.ndarray,
    controls: np.ndarray,
    sightings: list[tuple[int, int]],
    landmarks: dict[int, np.ndarray],
    R: np.ndarray,
    Q: np.ndarray,
    P0: np.ndarray,
    offset_last: np.ndarray | None = None,
) -> Dataset:
    """A noise-free world: poses by compounding ``controls`` from ``start``, every sighting
    ``(step, landmark)`` its exact prediction (the last one plus ``offset_last``)."""
    model = models.sensor_model(sensor)
    poses = [np.asarray(start, dtype=float)]
    for u in controls:
        poses.append(compound(poses[-1], u))
    poses = np.array(poses)
    steps = np.array([k for k, _ in sightings], dtype=int)
    ids = np.array([j for _, j in sightings], dtype=int)
    z = np.array([model.predict(poses[k], landmarks[j]) for k, j in sightings]).reshape(
        len(sightings), model.dim
    )
    if offset_last is not None and len(z):
        z[-1] = z[-1] + offset_last
        for a in model.angle_components:  # a bearing stays in (-pi, pi]
            z[-1, a] = math.atan2(math.sin(z[-1, a]), math.cos(z[-1, a]))
    order = sorted(landmarks)
    truth = GroundTruth(
        poses=poses,
        landmark_ids=np.array(order, dtype=int),
        landmarks=np.array([landmarks[j] for j in order]).reshape(-1, 2),
        association=ids.copy(),
    )
    K = len(controls)
    return Dataset(
        name=f"probe: {name}",
        sensor=sensor,
        prior_mean=poses[0].copy(),
        prior_cov=np.array(P0, dtype=float),
        odometry=np.array(controls, dtype=float).reshape(K, 3),
        odometry_cov=np.broadcast_to(Q, (K, 3, 3)).copy(),
        measurement_step=steps,
        measurement_value=z,
        measurement_cov=np.broadcast_to(R, (len(sightings), model.dim, model.dim)).copy(),
        measurement_landmark=ids,
        truth=truth,
        metadata={"source": "probe", "probe": name, "noise": offset_last is None},
    )


def _ahead(pose: np.ndarray, body: tuple[float, float]) -> np.ndarray:
    """The point at ``body`` (forward, left, metres) in the frame of ``pose``."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return pose[:2] + np.array([c * body[0] - s * body[1], s * body[0] + c * body[1]])


def _poses(start, controls) -> np.ndarray:
    out = [np.asarray(start, dtype=float)]
    for u in controls:
        out.append(compound(out[-1], u))
    return np.array(out)


def probe_worlds(sensor: str, R, Q, P0) -> list[Probe]:
    """The probes of module docstring for ``sensor`` with measurement covariance ``R`` ``(d,
    d)``, odometry covariance ``Q`` ``(3, 3)`` (additive on ``[dx, dy, dtheta]``, the robot's
    frame) and prior covariance ``P0`` ``(3, 3)`` (a prior known exactly is widened to 1 cm and
    0.5 deg, so that the prediction and the initialization act on a pose that is uncertain)."""
    R, Q, P0 = (np.asarray(a, dtype=float) for a in (R, Q, P0))
    if np.any(np.linalg.eigvalsh(P0) <= 0):
        P0 = P0 + np.diag([1e-4, 1e-4, math.radians(0.5) ** 2])
    start = np.array([0.3, -0.2, 0.4])
    turn = np.tile([0.5, 0.1, 2 * math.pi / 24], (24, 1))
    probes = [
        Probe(
            "prediction",
            "prediction",
            "24 steps of odometry turning 15 deg each (the heading all round the circle), no "
            "landmark",
            _world("prediction", sensor, start, turn, [], {}, R, Q, P0),
        )
    ]
    model = models.sensor_model(sensor)
    if not model.places:  # the stages after prediction need a landmark one sighting places
        return probes
    walk = np.tile([0.5, 0.1, 0.3], (6, 1))
    poses = _poses(start, walk)
    near = {1: _ahead(poses[5], (1.5, 0.8)), 2: _ahead(poses[5], (1.2, -1.0))}
    probes.append(
        Probe(
            "initialization",
            "initialization",
            "five steps of odometry, then one landmark seen once",
            _world("initialization", sensor, start, walk[:5], [(5, 1)], {1: near[1]}, R, Q, P0),
        )
    )
    probes.append(
        Probe(
            "same-step landmarks",
            "initialization",
            "five steps of odometry, then two landmarks seen for the first time in one step",
            _world(
                "same-step landmarks", sensor, start, walk[:5], [(5, 1), (5, 2)], near, R, Q, P0
            ),
        )
    )
    seen = {1: _ahead(poses[2], (1.5, 1.2))}
    sd = np.sqrt(np.diag(R))
    probes.append(
        Probe(
            "update",
            "update",
            "a landmark seen at step 2 and seen again at step 6 only",
            _world("update", sensor, start, walk, [(2, 1), (6, 1)], seen, R, Q, P0),
        )
    )
    probes.append(
        Probe(
            "update mean",
            "update",
            f"as 'update', the second sighting offset by {OFFSET:g} of its standard deviation",
            _world(
                "update mean", sensor, start, walk, [(2, 1), (6, 1)], seen, R, Q, P0, OFFSET * sd
            ),
            offset=1,
        )
    )
    # the heading crosses +-pi; the last sighting's bearing just under pi, measured just past it
    cross = np.tile([0.5, 0.0, 0.12], (6, 1))
    start_w = np.array([0.0, 0.0, math.pi - 0.5])
    poses_w = _poses(start_w, cross)
    behind = {
        1: _ahead(poses_w[1], (1.5, 0.5)),
        2: _ahead(poses_w[6], (-2.0 * math.cos(0.01), 2.0 * math.sin(0.01))),
    }
    offset = OFFSET * sd
    if (b := model.component("bearing")) is not None:  # past pi: +2 sigma_b crosses the edge
        offset = np.zeros(model.dim)
        offset[b] = 0.02 + 0.01 * sd[b]
    probes.append(
        Probe(
            "wrapping",
            "update",
            "the heading crosses +-pi, and the last bearing is measured just past +pi",
            _world(
                "wrapping",
                sensor,
                start_w,
                cross,
                [(1, 1), (4, 1), (5, 2), (6, 2)],
                behind,
                R,
                Q,
                P0,
                offset,
            ),
            offset=3,
        )
    )
    return probes
