"""Metrics against closed forms and independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from dbnslam import spatial
from dbnslam.compare import metrics
from dbnslam.errors import InvalidArgument


def test_nees_of_a_diagonal_case_by_hand():
    e = metrics.nees([1.0, 2.0, 0.1], [0.0, 0.0, 0.0], np.diag([1.0, 4.0, 0.01]))
    assert e == pytest.approx(1.0 + 1.0 + 1.0)
    # heading difference across +-pi is wrapped: 3.1 - (-3.1) is -0.083, not 6.2
    e = metrics.nees([0, 0, 3.1], [0, 0, -3.1], np.diag([1, 1, 1.0]))
    assert e == pytest.approx((2 * math.pi - 6.2) ** 2)


def test_nees_is_chi_square_for_correct_covariances():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(3, 3))
    P = A @ A.T + np.eye(3)
    samples = rng.multivariate_normal(np.zeros(3), P, size=20_000)
    values = metrics.nees(samples, np.zeros(3), P, angles=())
    assert stats.kstest(values, stats.chi2(3).cdf).pvalue > 0.01


def test_chi2_band_for_runs():
    lo, hi = metrics.chi2_band(3, runs=50, confidence=0.95)
    assert (lo, hi) == pytest.approx(
        (stats.chi2.ppf(0.025, 150) / 50, stats.chi2.ppf(0.975, 150) / 50)
    )
    assert lo < 3 < hi


def test_kl_closed_form_one_dimension():
    # KL(N(0, 1) || N(1, 4)) = ln(2) + (1 + 1) / 8 - 1/2
    kl = metrics.gaussian_kl([0.0], [[1.0]], [1.0], [[4.0]])
    assert kl == pytest.approx(math.log(2) + 2 / 8 - 0.5)
    assert metrics.gaussian_kl([1, 2], np.eye(2), [1, 2], np.eye(2)) == pytest.approx(0.0)


def test_kl_against_monte_carlo():
    rng = np.random.default_rng(1)
    m0, m1 = np.array([0.0, 1.0]), np.array([0.5, 0.0])
    S0 = np.array([[1.0, 0.3], [0.3, 0.5]])
    S1 = np.array([[2.0, -0.2], [-0.2, 1.0]])
    x = rng.multivariate_normal(m0, S0, size=200_000)
    log_ratio = stats.multivariate_normal(m0, S0).logpdf(x) - stats.multivariate_normal(
        m1, S1
    ).logpdf(x)
    assert metrics.gaussian_kl(m0, S0, m1, S1) == pytest.approx(log_ratio.mean(), abs=5e-3)


def test_bhattacharyya_and_hellinger_closed_forms():
    # equal covariances: D_B = d^2 / (8 sigma^2)
    d = metrics.bhattacharyya([0.0], [[2.0]], [2.0], [[2.0]])
    assert d == pytest.approx(4 / 16)
    assert metrics.hellinger([0.0], [[2.0]], [2.0], [[2.0]]) == pytest.approx(
        math.sqrt(1 - math.exp(-0.25))
    )
    # same means, variances 1 and 4: D_B = 1/2 ln((1 + 4) / 2 / sqrt(4))
    assert metrics.bhattacharyya([0.0], [[1.0]], [0.0], [[4.0]]) == pytest.approx(
        0.5 * math.log(2.5 / 2)
    )


def test_covariance_ratio_eigenvalues():
    ref = np.diag([1.0, 4.0])
    test = np.diag([0.5, 8.0])
    assert metrics.covariance_ratio_eigenvalues(ref, test) == pytest.approx([0.5, 2.0])
    R = spatial.rotation(0.7)  # invariant under a common change of coordinates
    assert metrics.covariance_ratio_eigenvalues(R @ ref @ R.T, R @ test @ R.T) == pytest.approx(
        [0.5, 2.0]
    )


def test_ate_with_alignment_removes_a_rigid_motion():
    rng = np.random.default_rng(2)
    truth = np.column_stack([rng.normal(size=(50, 2)) * 5, rng.uniform(-3, 3, 50)])
    moved = spatial.compound(np.array([3.0, -2.0, 0.6]), truth)
    assert metrics.ate(truth, moved)["rmse"] > 1.0
    assert metrics.ate(truth, moved, align=True)["rmse"] == pytest.approx(0.0, abs=1e-9)
    # relative errors do not see a rigid motion at all
    assert metrics.rpe(truth, moved)["translation_rmse"] == pytest.approx(0.0, abs=1e-9)


def test_rpe_by_hand():
    truth = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]])
    est = np.array([[0, 0, 0], [1.1, 0, 0], [2.2, 0, 0.1]])
    r = metrics.rpe(truth, est)
    # relative motions 1 vs 1.1 (error 0.1) and 1 vs 1.1 with 0.1 rad
    assert r["translation_rmse"] == pytest.approx(0.1, abs=1e-3)
    assert r["rotation_rmse"] == pytest.approx(0.1 / math.sqrt(2))


def test_li_zhao_inclination_shifts_by_minus_ten_log_c_when_the_covariance_is_scaled():
    rng = np.random.default_rng(4)
    A = rng.normal(size=(60, 3, 3))
    P = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(3)
    e = np.einsum("nij,nj->ni", np.linalg.cholesky(P), rng.normal(size=(60, 3)))
    nci, inc = metrics.credibility(e, P)
    for c in (0.25, 2.0, 10.0):
        nci_c, inc_c = metrics.credibility(e, c * P)
        assert inc_c == pytest.approx(inc - 10 * np.log10(c), abs=1e-12)
        assert nci_c >= abs(inc_c) - 1e-12


def test_li_zhao_indices_vanish_when_the_claim_is_the_actual_error():
    rng = np.random.default_rng(5)
    e = rng.normal(size=(40, 3)) * [0.1, 0.2, 0.05]
    sigma = e.T @ e / len(e)  # the actual mean-square error of these runs
    nci, inc = metrics.credibility(e, np.broadcast_to(sigma, (40, 3, 3)))
    assert nci == pytest.approx(0.0, abs=1e-12) and inc == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(InvalidArgument, match="needs more runs than dimensions"):
        metrics.credibility(e[:3], np.broadcast_to(sigma, (3, 3, 3)))


def test_nis_whiteness_passes_independent_nis_and_flags_a_correlated_sequence():
    rng = np.random.default_rng(7)
    K = 2000
    dof = rng.integers(1, 5, K) * 2
    white = stats.chi2.rvs(dof, random_state=rng)
    out = metrics.nis_whiteness(white, dof)
    assert out["white"] and out["steps"] == K
    assert out["band"] == pytest.approx(stats.norm.ppf(1 - 0.05 / 10) / np.sqrt(K))
    # an over-confident filter with a slowly varying error: standardized NIS as AR(1), rho 0.5
    r = np.zeros(K)
    for k in range(1, K):
        r[k] = 0.5 * r[k - 1] + np.sqrt(0.75) * rng.normal()
    correlated = dof + np.sqrt(2 * dof) * r
    out = metrics.nis_whiteness(correlated, dof)
    assert not out["white"] and out["autocorrelation"][0] == pytest.approx(0.5, abs=0.06)


def test_the_kl_of_equal_gaussians_is_zero_never_negative_round_off():
    """Issue 38: `dbnslam check` printed KL -1.1e-16 for a filter equal to the smoother."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        A = rng.normal(size=(7, 7))
        S = A @ A.T + 7 * np.eye(7)
        m = rng.normal(size=7)
        kl = metrics.gaussian_kl(m, S, m, S)
        assert 0.0 <= kl < 1e-12
        assert metrics.bhattacharyya(m, S, m, S) >= 0.0
