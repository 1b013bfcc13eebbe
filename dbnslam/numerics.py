"""Small numerics every part of the toolkit uses, written once.

* :func:`wrapped_difference`: ``a - b`` with the angle components wrapped to (-pi, pi];
* :func:`mahalanobis2`: ``e^T S^-1 e`` for stacks, by Cholesky (closed form for 2 x 2), with a
  chosen value where ``S`` is not positive definite (no pseudo-inverse: a zero prior covariance
  has no finite NEES);
* :func:`congruence`: ``J S J^T`` for stacks (frame changes of covariances);
* :func:`covariance_problem` / :func:`first_bad_covariance`: whether a matrix (a stack) is a
  covariance - finite, symmetric and positive semi-definite, each *relative* to the matrix's
  own scale (:data:`COVARIANCE_TOLERANCE`), so that ``1e-12`` variances are held to the same
  standard as ``1e+4`` ones.  Every check of a covariance in the toolkit (argument checks,
  datasets, estimates) is this one.
"""

from __future__ import annotations

import numpy as np

from .spatial import wrap_angle

__all__ = [
    "COVARIANCE_TOLERANCE",
    "MAX_VARIANCE",
    "MIN_VARIANCE",
    "congruence",
    "covariance_problem",
    "first_bad_covariance",
    "mahalanobis2",
    "pinv_symmetric",
    "wrapped_difference",
]

#: Relative tolerance of :func:`covariance_problem`: ``|M - M^T| <= tol * max|M|`` and the
#: smallest eigenvalue ``>= -tol * trace(M)``.
COVARIANCE_TOLERANCE = 1e-9

#: The variances :func:`covariance_problem` accepts besides an exact 0 (m^2, rad^2): below
#: ``MIN_VARIANCE`` a NEES or determinant of the matrix overflows or underflows (a subnormal
#: 1e-310 made one step's NEES 3e305 and two steps' mean inf); above ``MAX_VARIANCE`` the
#: standard deviation exceeds the coordinates an estimate may have (1e12 m).
MIN_VARIANCE = 1e-100
MAX_VARIANCE = 1e24


def wrapped_difference(a, b, angles=(2,)) -> np.ndarray:
    """``a - b`` ``(..., d)`` with the components in ``angles`` wrapped to (-pi, pi]."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    if len(angles) == 1:  # one angle component (a pose's heading, a bearing): a plain view
        i = angles[0]
        d[..., i] = wrap_angle(d[..., i])
    elif angles:
        idx = list(angles)
        d[..., idx] = wrap_angle(d[..., idx])
    return d


def mahalanobis2(e, S, singular: float = np.nan) -> np.ndarray:
    """``e^T S^-1 e`` for stacks ``(..., d)`` and ``(..., d, d)``.

    ``singular`` is returned where ``S`` is not positive definite or ``e``/``S`` is not finite
    (NaN by default: a NEES there is undefined; ``np.inf`` for gating: never compatible)."""
    e = np.asarray(e, dtype=float)
    S = np.asarray(S, dtype=float)
    shape = np.broadcast_shapes(e.shape[:-1], S.shape[:-2])
    d = e.shape[-1]
    e = np.broadcast_to(e, shape + (d,))
    S = np.broadcast_to(S, shape + (d, d))
    out = np.full(shape, float(singular))
    ok = np.all(np.isfinite(S), axis=(-2, -1)) & np.all(np.isfinite(e), axis=-1)
    if d == 2:
        a, b, c = S[..., 0, 0], S[..., 0, 1], S[..., 1, 1]
        det = a * c - b * b
        ok &= (a > 0) & (det > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            q = (c * e[..., 0] ** 2 - 2 * b * e[..., 0] * e[..., 1] + a * e[..., 1] ** 2) / det
        return np.where(ok, q, out)
    if not np.any(ok):
        return out
    e_ok, S_ok = e[ok], S[ok]
    result = np.full(len(S_ok), float(singular))
    eig_min = np.linalg.eigvalsh(S_ok)[:, 0]
    scale = np.maximum(np.abs(S_ok).max(axis=(1, 2)), 1e-300)
    pd = eig_min > 1e-14 * scale
    if np.any(pd):
        L = np.linalg.cholesky(S_ok[pd])
        y = np.linalg.solve(L, e_ok[pd][..., None])[..., 0]
        result[pd] = np.sum(y * y, axis=-1)
    out[ok] = result
    return out


def pinv_symmetric(A: np.ndarray) -> np.ndarray:
    """Pseudo-inverse of one symmetric matrix ``A`` ``(n, n)``: the same numbers as
    ``np.linalg.pinv(A, hermitian=True)`` (its steps: ``eigh``, singular values ``|w|`` in
    descending order with the signs moved into ``V^T``, those at most ``1e-15 * max`` set to
    zero) without its generic wrapping, which costs 8x the eigendecomposition of the small
    matrices the unscented filter inverts at every step."""
    w, U = np.linalg.eigh(A)
    sign = np.copysign(1.0, w)
    s = np.abs(w)
    order = np.argsort(s)[::-1]
    sign, s, U = sign[order], s[order], U[:, order]
    Vt = (U * sign).T
    large = s > 1e-15 * np.max(s, initial=0.0)
    s = np.divide(1.0, s, where=large, out=s)
    s[~large] = 0.0
    return Vt.T @ (s[:, None] * U.T)


def congruence(J, S) -> np.ndarray:
    """``J S J^T`` for stacks ``(..., m, n)`` and ``(..., n, n)``."""
    J = np.asarray(J, dtype=float)
    return J @ np.asarray(S, dtype=float) @ np.swapaxes(J, -1, -2)


def covariance_problem(cov) -> str | None:
    """Why ``cov`` ``(d, d)`` is not a covariance (``"is not finite"``, ``"is not symmetric"``,
    ``"is not positive semi-definite"``), or ``None`` if it is one; tolerances relative to the
    matrix's own scale (:data:`COVARIANCE_TOLERANCE`)."""
    M = np.asarray(cov, dtype=float)
    if not np.all(np.isfinite(M)):
        return "is not finite"
    if not M.size:
        return None
    tol = COVARIANCE_TOLERANCE
    if np.max(np.abs(M - M.T)) > tol * max(float(np.max(np.abs(M))), 1e-300):
        return "is not symmetric"
    scale = max(float(np.max(np.abs(M))), 1e-300)
    try:  # scaled: the eigenvalues of a 1e308 matrix do not overflow
        unit = M / scale
        lowest = np.linalg.eigvalsh(0.5 * (unit + unit.T))[0]
    except np.linalg.LinAlgError:
        return "has eigenvalues that cannot be computed (not a covariance)"
    if lowest < -tol * max(float(np.trace(unit)), 1e-300):
        return "is not positive semi-definite"
    if M.ndim == 2 and (v := _variance_out_of_range(np.diagonal(M))) is not None:
        return _range_reason(v)
    return None


def _out_of_range(variances: np.ndarray) -> np.ndarray:
    """Where a variance is outside [``MIN_VARIANCE``, ``MAX_VARIANCE``] and not exactly 0."""
    return (variances != 0) & ((variances < MIN_VARIANCE) | (variances > MAX_VARIANCE))


def _variance_out_of_range(variances: np.ndarray) -> float | None:
    """The first variance :func:`_out_of_range`, or ``None``."""
    bad = _out_of_range(variances)
    return float(variances[np.argmax(bad)]) if np.any(bad) else None


def _range_reason(variance: float) -> str:
    return (
        f"has a variance of {variance:.3g}, outside [{MIN_VARIANCE:g}, {MAX_VARIANCE:g}] "
        "(m^2, rad^2; exactly 0 is allowed)"
    )


def first_bad_covariance(stack) -> tuple[int, str] | None:
    """Index and reason (:func:`covariance_problem`'s) of the first matrix of a ``(n, d, d)``
    stack that is not a covariance, or ``None``; vectorized, the same rule."""
    stack = np.asarray(stack, dtype=float)
    if stack.shape[0] == 0 or stack.shape[1] == 0:
        return None
    tol = COVARIANCE_TOLERANCE
    finite = np.all(np.isfinite(stack), axis=(1, 2))
    clean = np.where(finite[:, None, None], stack, 0.0)
    scale = np.maximum(np.max(np.abs(clean), axis=(1, 2)), 1e-300)
    asymmetry = np.max(np.abs(clean - np.swapaxes(clean, 1, 2)), axis=(1, 2))
    ok = finite & (asymmetry <= tol * scale)
    ok &= ~np.any(_out_of_range(np.diagonal(clean, axis1=1, axis2=2)), axis=1)
    eig_min = np.full(stack.shape[0], -np.inf)
    unit = clean[ok] / scale[ok, None, None]  # scaled: LAPACK never overflows (1e308 I)
    try:
        eig_min[ok] = np.linalg.eigvalsh(0.5 * (unit + np.swapaxes(unit, 1, 2)))[:, 0] * scale[ok]
    except np.linalg.LinAlgError:  # one that does not converge is not a covariance
        for i in np.flatnonzero(ok):
            try:
                eig_min[i] = np.linalg.eigvalsh(clean[i] / scale[i])[0] * scale[i]
            except np.linalg.LinAlgError:
                eig_min[i] = -np.inf
    with np.errstate(over="ignore"):  # the trace of an out-of-range one (already refused)
        trace = np.trace(clean, axis1=1, axis2=2)
    ok &= eig_min >= -tol * np.maximum(trace, 1e-300)
    if np.all(ok):
        return None
    i = int(np.argmin(ok))
    return i, covariance_problem(stack[i]) or "is not a covariance"
