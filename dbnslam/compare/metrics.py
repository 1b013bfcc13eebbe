"""Consistency and accuracy metrics, and distances between Gaussians.

Poses are ``[x, y, theta]``; errors wrap the heading.  Chi-square bounds use
:mod:`scipy.stats`; Gaussian distances are the closed forms (Kullback-Leibler, Bhattacharyya,
Hellinger) computed with Cholesky factors.
"""

from __future__ import annotations

import numpy as np
from scipy import linalg, stats

from ..errors import InvalidArgument
from ..numerics import mahalanobis2, wrapped_difference
from ..spatial import compound, inverse, wrap_angle

__all__ = [
    "align_se2",
    "ate",
    "bhattacharyya",
    "chi2_band",
    "credibility",
    "covariance_ratio_eigenvalues",
    "gaussian_kl",
    "hellinger",
    "mahalanobis2",
    "nis_whiteness",
    "nees",
    "pose_error",
    "rpe",
]


def pose_error(truth, estimate) -> np.ndarray:
    """``truth - estimate`` with the heading wrapped, shape ``(..., 3)``."""
    return wrapped_difference(truth, estimate)


def nees(truth, estimate, cov, angles=(2,)) -> np.ndarray:
    """Normalized estimation error squared ``e^T P^-1 e``, ``e = truth - estimate`` (angles
    wrapped); for poses ``(..., 3)`` by default, pass ``angles=()`` for points."""
    return mahalanobis2(wrapped_difference(truth, estimate, angles), cov)


def chi2_band(dof: int, runs: int = 1, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided band for the *average* of ``runs`` independent chi-square(``dof``) values.

    ``runs * mean ~ chi2(runs * dof)``: the band is ``chi2.ppf([a/2, 1 - a/2], runs dof) / runs``.
    For the average over the steps of *one* run the band treats the steps as independent, which
    they are not; the Monte Carlo band (many runs, one step) is the rigorous one.
    """
    a = 1.0 - confidence
    lo, hi = stats.chi2.ppf([a / 2, 1 - a / 2], runs * dof) / runs
    return float(lo), float(hi)


def credibility(errors, covs=None, *, rho=None) -> tuple[float, float]:
    """Non-credibility index and inclination indicator of Li & Zhao (2006, "Measuring
    estimator's credibility: noncredibility index", FUSION), at one step over ``N`` runs.

    ``errors`` ``(N, d)`` are ``truth - estimate`` (angles already wrapped), ``covs``
    ``(N, d, d)`` the covariances the estimator claims.  With ``rho_i = e_i^T P_i^-1 e_i`` and
    ``rho*_i = e_i^T Sigma^-1 e_i``, ``Sigma = (1/N) sum e_i e_i^T`` the actual mean-square
    error matrix of the ``N`` runs::

        NCI = (10/N) sum |log10 rho_i - log10 rho*_i|
        inclination = (10/N) sum (log10 rho_i - log10 rho*_i)

    0 for a credible estimator; an inclination above 0 is over-confidence (claiming a smaller
    covariance than the actual error), below 0 pessimism; claiming ``c P`` instead of ``P``
    shifts the inclination by exactly ``-10 log10 c``.  Needs ``N > d`` runs.  ``rho`` ``(N,)``
    may be given instead of ``covs``: the runs' NEES, ``rho_i`` itself."""
    e = np.asarray(errors, dtype=float)
    n, d = e.shape
    if n <= d:
        raise InvalidArgument(
            f"credibility: needs more runs than dimensions ({n} runs, {d} dimensions)"
        )
    sigma = e.T @ e / n
    rho = mahalanobis2(e, np.asarray(covs, dtype=float)) if rho is None else np.asarray(rho)
    rho_star = mahalanobis2(e, sigma[None])
    diff = 10.0 * (np.log10(rho) - np.log10(rho_star))
    return float(np.mean(np.abs(diff))), float(np.mean(diff))


def nis_whiteness(nis, dof, lags: int = 5, confidence: float = 0.95) -> dict:
    """Whiteness of a filter's innovation sequence from its per-step NIS (for data without
    ground truth; Bar-Shalom, Li & Kirubarajan 2001, sec. 5.4).

    A consistent filter's innovations are independent over time, so the standardized NIS
    ``r_k = (NIS_k - dof_k) / sqrt(2 dof_k)`` (steps with ``dof_k > 0``) is a sequence of
    independent zero-mean unit-variance values; its sample autocorrelation at lag ``1..lags``
    is then about ``N(0, 1/K)``.  Returns ``autocorrelation`` ``(lags,)``, the two-sided band
    ``+-z / sqrt(K)``, ``steps`` ``K`` and ``white`` (every lag inside the band, with a
    Bonferroni correction over the lags)."""
    nis, dof = np.asarray(nis, dtype=float), np.asarray(dof, dtype=float)
    keep = (dof > 0) & np.isfinite(nis)
    r = (nis[keep] - dof[keep]) / np.sqrt(2.0 * dof[keep])
    K = len(r)
    if K <= lags + 1:
        raise InvalidArgument(f"nis_whiteness: {K} updates are too few for {lags} lags")
    r = r - r.mean()
    denom = float(r @ r)
    if denom == 0.0:  # a constant sequence: no autocorrelation is defined
        rho = np.full(lags, np.nan)
    else:
        rho = np.array([float(r[:-j] @ r[j:]) / denom for j in range(1, lags + 1)])
    z = stats.norm.ppf(1 - (1 - confidence) / (2 * lags))
    band = float(z / np.sqrt(K))
    return {
        "autocorrelation": rho,
        "band": band,
        "steps": K,
        "white": bool(np.all(np.abs(rho) < band)),  # False when undefined (constant)
    }


def align_se2(truth_xy, estimate_xy) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid motion ``(R, t)``, ``R @ estimate + t ~ truth`` (Umeyama, no scale)."""
    P, Q = np.asarray(estimate_xy, float), np.asarray(truth_xy, float)
    mp, mq = P.mean(0), Q.mean(0)
    U, _, Vt = np.linalg.svd((Q - mq).T @ (P - mp))
    D = np.diag([1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    return R, mq - R @ mp


def ate(truth, estimate, align: bool = False) -> dict[str, float]:
    """Absolute trajectory error of the positions: RMSE and maximum (m), optionally after the
    best rigid alignment (for frames that are not anchored)."""
    t, e = np.asarray(truth, float), np.asarray(estimate, float)
    exy = e[:, :2]
    if align:
        R, s = align_se2(t[:, :2], exy)
        exy = exy @ R.T + s
    d = np.linalg.norm(t[:, :2] - exy, axis=1)
    return {"rmse": float(np.sqrt(np.mean(d**2))), "max": float(d.max())}


def rpe(truth, estimate, delta: int = 1) -> dict[str, float]:
    """Relative pose error over ``delta`` steps: RMSE of translation (m) and rotation (rad)."""
    t, e = np.asarray(truth, float), np.asarray(estimate, float)
    rel_t = compound(inverse(t[:-delta]), t[delta:])
    rel_e = compound(inverse(e[:-delta]), e[delta:])
    d = compound(inverse(rel_e), rel_t)
    return {
        "translation_rmse": float(np.sqrt(np.mean(np.sum(d[:, :2] ** 2, 1)))),
        "rotation_rmse": float(np.sqrt(np.mean(wrap_angle(d[:, 2]) ** 2))),
    }


def _chol(S):
    return linalg.cholesky(S, lower=True)


def _logdet(L) -> float:
    return 2.0 * float(np.sum(np.log(np.diag(L))))


def gaussian_kl(mean0, cov0, mean1, cov1, angles=()) -> float:
    """``KL(N0 || N1) = 1/2 [tr(S1^-1 S0) + d^T S1^-1 d - k + ln det S1 - ln det S0]``,
    ``d = mean1 - mean0`` (components in ``angles`` wrapped).  Never negative: the round-off
    of two equal Gaussians (about -1e-16) is returned as 0."""
    d = wrapped_difference(mean1, mean0, angles)
    L0, L1 = _chol(cov0), _chol(cov1)
    A = linalg.solve_triangular(L1, L0, lower=True)
    y = linalg.solve_triangular(L1, d, lower=True)
    return max(0.0, 0.5 * float(np.sum(A**2) + y @ y - len(d) + _logdet(L1) - _logdet(L0)))


def bhattacharyya(mean0, cov0, mean1, cov1, angles=()) -> float:
    """``1/8 d^T S^-1 d + 1/2 ln(det S / sqrt(det S0 det S1))``, ``S = (S0 + S1) / 2``; never
    negative (round-off of equal Gaussians returned as 0)."""
    d = wrapped_difference(mean1, mean0, angles)
    S = 0.5 * (np.asarray(cov0, float) + np.asarray(cov1, float))
    L = _chol(S)
    y = linalg.solve_triangular(L, d, lower=True)
    return max(
        0.0,
        float(y @ y / 8 + 0.5 * (_logdet(L) - 0.5 * (_logdet(_chol(cov0)) + _logdet(_chol(cov1))))),
    )


def hellinger(mean0, cov0, mean1, cov1, angles=()) -> float:
    """Hellinger distance ``sqrt(1 - exp(-D_B))`` (in [0, 1])."""
    return float(np.sqrt(max(0.0, 1.0 - np.exp(-bhattacharyya(mean0, cov0, mean1, cov1, angles)))))


def covariance_ratio_eigenvalues(cov_reference, cov_test) -> np.ndarray:
    """Eigenvalues of ``S_reference^-1 S_test`` (ascending): below 1 the tested estimator
    claims more certainty than the reference along that direction."""
    return linalg.eigh(
        np.asarray(cov_test, float), np.asarray(cov_reference, float), eigvals_only=True
    )
