"""The DBN's conditional densities, one definition shared by the EKF and the smoother.

Wang (2004) sec. 2.2 writes the SLAM DBN with three kinds of density:

* the prior ``p(x0) = N(mu0, Sigma0)``;
* the motion model (2.20) ``x_k = f(x_{k-1}, u_k) + v_k``, here in the form the toolkit uses
  everywhere: the noise enters the odometry in the previous robot frame,
  ``x_k = x_{k-1} (+) (u_k + v_k)`` with ``v_k ~ N(0, Q_k)`` and ``u_k = [dx, dy, dtheta]``;
* the perception model (2.17) ``z = h(x_k, m) + w``, ``w ~ N(0, R)``, for one landmark ``m``.
  Four sensors are registered (:func:`register`, :func:`sensor_model`):
  :class:`RelativePositionSensor` (the dissertation's: the landmark in the robot frame, the
  tail-to-tail relationship, ``z = [forward, left]`` in metres), :class:`RangeBearingSensor`
  (``z = [bearing, range]`` in radians and metres, the component order of
  ``gtsam.BearingRange2D``), and two one-dimensional ones without an inverse:
  :class:`RangeSensor` (``z = [range]``, ``gtsam.RangeFactor2D``: one range puts a landmark on
  a circle, :mod:`dbnslam.trilateration` places it from several) and :class:`BearingSensor`
  (``z = [bearing]``, ``gtsam.BearingFactor2D``: one bearing puts it on a ray,
  :mod:`dbnslam.triangulation` places it from several crossing at a parallax).

Each model gives its mean function, its Jacobians, the inverse used to initialize a landmark
(eq. 2.18) and sampling for simulation.  The GTSAM noise conversions of DESIGN.md are plain
numpy functions here (:func:`odometry_cov_to_tangent`, :func:`prior_cov_to_tangent`), so the
graph side only calls them.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from . import checks, spatial
from .errors import InvalidArgument, InvalidType, ModelError
from .numerics import congruence, wrapped_difference
from .triangulation import MIN_PARALLAX, triangulate
from .trilateration import trilaterate

__all__ = [
    "PLACING_SENSORS",
    "BearingSensor",
    "SENSOR_KINDS",
    "RangeBearingSensor",
    "RangeSensor",
    "RelativePositionSensor",
    "Sensor",
    "motion_jacobians",
    "motion_linearization",
    "motion_mean",
    "odometry_cov_to_tangent",
    "odometry_cov_to_tangent_unchecked",
    "prior_cov_to_tangent",
    "sample_gaussian",
    "sample_motion",
    "sample_prior",
    "register",
    "sensor_kinds",
    "sensor_model",
]

SENSOR_KINDS = ("relative-position", "range-bearing", "range", "bearing")
#: The sensors one measurement of which places a landmark (they have an inverse, eq. 2.18:
#: ``Sensor.places``).
PLACING_SENSORS = ("relative-position", "range-bearing")


def sample_gaussian(cov, rng: np.random.Generator, size: int | None = None) -> np.ndarray:
    """Zero-mean samples with covariance ``cov`` (``(d, d)``, PSD; a zero matrix gives zeros).

    Raises :class:`~dbnslam.errors.InvalidArgument` for a ``cov`` that is not a square,
    symmetric positive semi-definite matrix (a negative variance is refused, not clipped)."""
    cov = np.asarray(cov, dtype=float)
    root = _square_root(cov.tobytes(), cov.shape)
    shape = (root.shape[0],) if size is None else (size, root.shape[0])
    return rng.standard_normal(shape) @ root.T


@functools.lru_cache(maxsize=256)
def _square_root(data: bytes, shape: tuple) -> np.ndarray:
    """``V sqrt(w)`` of the checked covariance with these bytes (a simulation draws thousands
    of times from a few covariances: each is checked and factored once)."""
    cov = np.frombuffer(data, dtype=float).reshape(shape)
    dim = cov.shape[0] if cov.ndim in (1, 2) else 1
    cov = checks.covariance(cov, dim, "cov", "sample_gaussian")
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    root = V * np.sqrt(np.clip(w, 0.0, None))
    root.flags.writeable = False
    return root


@functools.lru_cache(maxsize=256)
def _checked_covariance(data: bytes, shape: tuple, name: str, where: str) -> None:
    """:func:`dbnslam.checks.covariance` of the matrix with these bytes, once per matrix."""
    checks.covariance(np.frombuffer(data, dtype=float).reshape(shape), 3, name, where)


# ------------------------------------------------------------------------------ prior


def sample_prior(mean, cov, rng: np.random.Generator) -> np.ndarray:
    """One draw of ``x0 ~ N(mean, cov)``, heading wrapped."""
    x0 = np.asarray(mean, dtype=float) + sample_gaussian(cov, rng)
    x0[2] = spatial.wrap_angle(x0[2])
    return x0


# ----------------------------------------------------------------------------- motion


def motion_mean(x_prev, u) -> np.ndarray:
    """Mean of ``p(x_k | x_{k-1}, u_k)``: ``x_{k-1} (+) u_k`` (eq. 2.21)."""
    return spatial.compound(x_prev, u)


def motion_linearization(x_prev, u) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(motion_mean, *motion_jacobians)`` in one pass: ``x_{k-1} (+) u_k`` (eq. 2.21) and
    ``grad1(+)``, ``grad2(+)`` there (2.22)."""
    return spatial.compound_linearization(x_prev, u)


def motion_jacobians(x_prev, u) -> tuple[np.ndarray, np.ndarray]:
    """``(F, G)``: derivatives of the motion mean w.r.t. ``x_{k-1}`` (``grad1(+)``) and the
    odometry noise ``v_k`` (``grad2(+)``); the predicted covariance is ``F P F^T + G Q G^T``
    (eq. 2.22)."""
    return spatial.compound_jacobians(x_prev, u)


def sample_motion(x_prev, u, Q, rng: np.random.Generator) -> np.ndarray:
    """One draw of ``x_k = x_{k-1} (+) (u_k + v_k)``, ``v_k ~ N(0, Q)``: ``x_prev``, ``u``
    ``(3,)``, ``Q`` ``(3, 3)``, ``rng`` a ``numpy.random.Generator``."""
    try:
        Q = np.asarray(Q, dtype=float)
    except (TypeError, ValueError):
        raise InvalidType("models.sample_motion: Q must be a (3, 3) matrix") from None
    _checked_covariance(Q.tobytes(), Q.shape, "Q", "models.sample_motion")
    u = checks.vector(u, 3, "u", "models.sample_motion")
    if not isinstance(rng, np.random.Generator):
        raise InvalidType(
            f"models.sample_motion: rng must be a numpy.random.Generator "
            f"(np.random.default_rng(seed)), not {type(rng).__name__}"
        )
    return spatial.compound(x_prev, u + sample_gaussian(Q, rng))


# -------------------------------------------------------------------- noise conversions


def odometry_cov_to_tangent(u, Q) -> np.ndarray:
    """Odometry covariance for ``gtsam.BetweenFactorPose2``.

    ``J Q J^T`` with ``J = blkdiag(R(dtheta)^T, 1)``.

    The model puts the noise on ``u = [dx, dy, dtheta]`` in the previous robot frame; the
    factor puts it in the tangent space of the relative pose, ``Log(u^-1 (u + v))``, whose
    first-order value is ``J v``.  ``u`` is ``(3,)`` or ``(..., 3)``, ``Q`` ``(..., 3, 3)``.
    """
    u = np.asarray(u, dtype=float)
    where = "models.odometry_cov_to_tangent"
    if u.ndim == 0 or u.shape[-1] != 3:
        raise InvalidArgument(f"{where}: u must have shape (..., 3), got {u.shape}")
    Q = np.asarray(Q, dtype=float)
    if Q.ndim < 2 or Q.shape[-2:] != (3, 3):
        raise InvalidArgument(f"{where}: Q must have shape (..., 3, 3), got {Q.shape}")
    checks.covariances(Q.reshape(-1, 3, 3), 3, "Q", where)  # symmetric PSD, each of them
    return odometry_cov_to_tangent_unchecked(u, Q)


def odometry_cov_to_tangent_unchecked(u, Q) -> np.ndarray:
    """:func:`odometry_cov_to_tangent` of arrays already checked (a validated
    :class:`~dbnslam.Dataset`'s odometry, step by step in the graph builders)."""
    J = np.swapaxes(spatial.global_from_tangent_jacobian(np.asarray(u)[..., 2]), -1, -2)
    return congruence(J, Q)


def prior_cov_to_tangent(x0, cov) -> np.ndarray:
    """Prior covariance for ``gtsam.PriorFactorPose2``.

    ``J Sigma0 J^T`` with ``J = blkdiag(R(theta0)^T, 1)``.

    The prior is a global perturbation of ``x0``; GTSAM's error ``Log(mu0^-1 x0)`` is its
    rotation into the body frame of ``mu0``.
    """
    x0 = np.asarray(x0, dtype=float)
    J = np.swapaxes(spatial.global_from_tangent_jacobian(x0[..., 2]), -1, -2)
    return congruence(J, cov)


# ---------------------------------------------------------------------------- sensors


class Sensor:
    """Perception model ``z = h(x, m) + w`` for one landmark (eq. 2.17); ``dim``-dimensional
    measurements (2, or 1 for :class:`RangeSensor`).

    What the toolkit knows of a sensor is here, read by the EKF, the graph builder, the
    datasets, the report and the figures (none of them compares sensor kinds; the registry is
    :func:`sensor_model`).  Subclasses set:

    ``kind``
        the name in datasets and on the command line;
    ``dim``, ``components``, ``angle_components``
        the measurement's dimension, its components' names with units, and which are angles
        (wrapped in residuals and samples);
    ``places``
        whether one measurement places a landmark (:meth:`inverse`, eq. 2.18); where not, a
        landmark waits for several (:meth:`place`), its sightings held by the EKF (in clones
        of the poses they were taken at, :mod:`dbnslam.ekf.cloning`) and by the smoothers
        (:mod:`dbnslam.graph.arrivals`) until they place it;
    ``initialization``
        where ``places`` is false, how: ``"trilateration"`` (ranges,
        :mod:`dbnslam.trilateration`; the EKF's ``range_initialization`` chooses fit or
        cloning) or ``"triangulation"`` (bearings, :mod:`dbnslam.triangulation`, the parallax
        test; the EKF clones);
    ``default_sigma``
        the simulator's measurement standard deviations, per component;
    ``gtsam_factor``
        the GTSAM factor a sighting becomes (:func:`dbnslam.graph.factors.sighting_factor`);
    ``g2o_edge``
        the g2o edge a sighting is written as, ``None`` where the format has none;
    ``drawn_as``
        how a sighting is drawn in the figures and the stage explorer (:mod:`dbnslam.scenes`):
        ``"point"`` (where its inverse puts the landmark), ``"circle"`` (a range) or ``"ray"``
        (a bearing);
    ``_kernel``
        the number of its measurement model among the compiled EKF kernels
        (:mod:`dbnslam.ekf.kernels`: 0 relative position, 1 range-bearing, 2 range, 3
        bearing), read as :attr:`kernel`; not inherited (a subclass may change the model the
        kernel computes), so a sensor that does not set it runs on the readable stages.

    The dataset files follow ``dim``: a CSV measurement row holds ``v1 .. v{dim}`` and the
    upper triangle of its covariance (:mod:`dbnslam.datasets.csvdata`).  A new sensor is one
    subclass and :func:`register`.

    Arrays broadcast over leading dimensions like :mod:`dbnslam.spatial`.
    """

    kind: str = ""
    components: tuple[str, ...] = ("", "")
    angle_components: tuple[int, ...] = ()
    dim = 2
    places = True
    initialization: str | None = None
    default_sigma: tuple[float, ...] = ()
    gtsam_factor = ""
    g2o_edge: str | None = None
    drawn_as = "point"

    @property
    def kernel(self) -> int | None:
        """This class's own ``_kernel`` (class docstring), ``None`` where it sets none."""
        return vars(type(self)).get("_kernel")

    def component(self, unit_name: str) -> int | None:
        """The index of the component named ``unit_name`` (``"range"``, ``"bearing"``), or
        ``None`` where the sensor measures none."""
        names = [c.split(" [")[0] for c in self.components]
        return names.index(unit_name) if unit_name in names else None

    @property
    def measured(self) -> str:
        """The name of the first component, for messages: ``"range"``, ``"bearing"``."""
        return self.components[0].split(" [")[0]

    def lone_sighting(self) -> str:
        """Where one sighting leaves a landmark, for a sensor whose ``places`` is false."""
        shapes = {"ray": "on a ray (its depth unknown)", "circle": "on a circle"}
        return shapes.get(self.drawn_as, "on a curve")

    def _no_inverse(self, x, z):
        """The inverse of a sensor one sighting of which places nothing: refused, saying why."""
        raise ModelError(  # the initialization is named after its module
            f"a {self.measured} alone cannot place a landmark (it lies "
            f"{self.lone_sighting()}); {self.measured}-only landmarks are placed from several "
            f"{self.measured}s (dbnslam.{self.initialization})"
        )

    def predict(self, x, m) -> np.ndarray:  # pragma: no cover - abstract
        """Predicted measurement ``h(x, m)``."""
        raise NotImplementedError

    def jacobians(self, x, m) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        """``(H_x, H_m)``: derivatives of ``h`` w.r.t. pose (``(..., dim, 3)``) and landmark
        (``(..., dim, 2)``)."""
        raise NotImplementedError

    def linearize(self, x, m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(predict(x, m), *jacobians(x, m))`` (a sensor may compute them in one pass)."""
        return (self.predict(x, m), *self.jacobians(x, m))

    def inverse(self, x, z) -> np.ndarray:  # pragma: no cover
        """Landmark position ``g(x, z)`` that measurement ``z`` from pose ``x`` implies (2.18)."""
        raise NotImplementedError

    def inverse_jacobians(self, x, z) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        """``(G_x, G_z)``: derivatives of the inverse w.r.t. pose and measurement (eq. 2.19)."""
        raise NotImplementedError

    def place(self, poses, z, variances, position_covs=None, strict: bool = True):
        """Where ``n`` sightings ``z`` ``(n, dim)`` from ``poses`` ``(n, 3)`` (noise
        ``variances`` ``(n,)`` of a one-dimensional measurement; the robot's position
        uncertainty ``position_covs`` ``(n, 2, 2)`` where known) place their landmark: an
        object with ``mean`` ``(2,)`` and ``cov``, or ``None`` while they do not (sensors
        whose ``places`` is false).  ``strict=False``: any point they determine at all, as a
        solver's starting value (no uniqueness or parallax test)."""
        raise ModelError(f"{self.kind}: one measurement places a landmark (inverse)")

    def residual(self, z, z_hat) -> np.ndarray:
        """Innovation ``measured - predicted`` (DESIGN.md: not the printed sign of 2.23)."""
        return wrapped_difference(z, z_hat, self.angle_components)

    def sample(self, x, m, R, rng: np.random.Generator) -> np.ndarray:
        """Noisy measurements ``h(x, m) + w``, ``w ~ N(0, R)`` (angles wrapped).

        ``m`` is ``(2,)`` for one measurement or ``(n, 2)`` for ``n`` independent ones.
        """
        z = self.predict(x, m)
        z = z + sample_gaussian(R, rng, size=None if z.ndim == 1 else z.shape[0])
        for i in self.angle_components:
            z[..., i] = spatial.wrap_angle(z[..., i])
        return z

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class RelativePositionSensor(Sensor):
    """The dissertation's sensor: the landmark in the robot frame, ``z = [forward, left]`` (m).

    ``h`` is the tail-to-tail relationship of the robot and the landmark, eq. (2.25), i.e.
    ``gtsam.Pose2.transformTo``; its inverse is ``x (+) z`` (eq. 2.18).
    """

    kind = "relative-position"
    components = ("forward [m]", "left [m]")
    angle_components = ()
    default_sigma = (0.1, 0.1)
    gtsam_factor = "RelativePositionFactor"  # ours: Pose2.transformTo as a CustomFactor
    g2o_edge = "EDGE_SE2_XY"

    _kernel = 0

    def predict(self, x, m):
        return spatial.relative_point(x, m)

    def jacobians(self, x, m):
        return spatial.relative_point_jacobians(x, m)

    def linearize(self, x, m):
        return spatial.relative_point_linearization(x, m)

    def inverse(self, x, z):
        return spatial.compound_point(x, z)

    def inverse_jacobians(self, x, z):
        return spatial.compound_point_jacobians(x, z)


class RangeBearingSensor(Sensor):
    """Range-bearing sensor, ``z = [bearing, range]`` (rad, m), as ``gtsam.BearingRange2D``.

    The bearing is measured from the robot's forward axis, counter-clockwise positive.
    """

    kind = "range-bearing"
    components = ("bearing [rad]", "range [m]")
    angle_components = (0,)
    default_sigma = (math.radians(1.0), 0.1)
    gtsam_factor = "BearingRangeFactor2D"
    g2o_edge = "BR"  # the toolkit's g2o line (dbnslam.datasets.g2o)

    _kernel = 1

    def predict(self, x, m):
        q = spatial.relative_point(x, m)
        return np.stack([np.arctan2(q[..., 1], q[..., 0]), np.hypot(q[..., 0], q[..., 1])], -1)

    def jacobians(self, x, m):
        return self.linearize(x, m)[1:]

    def linearize(self, x, m):
        """``(predict, *jacobians)`` from one pass of the point in the robot frame."""
        q, Q_x, Q_m = spatial.relative_point_linearization(x, m)
        qx, qy = q[..., 0], q[..., 1]
        r2 = qx**2 + qy**2
        if not r2.all():  # r2 >= 0: a zero is a landmark at the robot
            raise ModelError("range-bearing Jacobian is undefined for a landmark at the robot")
        r = np.sqrt(r2)
        D = np.empty(q.shape[:-1] + (2, 2))  # d[bearing, range] / d q
        D[..., 0, 0], D[..., 0, 1] = -qy / r2, qx / r2
        D[..., 1, 0], D[..., 1, 1] = qx / r, qy / r
        z_hat = np.empty(q.shape)
        z_hat[..., 0], z_hat[..., 1] = np.arctan2(qy, qx), np.hypot(qx, qy)
        return z_hat, D @ Q_x, D @ Q_m

    @staticmethod
    def _local(z):
        z = np.asarray(z, dtype=float)
        b, r = z[..., 0], z[..., 1]
        return np.stack([r * np.cos(b), r * np.sin(b)], -1)

    def inverse(self, x, z):
        return spatial.compound_point(x, self._local(z))

    def inverse_jacobians(self, x, z):
        z = np.asarray(z, dtype=float)
        b, r = z[..., 0], z[..., 1]
        P_x, P_q = spatial.compound_point_jacobians(x, self._local(z))
        L = np.zeros(z.shape[:-1] + (2, 2))  # d q / d[bearing, range]
        L[..., 0, 0], L[..., 0, 1] = -r * np.sin(b), np.cos(b)
        L[..., 1, 0], L[..., 1, 1] = r * np.cos(b), np.sin(b)
        return P_x, P_q @ L


class RangeSensor(Sensor):
    """Range-only sensor, ``z = [||m - p||]`` (m) from the robot's position ``p``, as
    ``gtsam.RangeFactor2D`` (radio beacons: Plaza1, Plaza2).  One measurement dimension; no
    inverse, since one range only puts the landmark on a circle: landmarks are placed by the
    delayed initialization of :mod:`dbnslam.trilateration`."""

    kind = "range"
    dim = 1
    components = ("range [m]",)
    angle_components = ()
    places = False
    initialization = "trilateration"
    default_sigma = (0.1,)
    gtsam_factor = "RangeFactor2D"
    drawn_as = "circle"

    _kernel = 2

    def predict(self, x, m):
        x, m = np.asarray(x, dtype=float), np.asarray(m, dtype=float)
        d = m - x[..., :2]
        return np.hypot(d[..., 0], d[..., 1])[..., None]

    def jacobians(self, x, m):
        x, m = np.asarray(x, dtype=float), np.asarray(m, dtype=float)
        d = m - x[..., :2]
        r = np.hypot(d[..., 0], d[..., 1])
        if np.any(r == 0.0):
            raise ModelError("range Jacobian is undefined for a landmark at the robot")
        u = d / r[..., None]
        H_x = np.zeros(np.broadcast_shapes(x.shape[:-1], m.shape[:-1]) + (1, 3))
        H_x[..., 0, :2] = -u
        return H_x, u[..., None, :]

    inverse = inverse_jacobians = Sensor._no_inverse

    def place(self, poses, z, variances, position_covs=None, strict: bool = True):
        """:func:`~dbnslam.trilateration.trilaterate` of the ranges from the poses'
        positions."""
        p, r = np.asarray(poses, dtype=float)[:, :2], np.asarray(z, dtype=float)[:, 0]
        if not strict:
            return trilaterate(p, r, variances, ambiguity=None, max_sd=np.inf)
        return trilaterate(p, r, variances, position_covs)


class BearingSensor(Sensor):
    """Bearing-only sensor, ``z = [bearing]`` (rad) from the robot's forward axis,
    counter-clockwise positive, as ``gtsam.BearingFactor2D`` (a monocular camera's azimuth, a
    direction finder).  No inverse: one bearing only puts the landmark on a ray, so landmarks
    are placed when the rays of several cross at a parallax (:mod:`dbnslam.triangulation`)."""

    kind = "bearing"
    dim = 1
    components = ("bearing [rad]",)
    angle_components = (0,)
    places = False
    initialization = "triangulation"
    default_sigma = (math.radians(1.0),)
    gtsam_factor = "BearingFactor2D"
    drawn_as = "ray"

    _kernel = 3

    def predict(self, x, m):
        q = spatial.relative_point(x, m)
        return np.arctan2(q[..., 1], q[..., 0])[..., None]

    def jacobians(self, x, m):
        return self.linearize(x, m)[1:]

    def linearize(self, x, m):
        """``(predict, *jacobians)`` from one pass of the point in the robot frame."""
        q, Q_x, Q_m = spatial.relative_point_linearization(x, m)
        qx, qy = q[..., 0], q[..., 1]
        r2 = qx**2 + qy**2
        if not r2.all():
            raise ModelError("bearing Jacobian is undefined for a landmark at the robot")
        D = np.stack([-qy / r2, qx / r2], axis=-1)[..., None, :]  # d bearing / d q, (..., 1, 2)
        return np.arctan2(qy, qx)[..., None], D @ Q_x, D @ Q_m

    inverse = inverse_jacobians = Sensor._no_inverse

    def place(self, poses, z, variances, position_covs=None, strict: bool = True):
        """:func:`~dbnslam.triangulation.triangulate` of the bearings (the parallax test)."""
        b = np.asarray(z, dtype=float)[:, 0]
        return triangulate(poses, b, variances, min_parallax=MIN_PARALLAX if strict else 0.0)


_SENSORS: dict[str, Sensor] = {}


def register(sensor: Sensor) -> Sensor:
    """Make ``sensor`` (an instance of a :class:`Sensor` subclass) known to the toolkit by
    its ``kind``: datasets, the EKF, the smoothers and the figures find it through
    :func:`sensor_model`.  Raises :class:`~dbnslam.errors.ModelError` for a kind already
    taken or a sensor that does not say what the toolkit reads."""
    if not isinstance(sensor, Sensor):
        raise ModelError(f"register: a sensor must be a models.Sensor, not {type(sensor).__name__}")
    if not sensor.kind or sensor.kind in _SENSORS:
        raise ModelError(f"register: sensor kind {sensor.kind!r} is empty or already taken")
    if len(sensor.components) != sensor.dim or len(sensor.default_sigma) != sensor.dim:
        raise ModelError(
            f"register: sensor {sensor.kind!r} has dim {sensor.dim} but "
            f"{len(sensor.components)} components and {len(sensor.default_sigma)} default sigmas"
        )
    _SENSORS[sensor.kind] = sensor
    return sensor


for _built_in in (RelativePositionSensor(), RangeBearingSensor(), RangeSensor(), BearingSensor()):
    register(_built_in)


def sensor_kinds() -> tuple[str, ...]:
    """Every registered sensor kind, in the order registered (the built-ins first:
    :data:`SENSOR_KINDS`)."""
    return tuple(_SENSORS)


def sensor_model(kind: str) -> Sensor:
    """The perception model of a registered sensor kind (``"relative-position"``,
    ``"range-bearing"``, ``"range"``, or one added by :func:`register`)."""
    try:
        return _SENSORS[kind]
    except (KeyError, TypeError):
        raise ModelError(
            f"unknown sensor kind {kind!r}; choose from {list(sensor_kinds())}"
        ) from None
