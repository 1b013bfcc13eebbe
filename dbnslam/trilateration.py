"""Placing a landmark from ranges alone: the delayed initialization both estimators share.

A range ``r = ||m - p|| + w`` cannot place a landmark from one measurement (it constrains ``m``
to a circle), so a range-only landmark is initialized *late*, from ranges taken at several
robot positions: the delayed batch initialization of Kantor & Singh ("Preliminary results in
range-only localization and mapping", ICRA 2002), where the ranges of a beacon are buffered
until a least-squares fit of its position is well determined.

:func:`trilaterate` fits ``m`` by Gauss-Newton (``scipy.optimize.least_squares``) from every
intersection of two range circles as a start, weighting range ``i`` by
``1 / (sigma_i^2 + u_i^T P_i u_i)`` - its noise plus the robot's position uncertainty ``P_i``
along the line of sight ``u_i`` - and accepts the fit when

* at least ``min_ranges`` ranges were taken from positions spread over ``min_baseline`` metres;
* it is unique: every other local minimum (a mirror image across a straight stretch of the
  path) farther than ``3`` standard deviations costs at least ``ambiguity`` more (chi-square
  units; default the 99.9 % quantile of 2 dof);
* it is determined: the largest standard deviation of ``m`` is below ``max_sd`` metres.

The covariance returned, ``(J^T W J)^-1`` at the fit, is the first-order covariance those
weights imply.  The EKF inserts the landmark with it and no cross-covariance to the state (the
ranges' dependence on past poses is not kept: a documented approximation of the method); the
smoother only uses the fit as the starting value of the landmark variable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from .lazy import lazy_import

optimize = lazy_import("scipy.optimize")  # least_squares, on the first fit

__all__ = ["Trilateration", "trilaterate"]

AMBIGUITY = -2.0 * math.log(0.001)  # chi2(2).ppf(0.999), in closed form (the same bits)


@dataclass(frozen=True)
class Trilateration:
    """A landmark placed from ranges: ``mean`` ``(2,)`` and ``cov`` ``(2, 2)`` (world frame,
    metres), the weighted squared residual ``cost`` and the number of ranges used."""

    mean: np.ndarray
    cov: np.ndarray
    cost: float
    ranges: int


def _circle_intersections(p1, r1, p2, r2) -> list[np.ndarray]:
    d = float(np.hypot(*(p2 - p1)))
    if d < 1e-9:
        return []
    a = (r1**2 - r2**2 + d**2) / (2 * d)
    h2 = r1**2 - a**2
    e = (p2 - p1) / d
    base = p1 + a * e
    if h2 <= 0:  # circles apart or nested: the closest point between them
        return [base]
    h = np.sqrt(h2)
    n = np.array([-e[1], e[0]])
    return [base + h * n, base - h * n]


def trilaterate(
    positions,
    ranges,
    variances,
    position_covs=None,
    *,
    min_ranges: int = 3,
    min_baseline: float = 1.0,
    ambiguity: float | None = AMBIGUITY,
    max_sd: float = 5.0,
    max_starts: int = 8,
) -> Trilateration | None:
    """The landmark that ``n`` ranges imply, or ``None`` while it is not determined.

    ``positions`` ``(n, 2)`` robot positions (world frame, m), ``ranges`` ``(n,)`` (m),
    ``variances`` ``(n,)`` range noise variances (m^2), ``position_covs`` ``(n, 2, 2)``
    position uncertainty of the robot at each range (default none).  ``ambiguity=None`` skips
    the uniqueness test (a batch solver's starting value).  See the module docstring.
    """
    p = np.asarray(positions, dtype=float).reshape(-1, 2)
    r = np.asarray(ranges, dtype=float).reshape(-1)
    s = np.asarray(variances, dtype=float).reshape(-1)
    n = len(r)
    if n < min_ranges:
        return None
    spread = p.max(axis=0) - p.min(axis=0)
    if float(np.hypot(*spread)) < min_baseline:
        return None
    C = np.zeros((n, 2, 2)) if position_covs is None else np.asarray(position_covs, float)

    def weights(m):
        u = m - p
        u /= np.maximum(np.linalg.norm(u, axis=1), 1e-9)[:, None]
        return 1.0 / (s + np.einsum("ki,kij,kj->k", u, C, u))

    def residuals(m, w):
        return np.sqrt(w) * (np.linalg.norm(m - p, axis=1) - r)

    def jacobian(m, w):
        d = m - p
        return np.sqrt(w)[:, None] * d / np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None]

    pairs = sorted(
        combinations(range(n), 2), key=lambda ij: -float(np.hypot(*(p[ij[0]] - p[ij[1]])))
    )[:max_starts]
    fits = []
    for i, j in pairs:
        for start in _circle_intersections(p[i], r[i], p[j], r[j]):
            m = start
            for _ in range(2):  # refit once with the weights at the fit
                w = weights(m)
                m = optimize.least_squares(
                    residuals, m, jacobian, args=(w,), method="lm", xtol=1e-12
                ).x
            w = weights(m)
            fits.append((float(np.sum(residuals(m, w) ** 2)), m, w))
    if not fits:
        return None
    fits.sort(key=lambda f: f[0])
    cost, m, w = fits[0]
    u = (m - p) / np.maximum(np.linalg.norm(m - p, axis=1), 1e-9)[:, None]
    info = (u * w[:, None]).T @ u  # J^T W J
    eig = np.linalg.eigvalsh(info)
    if eig[0] <= 0 or 1.0 / np.sqrt(eig[0]) > max_sd:
        return None
    cov = np.linalg.inv(info)
    if ambiguity is not None:
        far = 3.0 * np.sqrt(np.linalg.eigvalsh(cov)[-1])
        for other_cost, other, _ in fits[1:]:
            if np.hypot(*(other - m)) > far and other_cost - cost < ambiguity:
                return None
    return Trilateration(m, 0.5 * (cov + cov.T), cost, n)
