"""Spatial relationships: group axioms, Jacobians, GTSAM cross-checks, propagation."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest
from helpers import central_difference, point, pose, pose_close
from hypothesis import given, settings
from hypothesis import strategies as st

from dbnslam import propagation, spatial
from dbnslam.errors import SpatialError

IDENTITY = np.zeros(3)


# ------------------------------------------------------------------------------ axioms


@given(pose)
def test_inverse_compounded_with_itself_is_identity(x):
    assert pose_close(spatial.compound(spatial.inverse(x), x), IDENTITY)
    assert pose_close(spatial.compound(x, spatial.inverse(x)), IDENTITY)


@given(pose)
def test_identity_is_neutral(x):
    assert pose_close(spatial.compound(x, IDENTITY), x)
    assert pose_close(spatial.compound(IDENTITY, x), x)


@given(pose, pose, pose)
def test_compounding_is_associative(a, b, c):
    left = spatial.compound(spatial.compound(a, b), c)
    right = spatial.compound(a, spatial.compound(b, c))
    assert pose_close(left, right, atol=1e-8)


@given(pose, pose)
def test_tail_to_tail_is_inverse_then_compound(a, b):
    assert pose_close(spatial.tail_to_tail(a, b), spatial.compound(spatial.inverse(a), b))
    # and compounding it back onto a recovers b
    assert pose_close(spatial.compound(a, spatial.tail_to_tail(a, b)), b, atol=1e-8)


@given(pose, point)
def test_point_relationships_are_inverse_of_each_other(x, m):
    assert np.allclose(spatial.compound_point(x, spatial.relative_point(x, m)), m, atol=1e-9)
    # the point version is the pose version restricted to the position
    as_pose = np.array([m[0], m[1], 0.0])
    assert np.allclose(spatial.relative_point(x, m), spatial.tail_to_tail(x, as_pose)[:2])


@given(pose)
def test_headings_are_wrapped_to_half_open_interval(x):
    for out in (spatial.compound(x, x), spatial.inverse(x), spatial.tail_to_tail(x, -x)):
        assert -math.pi < out[2] <= math.pi


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_lands_in_the_half_open_interval(theta):
    out = float(spatial.wrap_angle(theta))
    assert out == float(spatial.wrap_angle(np.array([theta]))[0])  # scalar and array paths
    assert -math.pi < out <= math.pi
    assert math.isclose(math.cos(out), math.cos(theta), abs_tol=1e-9)
    assert math.isclose(math.sin(out), math.sin(theta), abs_tol=1e-9)


def test_wrap_angle_rounding_case_found_by_hypothesis():
    # the quotient rounds to exactly -1 here; the angle is in range and must stay as it is
    assert float(spatial.wrap_angle(-3.1415926535897927)) == -3.1415926535897927


def test_wrap_angle_endpoints():
    assert spatial.wrap_angle(math.pi) == pytest.approx(math.pi)
    assert spatial.wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert spatial.wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert spatial.wrap_angle(2 * math.pi + 0.5) == pytest.approx(0.5)


def test_operations_broadcast_over_stacks():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    stacked = spatial.compound(a, b)
    for i in range(5):
        assert np.allclose(stacked[i], spatial.compound(a[i], b[i]))
    J1, J2 = spatial.compound_jacobians(a, b)
    assert J1.shape == J2.shape == (5, 3, 3)
    assert np.allclose(J1[3], spatial.compound_jacobians(a[3], b[3])[0])


def test_bad_shape_is_a_clear_error():
    with pytest.raises(SpatialError, match=r"pose a must have shape \(\.\.\., 3\)"):
        spatial.compound([1.0, 2.0], [0.0, 0.0, 0.0])


# ---------------------------------------------------------------------------- GTSAM


def _p(x):
    return gtsam.Pose2(*map(float, x))


def _v(p: gtsam.Pose2) -> np.ndarray:
    return np.array([p.x(), p.y(), p.theta()])


@settings(max_examples=200)
@given(pose, pose, point)
def test_values_agree_with_gtsam_pose2(a, b, m):
    assert pose_close(spatial.compound(a, b), _v(_p(a).compose(_p(b))), atol=1e-9)
    assert pose_close(spatial.tail_to_tail(a, b), _v(_p(a).between(_p(b))), atol=1e-8)
    assert pose_close(spatial.inverse(a), _v(_p(a).inverse()), atol=1e-9)
    assert np.allclose(spatial.compound_point(a, m), _p(a).transformFrom(m), atol=1e-9)
    assert np.allclose(spatial.relative_point(a, m), _p(a).transformTo(m), atol=1e-9)


def test_global_from_tangent_at_quarter_turn_by_hand():
    # R(pi/2) = [[0, -1], [1, 0]]: a forward body perturbation moves the robot along +y.
    J = spatial.global_from_tangent_jacobian(math.pi / 2)
    assert np.allclose(J, [[0, -1, 0], [1, 0, 0], [0, 0, 1]])


@given(pose)
def test_global_from_tangent_matches_gtsam_retract(x):
    # d/dxi of x.retract(xi) at xi = 0, by central differences through GTSAM
    def global_pose(xi):
        return _v(_p(x).retract(xi))

    numeric = central_difference(global_pose, np.zeros(3), angles_out=(2,))
    assert np.allclose(numeric, spatial.global_from_tangent_jacobian(x[2]), atol=1e-6)


# --------------------------------------------------------------------------- Jacobians


@settings(max_examples=100)
@given(pose, pose)
def test_pose_jacobians_against_central_differences(a, b):
    for rel in (spatial.COMPOUND, spatial.TAIL_TO_TAIL, spatial.INVERSE):
        x = np.concatenate([a, b])[: rel.input_dim]
        numeric = central_difference(rel, x, angles_out=rel.output_angles)
        assert np.allclose(rel.jacobian(x), numeric, atol=1e-5), rel.name


@settings(max_examples=100)
@given(pose, point)
def test_point_jacobians_against_central_differences(x, m):
    for rel in (spatial.COMPOUND_POINT, spatial.RELATIVE_POINT):
        stacked = np.concatenate([x, m])
        numeric = central_difference(rel, stacked)
        assert np.allclose(rel.jacobian(stacked), numeric, atol=1e-5), rel.name


@given(pose, pose)
def test_named_jacobians_differentiate_what_they_say(a, b):
    J_a, J_b = spatial.compound_jacobians(a, b)  # grad1(+) and grad2(+)
    assert np.allclose(
        J_a, central_difference(lambda v: spatial.compound(v, b), a, (2,)), atol=1e-5
    )
    assert np.allclose(
        J_b, central_difference(lambda v: spatial.compound(a, v), b, (2,)), atol=1e-5
    )
    # the chained tail-to-tail Jacobians of eq. 2.10, against central differences of
    # tail_to_tail itself (not the chain rule the implementation uses)
    T_a, T_b = spatial.tail_to_tail_jacobians(a, b)
    assert np.allclose(
        T_a, central_difference(lambda v: spatial.tail_to_tail(v, b), a, (2,)), atol=1e-5
    )
    assert np.allclose(
        T_b, central_difference(lambda v: spatial.tail_to_tail(a, v), b, (2,)), atol=1e-5
    )


# ------------------------------------------------------------------------- propagation


def _joint(cov_a, cov_b, cross=None):
    na, nb = len(cov_a), len(cov_b)
    S = np.zeros((na + nb, na + nb))
    S[:na, :na], S[na:, na:] = cov_a, cov_b
    if cross is not None:
        S[:na, na:], S[na:, :na] = cross, cross.T
    return S


def test_first_order_is_eq_2_10_with_its_cross_covariances():
    a, b = np.array([1.0, 2.0, 0.4]), np.array([3.0, -1.0, -0.2])
    Saa = np.diag([0.04, 0.09, 0.01])
    Sbb = np.diag([0.01, 0.02, 0.005])
    Sab = np.array([[0.01, 0.0, 0.0], [0.0, 0.005, 0.0], [0.0, 0.0, 0.001]])
    out = propagation.propagate_first_order(
        "tail_to_tail", np.concatenate([a, b]), _joint(Saa, Sbb, Sab)
    )
    # (2.10) written out: grad(+) [[grad(-) Saa grad(-)^T, grad(-) Sab], [., Sbb]] grad(+)^T
    Ji = spatial.inverse_jacobian(a)
    J1, J2 = spatial.compound_jacobians(spatial.inverse(a), b)
    inner = np.block([[Ji @ Saa @ Ji.T, Ji @ Sab], [Sab.T @ Ji.T, Sbb]])
    G = np.hstack([J1, J2])
    assert np.allclose(out.cov, G @ inner @ G.T)
    assert np.allclose(out.cross[:, :3], J1 @ Ji @ Saa + J2 @ Sab.T)
    assert np.allclose(out.cross[:, 3:], J1 @ Ji @ Sab + J2 @ Sbb)


@pytest.mark.parametrize("name", sorted(spatial.RELATIONSHIPS))
def test_three_methods_agree_when_nearly_linear(name):
    rel = spatial.RELATIONSHIPS[name]
    rng = np.random.default_rng(7)
    mean = rng.normal(size=rel.input_dim)
    cov = np.diag(np.full(rel.input_dim, 1e-6))
    fo = propagation.propagate(rel, mean, cov, "first-order")
    ut = propagation.propagate(rel, mean, cov, "unscented")
    mc = propagation.propagate(rel, mean, cov, "monte-carlo", samples=200_000, rng=3)
    for other, tol in ((ut, 1e-3), (mc, 2e-2)):
        assert np.allclose(other.mean, fo.mean, atol=1e-5)
        assert np.linalg.norm(other.cov - fo.cov) <= tol * np.linalg.norm(fo.cov)
        assert np.linalg.norm(other.cross - fo.cross) <= tol * np.linalg.norm(fo.cross) + 1e-9


def test_unscented_beats_first_order_under_large_heading_variance():
    # A landmark 5 m ahead of a robot whose heading std is 0.8 rad: the world position bends
    # round an arc, so the true mean is pulled towards the robot (E cos = exp(-s^2 / 2)).
    x, m = np.array([0.0, 0.0, 0.3]), np.array([5.0, 0.0])
    cov = _joint(np.diag([0.01, 0.01, 0.8**2]), np.diag([0.01, 0.01]))
    mean = np.concatenate([x, m])
    fo = propagation.propagate_first_order("compound_point", mean, cov)
    ut = propagation.propagate_unscented("compound_point", mean, cov)
    mc = propagation.propagate_monte_carlo("compound_point", mean, cov, samples=400_000, rng=11)
    # the Monte Carlo reference is itself right: E[x] = 5 cos(0.3) exp(-0.32) by hand
    assert mc.mean[0] == pytest.approx(5 * math.cos(0.3) * math.exp(-0.32), abs=0.02)
    err = {
        k: (np.linalg.norm(p.mean - mc.mean), np.linalg.norm(p.cov - mc.cov))
        for k, p in (("first-order", fo), ("unscented", ut))
    }
    assert err["unscented"][0] < 0.5 * err["first-order"][0]
    assert err["unscented"][1] < 0.5 * err["first-order"][1]


def test_unscented_handles_singular_covariance_and_wraps_angles():
    # zero covariance: every sigma point is the mean; heading near pi must not average to 0
    a, b = np.array([0.0, 0.0, math.pi - 0.01]), np.array([1.0, 0.0, 0.02])
    out = propagation.propagate_unscented("compound", np.concatenate([a, b]), np.zeros((6, 6)))
    assert pose_close(out.mean, spatial.compound(a, b))
    assert np.allclose(out.cov, 0.0)
    cov = _joint(np.diag([0.0, 0.0, 0.05**2]), np.zeros((3, 3)))
    out = propagation.propagate_unscented("compound", np.concatenate([a, b]), cov)
    assert abs(out.mean[2]) > 3.0 and out.cov[2, 2] == pytest.approx(0.05**2, rel=1e-6)


def test_propagation_rejects_bad_input():
    with pytest.raises(SpatialError, match=r"mean must be \(6,\)"):
        propagation.propagate_first_order("compound", np.zeros(5), np.eye(5))
    with pytest.raises(SpatialError, match="unknown relationship"):
        propagation.propagate("nope", np.zeros(6), np.eye(6))
    with pytest.raises(SpatialError, match="unknown propagation method"):
        propagation.propagate("compound", np.zeros(6), np.eye(6), method="magic")
    with pytest.raises(SpatialError, match="not finite"):
        propagation.propagate_unscented("compound", np.full(6, np.nan), np.eye(6))
