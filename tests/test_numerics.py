"""The small numerics written once: wrapped differences, Mahalanobis distances, congruences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dbnslam import numerics


@pytest.mark.parametrize("d", [2, 3, 5])
def test_mahalanobis2_is_e_solve_S_e(d):
    rng = np.random.default_rng(d)
    A = rng.standard_normal((40, d, d))
    S = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(d)
    e = rng.standard_normal((40, d))
    expected = np.einsum("ni,ni->n", e, np.linalg.solve(S, e[..., None])[..., 0])
    assert np.allclose(numerics.mahalanobis2(e, S), expected, rtol=1e-10)
    assert numerics.mahalanobis2(e[0], S[0]) == pytest.approx(expected[0], rel=1e-10)


@pytest.mark.parametrize("d", [2, 3])
def test_a_singular_or_non_finite_covariance_has_no_finite_distance(d):
    S = np.zeros((2, d, d))
    S[1] = np.eye(d)
    S[1, 0, 0] = np.nan
    e = np.zeros((2, d))  # a zero error under a zero prior: undefined, not 0 (no pseudo-inverse)
    assert np.all(np.isnan(numerics.mahalanobis2(e, S)))
    assert np.all(np.isinf(numerics.mahalanobis2(e, S, singular=np.inf)))


@given(st.floats(-10.0, 10.0), st.floats(-10.0, 10.0))
def test_wrapped_difference_is_the_shortest_turn(a, b):
    d = numerics.wrapped_difference([0.0, 0.0, a], [0.0, 0.0, b])[2]
    assert -math.pi < d <= math.pi
    assert math.isclose(math.cos(d), math.cos(a - b), abs_tol=1e-9)
    assert math.isclose(math.sin(d), math.sin(a - b), abs_tol=1e-9)


def test_wrapped_difference_wraps_only_the_named_components():
    a, b = np.array([10.0, 7.0, 3.0]), np.array([0.0, 0.0, -3.0])
    assert np.allclose(numerics.wrapped_difference(a, b, angles=()), [10.0, 7.0, 6.0])
    assert np.allclose(numerics.wrapped_difference(a, b), [10.0, 7.0, 6.0 - 2 * math.pi])


def test_congruence_of_stacks():
    rng = np.random.default_rng(1)
    J, S = rng.standard_normal((4, 2, 3)), rng.standard_normal((4, 3, 3))
    assert np.allclose(numerics.congruence(J, S), [j @ s @ j.T for j, s in zip(J, S, strict=True)])


def _dataset_with_R(R):
    """A one-sighting dataset whose measurement covariance is ``R``."""
    from dataclasses import replace

    from dbnslam import datasets

    base = datasets.load("dissertation")
    cov = base.measurement_cov.copy()
    cov[0] = R
    return replace(base, measurement_cov=cov)


@pytest.mark.parametrize(
    ("R", "why"),
    [
        (np.array([[1e-12, 1e-20], [0.0, 1e-12]]), "is not symmetric"),  # 1e-8 relative
        (np.array([[1e-12, 9e-10], [9e-10, 1e-12]]), "is not positive semi-definite"),
        (np.array([[1e-12, 9e-10], [0.0, 1e-12]]), "is not symmetric"),
        (np.array([[4.0, 0.0], [0.0, -1e-6]]), "is not positive semi-definite"),
        (np.array([[np.nan, 0.0], [0.0, 1.0]]), "is not finite"),
    ],
)
def test_one_covariance_check_everywhere(R, why):
    # the same relative rule in the argument checks, the datasets, the estimates and numerics:
    # 1e-12 variances are held to the standard of 1e+4 ones
    from dbnslam import checks, ekf, models
    from dbnslam.errors import DbnslamError

    assert numerics.covariance_problem(R) == why
    assert numerics.first_bad_covariance(np.stack([np.eye(2), R]))[0] == 1
    with pytest.raises(DbnslamError, match=why):
        checks.covariance(R, 2, "R", "here")
    with pytest.raises(DbnslamError, match=why):
        _dataset_with_R(R)
    state = ekf.EKFState(np.zeros(3), np.eye(3) * 0.01)
    sensor = models.sensor_model("relative-position")
    ekf.initialize(state, sensor, np.array([1.0, 0.0]), np.eye(2) * 0.01, 0)
    with pytest.raises(DbnslamError, match=why):
        ekf.update(state, sensor, np.array([[1.0, 0.0]]), R[None], [0])


def test_the_covariance_check_is_relative_not_absolute():
    tiny = 1e-12 * np.array([[2.0, 1.0], [1.0, 2.0]])
    assert numerics.covariance_problem(tiny) is None
    assert numerics.covariance_problem(1e16 * tiny) is None  # scale-free
    asymmetric = tiny.copy()
    asymmetric[0, 1] *= 1 + 1e-6
    assert numerics.covariance_problem(asymmetric) == "is not symmetric"
    assert numerics.covariance_problem(1e16 * asymmetric) == "is not symmetric"
    assert numerics.first_bad_covariance(np.stack([tiny, 1e16 * tiny])) is None


def test_pinv_symmetric_is_numpys_hermitian_pinv_bit_for_bit():
    # the unscented filter's pseudo-inverse, against numpy's own on full-rank, rank-deficient
    # and anchored (zero rows, as a prior with covariance zero gives) matrices of all scales
    rng = np.random.default_rng(11)
    for trial in range(600):
        n = int(rng.integers(1, 22))
        B = rng.standard_normal((n, int(rng.integers(0, n + 1)))) * 10.0 ** rng.uniform(-8, 3)
        A = B @ B.T
        if trial % 3 == 0:
            A[: min(3, n)], A[:, : min(3, n)] = 0.0, 0.0
        assert np.array_equal(numerics.pinv_symmetric(A), np.linalg.pinv(A, hermitian=True))
    assert np.array_equal(numerics.pinv_symmetric(np.zeros((3, 3))), np.zeros((3, 3)))


def test_the_unchecked_unscented_transform_still_refuses_what_it_cannot_take():
    from dbnslam import spatial
    from dbnslam.errors import SpatialError
    from dbnslam.propagation import propagate_unscented, unscented_transform

    rel, mean = spatial.COMPOUND, np.array([1.0, 2.0, 0.3, 0.5, 0.1, 0.2])
    cov = np.diag([0.1, 0.2, 0.01, 0.05, 0.05, 0.02])
    a, b = unscented_transform(rel, mean, cov), propagate_unscented(rel, mean, cov)
    assert np.array_equal(a.mean, b.mean) and np.array_equal(a.cov, b.cov)
    with pytest.raises(SpatialError, match="not finite"):
        unscented_transform(rel, np.full(6, np.nan), cov)
    with pytest.raises(SpatialError, match="not finite"):
        unscented_transform(rel, mean, np.full((6, 6), np.inf))
    negative = cov.copy()
    negative[2, 2] = -0.01  # a negative variance
    with pytest.raises(SpatialError, match="not positive semi-definite"):
        unscented_transform(rel, mean, negative)
