"""GTSAM factors for the DBN's densities of :mod:`dbnslam.models`, with the same noise.

* prior ``p(x0)``: ``PriorFactorPose2`` with ``Sigma0`` rotated into the tangent space
  (:func:`dbnslam.models.prior_cov_to_tangent`);
* motion ``p(x_k | x_{k-1}, u_k)``: ``BetweenFactorPose2`` with ``Q`` rotated into the tangent
  space of the relative pose (:func:`dbnslam.models.odometry_cov_to_tangent`);
* perception, relative position (eq. 2.17): a ``CustomFactor`` whose error is exactly
  ``x.transformTo(m) - z`` with the measurement's own covariance (the Python wrapper has no
  native factor for it); range-bearing: ``BearingRangeFactor2D`` (``z = [bearing, range]``).

Keys are ``X(k)`` for the pose of step ``k`` and ``L(j)`` for landmark id ``j``.
"""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from .. import checks, models
from ..errors import GraphError, ModelError

__all__ = [
    "L",
    "X",
    "between_factor",
    "is_pose",
    "key_dim",
    "noise_model",
    "prior_factor",
    "register_factor",
    "relative_position_factor",
    "sighting_factor",
]


def is_pose(key: int) -> bool:
    """Whether a GTSAM key is a pose ``X(k)`` (else a landmark ``L(j)``)."""
    return gtsam.Symbol(key).chr() == ord("x")


def key_dim(key: int) -> int:
    """Tangent dimension of a variable: 3 for a pose ``X(k)``, 2 for a landmark ``L(j)``."""
    return 3 if is_pose(key) else 2


def noise_model(cov, where: str, validated: bool = False) -> gtsam.noiseModel.Base:
    """A Gaussian noise model of covariance ``cov``; singular diagonal ones become constraints.

    A ``cov`` that is not a symmetric positive semi-definite square matrix raises
    :class:`~dbnslam.errors.InvalidArgument` (a negative variance is not turned into a hard
    constraint).  ``validated``: ``cov`` comes from a :class:`~dbnslam.Dataset`, which checked
    every covariance once when it was made (the graph builders skip the check per factor,
    which cost 1.6 s on Victoria Park)."""
    cov = np.asarray(cov, dtype=float)
    key = (cov.shape, cov.tobytes())
    if (model := _MODELS.get(key)) is not None:  # this very matrix made a model before
        return model
    if not validated:
        d = cov.shape[0] if cov.ndim else 1
        cov = checks.covariance(cov, d, "cov", f"noise_model({where})")
    w = np.linalg.eigvalsh(cov)
    if w[0] > 1e-12 * max(w[-1], 1e-300):
        model = gtsam.noiseModel.Gaussian.Covariance(cov)
    elif np.count_nonzero(cov - np.diag(np.diag(cov))) == 0:
        sigmas = np.sqrt(np.clip(np.diag(cov), 0, None))
        # GTSAM's default penalty weight for the constrained rows (as in C++ MixedSigmas(sigmas))
        model = gtsam.noiseModel.Constrained.MixedSigmas(np.full(len(sigmas), 1000.0), sigmas)
    else:
        raise GraphError(f"{where}: covariance is singular and not diagonal; GTSAM cannot model it")
    if len(_MODELS) >= _MOST_MODELS:
        _MODELS.clear()
    _MODELS[key] = model
    return model


#: Noise models by the exact bytes of their covariance: a simulated world's sightings share one
#: ``R``, and GTSAM's noise models are immutable, so factors may share one model (its
#: eigendecomposition was an eighth of iSAM2's time on esde).  At most :data:`_MOST_MODELS`.
_MODELS: dict = {}
_MOST_MODELS = 4096


def prior_factor(data_prior_mean, data_prior_cov) -> gtsam.PriorFactorPose2:
    """``p(x0)`` on ``X(0)``, covariance converted to the tangent space (DESIGN.md)."""
    cov = models.prior_cov_to_tangent(data_prior_mean, data_prior_cov)
    return gtsam.PriorFactorPose2(
        X(0), gtsam.Pose2(*data_prior_mean), noise_model(cov, "X(0) prior")
    )


def between_factor(k: int, u, Q, validated: bool = False) -> gtsam.BetweenFactorPose2:
    """Odometry ``u_k`` from ``X(k-1)`` to ``X(k)``, ``Q`` converted to the tangent space
    (``validated``: see :func:`noise_model`)."""
    convert = (
        models.odometry_cov_to_tangent_unchecked if validated else models.odometry_cov_to_tangent
    )
    cov = convert(u, Q)
    noise = noise_model(cov, f"odometry X({k})", validated)
    return gtsam.BetweenFactorPose2(X(k - 1), X(k), gtsam.Pose2(*u), noise)


def _relative_position_error(kx: int, km: int, zx: float, zy: float):
    """Error ``x.transformTo(m) - z`` and its Jacobians w.r.t. the tangent spaces of x and m.

    The keys are captured rather than read from the factor, and the pose is read once as a
    matrix: each callback is a round trip through pybind11, and these run ~10^5 times per
    smoothing run."""

    def error(factor: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        T = values.atPose2(kx).matrix()  # [[c, -s, x], [s, c, y], [0, 0, 1]]
        m = values.atPoint2(km)
        c, s = T[0, 0], T[1, 0]
        dx, dy = m[0] - T[0, 2], m[1] - T[1, 2]
        qx, qy = c * dx + s * dy, -s * dx + c * dy
        if H is not None:
            # x * Exp([vx, vy, w]): dq/dv = -I, dq/dw = (qy, -qx); dq/dm = R(theta)^T
            H[0] = np.array(((-1.0, 0.0, qy), (0.0, -1.0, -qx)))
            H[1] = np.array(((c, s), (-s, c)))
        return np.array((qx - zx, qy - zy))

    return error


def relative_position_factor(
    k: int, landmark: int, z, R, validated: bool = False
) -> gtsam.CustomFactor:
    """The dissertation's perception factor: ``X(k).transformTo(L(j)) - z``, noise ``R``."""
    return gtsam.CustomFactor(
        noise_model(R, f"sighting of L({landmark}) from X({k})", validated),
        [X(k), L(landmark)],
        _relative_position_error(X(k), L(landmark), float(z[0]), float(z[1])),
    )


def sighting_factor(
    sensor: str, k: int, landmark: int, z, R, validated: bool = False
) -> gtsam.NonlinearFactor:
    """The perception factor of ``sensor`` for one sighting of ``landmark`` from pose ``k``
    (``validated``: see :func:`noise_model`)."""
    try:
        model = models.sensor_model(sensor)
    except ModelError:
        raise GraphError(f"unknown sensor {sensor!r}") from None
    build = _SIGHTING_FACTORS.get(model.gtsam_factor)
    if build is None:
        raise GraphError(
            f"sensor {sensor!r}: its GTSAM factor {model.gtsam_factor!r} has no builder (one "
            f"of {sorted(_SIGHTING_FACTORS)}; add one with graph.register_factor)"
        )
    return build(k, landmark, z, R, validated)


def _bearing_range_factor(k: int, landmark: int, z, R, validated: bool):
    noise = noise_model(R, f"sighting of L({landmark}) from X({k})", validated)
    return gtsam.BearingRangeFactor2D(
        X(k), L(landmark), gtsam.Rot2(float(z[0])), float(z[1]), noise
    )


def _range_factor(k: int, landmark: int, z, R, validated: bool):
    noise = noise_model(R, f"range of L({landmark}) from X({k})", validated)
    return gtsam.RangeFactor2D(X(k), L(landmark), float(z[0]), noise)


def _bearing_factor(k: int, landmark: int, z, R, validated: bool):
    noise = noise_model(R, f"bearing of L({landmark}) from X({k})", validated)
    return gtsam.BearingFactor2D(X(k), L(landmark), gtsam.Rot2(float(z[0])), noise)


#: Each sensor's GTSAM factor (``Sensor.gtsam_factor``), built from one sighting.
_SIGHTING_FACTORS = {
    "RelativePositionFactor": relative_position_factor,
    "BearingRangeFactor2D": _bearing_range_factor,
    "RangeFactor2D": _range_factor,
    "BearingFactor2D": _bearing_factor,
}


def register_factor(name: str, build) -> None:
    """Make ``build(k, landmark, z, R, validated) -> gtsam.NonlinearFactor`` the GTSAM factor
    of every sensor whose ``gtsam_factor`` is ``name`` (with :func:`dbnslam.models.register`,
    the whole of a new sensor outside the package; :func:`noise_model` turns ``R`` into
    GTSAM's noise model).  Raises :class:`~dbnslam.errors.GraphError` for a name already
    taken or a builder that is not callable."""
    if not isinstance(name, str) or not name or name in _SIGHTING_FACTORS:
        raise GraphError(f"register_factor: factor name {name!r} is empty or already taken")
    if not callable(build):
        raise GraphError(f"register_factor: the builder of {name!r} must be callable")
    _SIGHTING_FACTORS[name] = build
