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
