"""Propagating a joint Gaussian through a spatial relationship (Wang 2004, eqs. 2.9-2.10).

The joint Gaussian over the stacked inputs (cross-covariances between them included) goes
through a :class:`~dbnslam.spatial.Relationship` by first order (:func:`propagate_first_order`,
eq. 2.10 with its off-diagonal blocks), by the scaled unscented transform of Julier
(:func:`propagate_unscented`) or by Monte Carlo sampling (:func:`propagate_monte_carlo`).  The
result carries the cross-covariance between output and inputs, which landmark initialization
(eq. 2.19) needs.  These names are also available from :mod:`dbnslam.spatial`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import checks
from .errors import SpatialError
from .numerics import COVARIANCE_TOLERANCE, wrapped_difference
from .spatial import RELATIONSHIPS, Relationship

__all__ = [
    "Propagated",
    "propagate",
    "propagate_first_order",
    "propagate_monte_carlo",
    "propagate_unscented",
]


@dataclass(frozen=True)
class Propagated:
    """A Gaussian pushed through a relationship.

    ``mean`` ``(d_out,)`` and ``cov`` ``(d_out, d_out)`` of the output; ``cross``
    ``(d_out, d_in)`` is the covariance between the output and the stacked inputs, the
    off-diagonal blocks of (2.10) and (2.19).
    """

    mean: np.ndarray
    cov: np.ndarray
    cross: np.ndarray
    method: str


def _resolve(relationship: Relationship | str) -> Relationship:
    if isinstance(relationship, Relationship):
        return relationship
    try:
        return RELATIONSHIPS[relationship]
    except KeyError:
        raise SpatialError(
            f"unknown relationship {relationship!r}; choose from {sorted(RELATIONSHIPS)}"
        ) from None


def _check_gaussian(rel: Relationship, mean, cov) -> tuple[np.ndarray, np.ndarray]:
    mean = np.asarray(mean, dtype=float)
    cov = np.asarray(cov, dtype=float)
    n = rel.input_dim
    if mean.shape != (n,) or cov.shape != (n, n):
        raise SpatialError(
            f"{rel.name}: joint input mean must be ({n},) and covariance ({n}, {n}), "
            f"got {mean.shape} and {cov.shape}"
        )
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
        raise SpatialError(f"{rel.name}: input mean or covariance is not finite")
    checks.covariance(cov, n, "cov", rel.name)  # symmetric positive semi-definite
    return mean, cov


def _weighted_mean(points: np.ndarray, weights: np.ndarray, angles: tuple[int, ...]) -> np.ndarray:
    mean = weights @ points
    for i in angles:  # angles are averaged on the circle
        mean[i] = np.arctan2(weights @ np.sin(points[:, i]), weights @ np.cos(points[:, i]))
    return mean


def propagate_first_order(relationship: Relationship | str, mean, cov) -> Propagated:
    """First-order (linearized) propagation, eqs. (2.9)-(2.10): ``J Sigma J^T`` and ``J Sigma``.

    ``mean`` ``(d_in,)`` and ``cov`` ``(d_in, d_in)`` are the joint Gaussian over the stacked
    inputs (cross-covariances between the inputs included).
    """
    rel = _resolve(relationship)
    mean, cov = _check_gaussian(rel, mean, cov)
    J = rel.jacobian(mean)
    cross = J @ cov
    out_cov = cross @ J.T
    return Propagated(rel(mean), 0.5 * (out_cov + out_cov.T), cross, "first-order")


def propagate_unscented(
    relationship: Relationship | str,
    mean,
    cov,
    alpha: float = 1.0,
    beta: float = 0.0,
    kappa: float | None = None,
) -> Propagated:
    """Scaled unscented transform (Julier 2002; Wan & van der Merwe 2000).

    With ``n = d_in`` and ``lambda = alpha**2 (n + kappa) - n`` the ``2n + 1`` sigma points are
    the mean and ``mean +- columns of sqrt((n + lambda) Sigma)``; mean weights
    ``W0 = lambda / (n + lambda)``, ``Wi = 1 / (2 (n + lambda))``; the covariance weight of the
    centre point adds ``1 - alpha**2 + beta``.

    Defaults: ``alpha = 1``, ``beta = 0`` and ``kappa = 3 - n`` (``kappa=None``), Julier's choice
    for Gaussian inputs: ``n + kappa = 3`` puts the sigma points at ``+- sqrt(3)`` standard
    deviations, which matches the Gaussian's fourth moment along every axis.  (The often quoted
    ``beta = 2`` adds twice the outer product of the centre point's offset from the mean; when
    a large heading variance shifts the mean, that inflates the covariance.)  Angle outputs are
    averaged on the circle.
    """
    rel = _resolve(relationship)
    mean, cov = _check_gaussian(rel, mean, cov)
    return unscented_transform(rel, mean, cov, alpha, beta, kappa)


def unscented_transform(
    rel: Relationship,
    mean: np.ndarray,
    cov: np.ndarray,
    alpha: float = 1.0,
    beta: float = 0.0,
    kappa: float | None = None,
) -> Propagated:
    """:func:`propagate_unscented` without its argument checks, for callers whose ``mean``
    ``(n,)`` and ``cov`` ``(n, n)`` have the right shapes and are symmetric by construction
    (the unscented filter's state and a dataset checked once at entry).  What can still go
    wrong there is refused with :class:`~dbnslam.errors.SpatialError` from the numbers it
    computes anyway: a mean or covariance that is not finite, and an eigenvalue below
    ``-COVARIANCE_TOLERANCE * trace`` (not positive semi-definite, the test of
    :func:`~dbnslam.numerics.covariance_problem`)."""
    if not math.isfinite(float(mean.sum() + cov.sum())) and not (
        np.isfinite(mean).all() and np.isfinite(cov).all()
    ):  # (the sum is the fast test: finite entries, unless it overflowed)
        raise SpatialError(f"{rel.name}: input mean or covariance is not finite")
    n = rel.input_dim
    kappa = 3.0 - n if kappa is None else kappa
    lam = alpha**2 * (n + kappa) - n
    if n + lam <= 0:
        raise SpatialError(f"unscented transform needs alpha**2 (n + kappa) > 0, got {n + lam}")
    # A symmetric square root tolerates a singular (PSD) covariance, unlike Cholesky.
    w, V = np.linalg.eigh((n + lam) * cov)
    if w[0] < -COVARIANCE_TOLERANCE * max(float(np.sum(w)), 0.0):  # eigh: ascending
        raise SpatialError(f"{rel.name}: input covariance is not positive semi-definite")
    root = V * np.sqrt(np.clip(w, 0.0, None))
    sigma = np.vstack([mean, mean + root.T, mean - root.T])
    wm = np.full(2 * n + 1, 1.0 / (2.0 * (n + lam)))
    wm[0] = lam / (n + lam)
    wc = wm.copy()
    wc[0] += 1.0 - alpha**2 + beta
    ys = rel(sigma)
    y_mean = _weighted_mean(ys, wm, rel.output_angles)
    dy = wrapped_difference(ys, y_mean, rel.output_angles)
    dx = sigma - mean
    out_cov = (wc[:, None] * dy).T @ dy
    cross = (wc[:, None] * dy).T @ dx
    return Propagated(y_mean, 0.5 * (out_cov + out_cov.T), cross, "unscented")


def propagate_monte_carlo(
    relationship: Relationship | str,
    mean,
    cov,
    samples: int = 100_000,
    rng: np.random.Generator | int | None = None,
) -> Propagated:
    """Reference propagation by sampling ``samples`` inputs from ``N(mean, cov)``.

    Output angles are averaged on the circle and their residuals wrapped.
    """
    rel = _resolve(relationship)
    mean, cov = _check_gaussian(rel, mean, cov)
    rng = np.random.default_rng(rng)
    xs = rng.multivariate_normal(mean, cov, size=samples, method="eigh")
    ys = rel(xs)
    w = np.full(samples, 1.0 / samples)
    y_mean = _weighted_mean(ys, w, rel.output_angles)
    dy = wrapped_difference(ys, y_mean, rel.output_angles)
    dx = xs - xs.mean(axis=0)
    out_cov = dy.T @ dy / (samples - 1)
    cross = dy.T @ dx / (samples - 1)
    return Propagated(y_mean, 0.5 * (out_cov + out_cov.T), cross, "monte-carlo")


_METHODS = {
    "first-order": propagate_first_order,
    "unscented": propagate_unscented,
    "monte-carlo": propagate_monte_carlo,
}


def propagate(relationship: Relationship | str, mean, cov, method: str = "first-order", **options):
    """Propagate a joint Gaussian through a relationship by ``method``.

    ``method`` is ``"first-order"``, ``"unscented"`` or ``"monte-carlo"``; ``options`` go to
    the chosen function.
    """
    try:
        fn = _METHODS[method]
    except KeyError:
        raise SpatialError(
            f"unknown propagation method {method!r}; choose from {list(_METHODS)}"
        ) from None
    return fn(relationship, mean, cov, **options)
