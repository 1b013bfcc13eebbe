"""Simulated worlds, deterministic from the seed, drawn from the DBN's own densities.

Every world is a fixed geometry (landmarks and commanded odometry); the seed drives only the
noise.  Truth follows the motion model of :mod:`dbnslam.models` exactly:
``x_0 ~ N(mu_0, Sigma_0)``, ``x_k = x_{k-1} (+) (u_k + v_k)``, and each visible landmark gives
``z = h(x_k, m) + w``.  With ``noise=False`` all draws are zero (``x_0 = mu_0``, truth equals
dead reckoning, measurements equal predictions) while the covariances keep their nominal values:
the input of the estimators' exactness tests.

Worlds (``simulate(world, ...)``; keyword options below, defaults in brackets):

``"loop"``
    A closed loop among landmarks on two rings. ``landmarks`` [24], ``radius`` [10 m],
    ``steps`` per lap [100], ``laps`` [1].
``"dissertation"``
    Duration three with two landmarks ``m1``, ``m2`` (ids 1 and 2), both seen from every pose:
    the example of Wang (2004) figs. 2.5-2.13 (``duration`` [3] poses and ``landmarks`` [2]).
``"esde"``
    15 landmarks, 400 steps, relative-position sensor with range 0.5-5 m, forward speed 0.25 m
    and turn rate 0.075 rad per step (a circle of radius 3.33 m), as in published EKF-SLAM
    consistency benchmarks.
``"twins"``
    The loop (same options) made hard for data association: :data:`TWINS`.
``"grid"``
    ``landmarks`` [1000] on a square grid of ``spacing`` [4 m], covered by a lawnmower path with
    ``step_length`` [1 m]; scales to several thousand landmarks for complexity benchmarks.

Common options: ``sensor`` (``"relative-position"``, ``"range-bearing"`` or ``"range"``),
``min_range``,
``max_range`` (m), ``fov`` (full field of view, rad, centred on the forward axis),
``measurement_sigma`` (per component of the sensor: [forward, left] m, or [bearing rad,
range m]), ``odometry_sigma`` ([dx m, dy m, dtheta rad] per step), ``prior_sigma``
([x m, y m, theta rad]), ``noise`` (bool), ``known_association`` (bool), ``track_path``
(bool, default True: each odometry command is the relative motion from the true pose to the
next planned pose, so the truth stays near the planned path; the noise ``v_k`` is still drawn
afresh, independent of everything before, as the motion model says; False drives the planned
commands open loop).

Worlds that make association hard (Neira & Tardos 2001): ``detection_probability`` [1] of each
visible landmark at each step; ``clutter_rate`` [0], the mean number of spurious measurements
per step (Poisson), uniform over the sensor's field (area between ``min_range`` and
``max_range``, within ``fov``), whose true landmark is ``-1``; ``twins`` [0 m], a second
landmark placed this far from each one (radially outward, ids after the world's), closer than
the gate when small.  Detections and clutter are drawn from their own stream of the seed, so
the noise-free twin of a world (``noise=False``) makes the same detection draws and the same
clutter points in the sensor's frame.  With ``known_association=True`` clutter gives a
dataset that names every other measurement's landmark (``-1`` for clutter, which the EKF's
``"known"`` association rejects).
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass, field, replace

import numpy as np

from .. import models, spatial
from ..errors import DatasetError
from .schema import UNKNOWN, Dataset, GroundTruth

__all__ = ["WORLDS", "simulate"]


@dataclass(frozen=True)
class _World:
    description: str
    x0: np.ndarray
    controls: np.ndarray  # (K, 3) commanded odometry
    landmark_ids: np.ndarray
    landmarks: np.ndarray  # (L, 2)
    defaults: dict = field(default_factory=dict)


_COMMON = {
    "sensor": "relative-position",
    "min_range": 0.0,
    "max_range": 8.0,
    "fov": 2 * math.pi,
    "measurement_sigma": None,  # sensor-dependent: models.Sensor.default_sigma
    "odometry_sigma": (0.05, 0.02, 0.01),
    "prior_sigma": (0.01, 0.01, 0.005),
    "track_path": True,
    "detection_probability": 1.0,
    "clutter_rate": 0.0,
    "twins": 0.0,
}


def _circle_controls(steps: int, step_length: float, turn: float) -> np.ndarray:
    return np.tile([step_length, 0.0, turn], (steps, 1))


def _loop(landmarks: int = 24, radius: float = 10.0, steps: int = 100, laps: int = 1) -> _World:
    if landmarks < 1 or radius <= 0 or steps < 3 or laps < 1:
        raise DatasetError("loop: needs landmarks >= 1, radius > 0, steps >= 3, laps >= 1")
    turn = 2 * math.pi / steps
    length = 2 * radius * math.sin(turn / 2)  # chord of the regular polygon on the circle
    angles = 2 * math.pi * np.arange(landmarks) / landmarks
    rings = np.where(np.arange(landmarks) % 2 == 0, radius - 3.0, radius + 3.0)
    lms = np.column_stack([rings * np.cos(angles), rings * np.sin(angles)])
    return _World(
        f"closed loop of radius {radius:g} m among {landmarks} landmarks, {laps} lap(s)",
        np.array([0.0, -radius, turn / 2]),
        _circle_controls(steps * laps, length, turn),
        np.arange(landmarks),
        lms,
    )


def _dissertation(duration: int = 3, landmarks: int = 2) -> _World:
    if duration < 1 or landmarks < 1:
        raise DatasetError("dissertation: needs duration >= 1 and landmarks >= 1")
    ys = np.linspace(1.0, -1.0, landmarks) if landmarks > 1 else np.zeros(1)
    return _World(
        f"duration {duration}, {landmarks} landmark(s) (Wang 2004, figs. 2.5-2.13)",
        np.zeros(3),
        np.tile([1.0, 0.0, 0.1], (duration - 1, 1)),
        np.arange(1, landmarks + 1),
        np.column_stack([np.full(landmarks, 1.0 + duration), ys * max(1, landmarks - 1)]),
        {
            "odometry_sigma": (0.1, 0.05, 0.02),
            "prior_sigma": (0.1, 0.1, 0.05),
            "measurement_sigma": None,
            "max_range": 10.0,
            "track_path": False,
        },
    )


def _esde() -> _World:
    speed, turn, steps = 0.25, 0.075, 400
    radius = speed / (2 * math.sin(turn / 2))
    n = 15
    angles = 2 * math.pi * np.arange(n) / n
    rings = np.where(np.arange(n) % 2 == 0, radius - 1.2, radius + 1.2)
    lms = np.column_stack([rings * np.cos(angles), rings * np.sin(angles)])
    return _World(
        "circle of radius 3.33 m among 15 landmarks, 400 steps (EKF consistency benchmark)",
        np.array([0.0, -radius, turn / 2]),
        _circle_controls(steps, speed, turn),
        np.arange(n),
        lms,
        {
            "min_range": 0.5,
            "max_range": 5.0,
            "odometry_sigma": (0.0125, 0.005, 0.0075),
            "measurement_sigma": (0.05, 0.05),
            "prior_sigma": (0.0, 0.0, 0.0),
        },
    )


def _grid(landmarks: int = 1000, spacing: float = 4.0, step_length: float = 1.0) -> _World:
    if landmarks < 1 or spacing <= 0 or step_length <= 0:
        raise DatasetError("grid: needs landmarks >= 1, spacing > 0, step_length > 0")
    side = math.ceil(math.sqrt(landmarks))
    rows = math.ceil(landmarks / side)
    ij = np.array([(i % side, i // side) for i in range(landmarks)], dtype=float)
    lms = ij * spacing
    run = max(1, round(side * spacing / step_length))  # straight steps along one row
    climb = max(1, round(spacing / step_length))
    straight, turn_left, turn_right = [step_length, 0, 0], [0, 0, math.pi / 2], [0, 0, -math.pi / 2]
    controls = []
    for r in range(rows):
        controls += [straight] * run
        if r < rows - 1:
            turn = turn_left if r % 2 == 0 else turn_right
            controls += [turn] + [straight] * climb + [turn]
    return _World(
        f"{landmarks} landmarks on a {spacing:g} m grid, lawnmower path",
        np.array([-spacing / 2, spacing / 2, 0.0]),
        np.array(controls, dtype=float),
        np.arange(landmarks),
        lms,
        {"max_range": 1.25 * spacing, "odometry_sigma": (0.02, 0.01, 0.005)},
    )


def _twins(landmarks: int = 24, radius: float = 10.0, steps: int = 100, laps: int = 1) -> _World:
    loop = _loop(landmarks, radius, steps, laps)
    return replace(
        loop,
        description=f"{loop.description}; twins 0.6 m apart, clutter, no landmark ids",
        defaults=dict(TWINS),
    )


#: The ``"twins"`` world: the loop where nearest neighbour fails and JCBB does not (Neira &
#: Tardos 2001): each landmark with a twin 0.6 m away, 0.2 clutter measurements per step, a
#: heading noise that makes the loop's closure uncertain, and no landmark ids.
TWINS = {
    "twins": 0.6,
    "clutter_rate": 0.2,
    "odometry_sigma": (0.05, 0.02, 0.02),
    "measurement_sigma": (0.05, 0.05),
    "known_association": False,
}

WORLDS = {
    "loop": _loop,
    "dissertation": _dissertation,
    "esde": _esde,
    "grid": _grid,
    "twins": _twins,
}


def check_seed(seed, where: str) -> None:
    """A seed is ``None`` or a whole number >= 0 (numpy's ``SeedSequence``)."""
    whole = isinstance(seed, int | np.integer) and not isinstance(seed, bool)
    if seed is not None and not (whole and seed >= 0):
        raise DatasetError(f"{where}: seed must be a whole number >= 0 (or None), got {seed!r}")


def _check_geometry(world: str, options: dict) -> dict:
    """The world's own options (``steps``, ``landmarks``, ``radius``, ...) checked by their
    defaults' types - whole numbers >= 1 where the default is one (then made ``int``),
    positive numbers otherwise - and returned."""
    defaults = inspect.signature(WORLDS[world]).parameters
    options = dict(options)
    for name in _WORLD_OPTIONS[world]:
        if name not in options:
            continue
        value, default = options[name], defaults[name].default
        number = isinstance(value, int | float | np.integer | np.floating)
        if isinstance(value, bool) or not number or not np.isfinite(value) or value <= 0:
            raise DatasetError(
                f"simulate({world!r}): {name} must be a positive number, got {value!r}"
            )
        if isinstance(default, int):
            if not float(value).is_integer():
                raise DatasetError(
                    f"simulate({world!r}): {name} must be a whole number >= 1, got {value!r}"
                )
            options[name] = int(value)
    return options


_WORLD_OPTIONS = {
    "loop": ("landmarks", "radius", "steps", "laps"),
    "dissertation": ("duration", "landmarks"),
    "esde": (),
    "grid": ("landmarks", "spacing", "step_length"),
    "twins": ("landmarks", "radius", "steps", "laps"),
}


def _check_scene(world: str, cfg: dict) -> dict:
    """The association-hardness options, checked."""
    out = {}
    for name, low, high in (
        ("detection_probability", 0.0, 1.0),
        ("clutter_rate", 0.0, np.inf),
        ("twins", 0.0, np.inf),
    ):
        value = cfg[name]
        number = isinstance(value, int | float | np.integer | np.floating)
        ok = number and not isinstance(value, bool) and np.isfinite(value)
        ok = ok and (low < value <= high if name == "detection_probability" else value >= low)
        if not ok:
            want = "in (0, 1]" if name == "detection_probability" else "a finite number >= 0"
            raise DatasetError(f"simulate({world!r}): {name} must be {want}, got {value!r}")
        out[name] = float(value)
    return out


def _with_twins(geometry: _World, distance: float) -> _World:
    """The world with a second landmark ``distance`` radially outward of each landmark (from
    the landmarks' centroid; along +x for a landmark at the centroid)."""
    centre = geometry.landmarks.mean(axis=0)
    out = geometry.landmarks - centre
    norm = np.hypot(out[:, 0], out[:, 1])
    direction = np.where(norm[:, None] > 0, out / np.maximum(norm, 1e-300)[:, None], [1.0, 0.0])
    twins = geometry.landmarks + distance * direction
    first = int(geometry.landmark_ids.max()) + 1
    return replace(
        geometry,
        description=f"{geometry.description}, each with a twin {distance:g} m away",
        landmark_ids=np.concatenate([geometry.landmark_ids, first + np.arange(len(twins))]),
        landmarks=np.concatenate([geometry.landmarks, twins]),
    )


def _clutter(pose: np.ndarray, cfg: dict, rate: float, rng) -> np.ndarray:
    """``(c, 2)`` world points of one step's clutter: ``c ~ Poisson(rate)``, uniform over the
    sensor's field (by area) around ``pose``."""
    if rate <= 0:
        return np.empty((0, 2))
    c = int(rng.poisson(rate))
    lo, hi = max(cfg["min_range"], 1e-3), cfg["max_range"]
    r = np.sqrt(rng.uniform(lo**2, hi**2, c))
    b = rng.uniform(-cfg["fov"] / 2, cfg["fov"] / 2, c)
    q = np.column_stack([r * np.cos(b), r * np.sin(b)])
    return spatial.compound_point(pose, q)


def simulate(
    world: str = "loop",
    seed: int | None = 0,
    noise: bool = True,
    known_association: bool | None = None,
    **options,
) -> Dataset:
    """Simulate a world (see the module docstring for worlds and options).

    ``known_association``: whether measurements carry their landmark's id; default ``True``
    except for the ``"twins"`` world.

    Returns a :class:`Dataset` with ground truth (poses, landmarks and the true landmark of
    every measurement).  The same ``seed`` gives the same dataset.
    """
    if world not in WORLDS:
        raise DatasetError(f"unknown world {world!r}; choose from {sorted(WORLDS)}")
    allowed = set(_WORLD_OPTIONS[world]) | set(_COMMON)
    if unknown := sorted(set(options) - allowed):
        raise DatasetError(
            f"simulate({world!r}): unknown options {unknown}; accepted: {sorted(allowed)}"
        )
    check_seed(seed, f"simulate({world!r})")
    options = _check_geometry(world, options)
    geometry = WORLDS[world](**{k: v for k, v in options.items() if k in _WORLD_OPTIONS[world]})
    cfg = {**_COMMON, **geometry.defaults, **{k: v for k, v in options.items() if k in _COMMON}}
    if known_association is None:
        known_association = cfg.pop("known_association", True)
    cfg.pop("known_association", None)
    sensor = models.sensor_model(cfg["sensor"])
    sigma = cfg["measurement_sigma"] or sensor.default_sigma
    if "measurement_sigma" not in options and len(sigma) != sensor.dim:
        sigma = sensor.default_sigma  # the world's default is for another sensor
    for name, value, n in (
        ("measurement_sigma", sigma, sensor.dim),
        ("odometry_sigma", cfg["odometry_sigma"], 3),
        ("prior_sigma", cfg["prior_sigma"], 3),
    ):
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise DatasetError(f"simulate({world!r}): {name} must be {n} numbers") from None
        if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise DatasetError(
                f"simulate({world!r}): {name} needs {n} entries, finite standard deviations "
                f">= 0, "
                f"got {np.asarray(value).tolist()}"
            )
    scene = _check_scene(world, cfg)
    if scene["twins"] > 0:
        geometry = _with_twins(geometry, scene["twins"])
    R = np.diag(np.square(np.asarray(sigma, dtype=float)))
    Q = np.diag(np.square(np.asarray(cfg["odometry_sigma"], dtype=float)))
    P0 = np.diag(np.square(np.asarray(cfg["prior_sigma"], dtype=float)))
    if R.shape != (sensor.dim,) * 2 or Q.shape != (3, 3) or P0.shape != (3, 3):
        raise DatasetError(
            f"measurement_sigma needs {sensor.dim} entries, odometry_sigma and prior_sigma 3"
        )
    rng = np.random.default_rng(seed)

    K = len(geometry.controls)
    planned = np.empty((K + 1, 3))
    planned[0] = geometry.x0  # the path the world's commands trace without noise
    for k in range(1, K + 1):
        planned[k] = models.motion_mean(planned[k - 1], geometry.controls[k - 1])
    truth = np.empty((K + 1, 3))
    odometry = geometry.controls.copy()
    truth[0] = models.sample_prior(geometry.x0, P0, rng) if noise else geometry.x0
    for k in range(1, K + 1):
        if not noise:
            truth[k] = planned[k]
            continue
        if cfg["track_path"]:  # the command that would reach the next planned pose
            odometry[k - 1] = spatial.tail_to_tail(truth[k - 1], planned[k])
        truth[k] = models.sample_motion(truth[k - 1], odometry[k - 1], Q, rng)

    m_step, m_val, m_lm = [], [], []
    local = models.RelativePositionSensor()
    scene_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
    for k in range(K + 1):
        q = local.predict(truth[k], geometry.landmarks)  # every landmark in the robot frame
        rng_k = np.hypot(q[:, 0], q[:, 1])
        bearing = np.arctan2(q[:, 1], q[:, 0])
        visible = (
            (rng_k >= cfg["min_range"])
            & (rng_k <= cfg["max_range"])
            & (np.abs(bearing) <= cfg["fov"] / 2 + 1e-12)
        )
        if scene["detection_probability"] < 1:
            visible &= scene_rng.random(len(visible)) < scene["detection_probability"]
        seen = geometry.landmarks[visible]
        z = sensor.sample(truth[k], seen, R, rng) if noise else sensor.predict(truth[k], seen)
        clutter = _clutter(truth[k], cfg, scene["clutter_rate"], scene_rng)
        m_step.append(np.full(len(seen) + len(clutter), k))
        m_val.append(np.concatenate([z, sensor.predict(truth[k], clutter)]))
        m_lm.append(
            np.concatenate([geometry.landmark_ids[visible], np.full(len(clutter), UNKNOWN)])
        )
    m_step, m_val = np.concatenate(m_step), np.concatenate(m_val)
    true_ids = np.concatenate(m_lm).astype(int)
    M = len(m_step)
    params = {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.items()}
    params["measurement_sigma"] = list(sigma)
    return Dataset(
        name=world,
        sensor=sensor.kind,
        prior_mean=geometry.x0,
        prior_cov=P0,
        odometry=odometry,
        odometry_cov=np.broadcast_to(Q, (K, 3, 3)),
        measurement_step=m_step,
        measurement_value=m_val,
        measurement_cov=np.broadcast_to(R, (M, *R.shape)),
        measurement_landmark=true_ids if known_association else np.full(M, UNKNOWN),
        truth=GroundTruth(truth, geometry.landmark_ids, geometry.landmarks, true_ids),
        metadata={
            "source": "simulated",
            "world": world,
            "description": geometry.description,
            "seed": seed,
            "noise": noise,
            "options": dict(options),
            "parameters": params,
        },
    )
