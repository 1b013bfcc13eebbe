"""The DBN's densities: Jacobians, inverses, sampling statistics, GTSAM noise conversions."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest
from helpers import central_difference, point, pose
from hypothesis import assume, given, settings
from scipy import stats

from dbnslam import models, spatial
from dbnslam.errors import ModelError

SENSORS = [models.sensor_model(k) for k in models.SENSOR_KINDS]
PLACING = [models.sensor_model(k) for k in models.PLACING_SENSORS]  # with an inverse (2.18)


@pytest.mark.parametrize("sensor", SENSORS, ids=lambda s: s.kind)
@settings(max_examples=100)
@given(x=pose, m=point)
def test_sensor_jacobians_against_central_differences(sensor, x, m):
    assume(np.hypot(*spatial.relative_point(x, m)) > 0.1)  # range-bearing is singular at 0
    H_x, H_m = sensor.jacobians(x, m)
    ang = sensor.angle_components
    assert np.allclose(H_x, central_difference(lambda v: sensor.predict(v, m), x, ang), atol=1e-5)
    assert np.allclose(H_m, central_difference(lambda v: sensor.predict(x, v), m, ang), atol=1e-5)


@pytest.mark.parametrize("sensor", PLACING, ids=lambda s: s.kind)
@settings(max_examples=100)
@given(x=pose, m=point)
def test_sensor_inverse_and_its_jacobians(sensor, x, m):
    assume(np.hypot(*spatial.relative_point(x, m)) > 0.1)
    z = sensor.predict(x, m)
    assert np.allclose(sensor.inverse(x, z), m, atol=1e-8)
    G_x, G_z = sensor.inverse_jacobians(x, z)
    assert np.allclose(G_x, central_difference(lambda v: sensor.inverse(v, z), x), atol=1e-5)
    assert np.allclose(G_z, central_difference(lambda v: sensor.inverse(x, v), z), atol=1e-5)


@given(x=pose, m=point)
def test_range_bearing_matches_gtsam_and_its_component_order(x, m):
    assume(np.hypot(*spatial.relative_point(x, m)) > 0.1)
    p = gtsam.Pose2(*map(float, x))
    bearing, rng = models.RangeBearingSensor().predict(x, m)
    assert bearing == pytest.approx(p.bearing(m).theta(), abs=1e-9)
    assert rng == pytest.approx(p.range(m), abs=1e-9)


def test_relative_position_is_gtsam_transform_to():
    x, m = np.array([1.0, -2.0, 2.5]), np.array([4.0, 3.0])
    z = models.RelativePositionSensor().predict(x, m)
    assert np.allclose(z, gtsam.Pose2(*x).transformTo(m))


def test_innovation_is_measured_minus_predicted_and_wraps_bearing():
    rb = models.RangeBearingSensor()
    r = rb.residual([math.pi - 0.01, 5.0], [-math.pi + 0.01, 4.0])
    assert r == pytest.approx([-0.02, 1.0])
    rp = models.RelativePositionSensor()
    assert rp.residual([2.0, 1.0], [1.5, 1.5]) == pytest.approx([0.5, -0.5])


def test_unknown_sensor_kind():
    with pytest.raises(ModelError, match="unknown sensor kind 'sonar'"):
        models.sensor_model("sonar")


# ----------------------------------------------------------------------------- sampling


def test_sample_gaussian_zero_covariance_gives_zeros():
    rng = np.random.default_rng(0)
    assert np.all(models.sample_gaussian(np.zeros((3, 3)), rng, size=5) == 0.0)


def test_sampled_motion_has_the_first_order_moments_for_small_noise():
    # x_k = x (+) (u + v): to first order x_k ~ N(x (+) u, G Q G^T) with G = grad2(+)
    rng = np.random.default_rng(1)
    x, u = np.array([1.0, 2.0, 0.7]), np.array([0.5, 0.1, 0.05])
    Q = np.diag([1e-4, 4e-5, 1e-5])
    draws = np.array([models.sample_motion(x, u, Q, rng) for _ in range(20_000)])
    _, G = models.motion_jacobians(x, u)
    assert np.allclose(draws.mean(0), models.motion_mean(x, u), atol=5e-4)
    assert np.allclose(np.cov(draws.T), G @ Q @ G.T, atol=5e-6)


@pytest.mark.parametrize("sensor", SENSORS, ids=lambda s: s.kind)
def test_sampled_measurements_have_nis_chi_square_2(sensor):
    rng = np.random.default_rng(2)
    x, m = np.array([0.0, 0.0, 0.3]), np.array([4.0, 1.0])
    R = np.array([[0.01, 0.004], [0.004, 0.02]])
    n = 4000
    z = sensor.sample(x, np.tile(m, (n, 1)), R, rng)
    r = sensor.residual(z, sensor.predict(x, m))
    nis = np.einsum("ni,ij,nj->n", r, np.linalg.inv(R), r)
    lo, hi = stats.chi2.ppf([0.005, 0.995], 2 * n) / n  # two-sided 99 % band of the mean NIS
    assert lo < nis.mean() < hi


# -------------------------------------------------------------------- GTSAM conversions


def _pose(v) -> gtsam.Pose2:
    return gtsam.Pose2(*map(float, v))


@given(u=pose)
def test_odometry_tangent_jacobian_matches_gtsam_between_error(u):
    # GTSAM's BetweenFactorPose2 error for x_k = x (+) (u + v) is Log(u^-1 (u + v)); its
    # derivative in v at 0 (central differences through GTSAM) is the J of the conversion.
    def tangent_error(v):
        return gtsam.Pose2.Logmap(_pose(u).between(_pose(u + v)))

    numeric = central_difference(tangent_error, np.zeros(3))
    Q = np.diag([0.3, 0.2, 0.1])
    assert np.allclose(numeric @ Q @ numeric.T, models.odometry_cov_to_tangent(u, Q), atol=1e-6)


@given(x0=pose)
def test_prior_tangent_jacobian_matches_gtsam_prior_error(x0):
    # PriorFactorPose2 error Log(mu0^-1 x0) for a global perturbation x0 = mu0 + d
    def tangent_error(d):
        return gtsam.Pose2.Logmap(_pose(x0).between(_pose(x0 + d)))

    numeric = central_difference(tangent_error, np.zeros(3))
    S = np.array([[0.2, 0.05, 0.01], [0.05, 0.1, 0.0], [0.01, 0.0, 0.05]])
    assert np.allclose(numeric @ S @ numeric.T, models.prior_cov_to_tangent(x0, S), atol=1e-6)


def test_odometry_conversion_by_monte_carlo_through_gtsam():
    rng = np.random.default_rng(3)
    u = np.array([0.8, 0.1, 2.0])  # a large turn, so R(dtheta) matters
    Q = np.diag([1e-4, 4e-4, 1e-4])
    xi = np.array(
        [
            gtsam.Pose2.Logmap(_pose(u).between(_pose(u + v)))
            for v in models.sample_gaussian(Q, rng, size=20_000)
        ]
    )
    expected = models.odometry_cov_to_tangent(u, Q)
    assert np.allclose(np.cov(xi.T), expected, atol=2e-5)
    assert not np.allclose(expected, Q, atol=2e-5)  # the conversion is not the identity here


def test_a_sensor_is_registered_once_and_found_by_its_kind():
    # the registry the EKF, the smoothers, the datasets and the figures read: a new kind is
    # found, a taken kind or an inconsistent sensor refused, and the built-ins say what the
    # toolkit reads of them (their dimension matches their components and default noise)
    from dbnslam import models
    from dbnslam.errors import ModelError

    for kind in models.SENSOR_KINDS:
        s = models.sensor_model(kind)
        assert s.kind == kind and len(s.components) == s.dim == len(s.default_sigma)
        assert s.places == (kind in models.PLACING_SENSORS) and s.gtsam_factor
    with pytest.raises(ModelError, match="already taken"):
        models.register(models.RangeSensor())

    class Halfway(models.RangeSensor):
        kind = "halfway-range"
        default_sigma = (0.1, 0.2)  # two sigmas for a one-dimensional measurement

    with pytest.raises(ModelError, match="dim 1 but 1 components and 2 default sigmas"):
        models.register(Halfway())
    assert "halfway-range" not in models.sensor_kinds()
    with pytest.raises(ModelError, match="unknown sensor kind 'sonar'"):
        models.sensor_model("sonar")


def test_a_registered_sensor_without_a_factor_builder_is_named(monkeypatch):
    # a new sensor is found by the graph side through its gtsam_factor; one without a builder
    # is refused naming the factor and the builders there are, not with a KeyError
    from dbnslam import models
    from dbnslam.errors import GraphError
    from dbnslam.graph.factors import sighting_factor

    class Sonar(models.RangeSensor):
        kind = "sonar"
        gtsam_factor = "SonarFactor"

    monkeypatch.setitem(models._SENSORS, "sonar", Sonar())  # registered for this test only
    assert models.sensor_model("sonar").kind == "sonar"
    with pytest.raises(GraphError, match=r"'SonarFactor' has no builder .*'RangeFactor2D'"):
        sighting_factor("sonar", 0, 1, [1.0], [[0.1]])
