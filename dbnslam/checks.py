"""Argument checks at the public entry points: one clear error naming the parameter.

A covariance passed where a matrix is expected is checked for its shape (a vector of variances
``np.diag(Q)`` is refused, not broadcast into a wrong answer), finiteness, symmetry and positive
semi-definiteness by the toolkit's one covariance check
(:func:`dbnslam.numerics.covariance_problem`).  A dataset argument is checked by
:func:`dbnslam.datasets.check_dataset`, beside the Dataset it checks for.
"""

from __future__ import annotations

import numpy as np

from .errors import InvalidArgument, InvalidType
from .numerics import covariance_problem

__all__ = ["covariance", "covariances", "vector"]


def vector(value, dim: int, name: str, where: str) -> np.ndarray:
    """``value`` as a finite ``(dim,)`` float vector."""
    try:
        out = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidType(f"{where}: {name} must be {dim} numbers, not {value!r}") from None
    if out.shape != (dim,):
        raise InvalidArgument(f"{where}: {name} must have shape ({dim},), got {out.shape}")
    if not np.all(np.isfinite(out)):
        raise InvalidArgument(f"{where}: {name} is not finite: {out.tolist()}")
    return out


def covariance(value, dim: int, name: str, where: str) -> np.ndarray:
    """``value`` as a symmetric positive semi-definite ``(dim, dim)`` covariance."""
    try:
        M = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidType(f"{where}: {name} must be a ({dim}, {dim}) matrix") from None
    if M.shape != (dim, dim):
        hint = " (a vector of variances? pass np.diag(...) of it)" if M.shape == (dim,) else ""
        raise InvalidArgument(
            f"{where}: {name} must be a ({dim}, {dim}) covariance, got shape {M.shape}{hint}"
        )
    if (why := covariance_problem(M)) is not None:
        raise InvalidArgument(f"{where}: {name} {why}")
    return M


def covariances(value, dim: int, name: str, where: str) -> np.ndarray:
    """``value`` as a stack ``(n, dim, dim)`` of covariances (one ``(dim, dim)`` is a stack of
    one)."""
    try:
        M = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidType(f"{where}: {name} must be covariance matrices") from None
    if M.shape == (dim, dim):
        M = M[None]
    if M.ndim != 3 or M.shape[1:] != (dim, dim):
        raise InvalidArgument(f"{where}: {name} must have shape (n, {dim}, {dim}), got {M.shape}")
    for i, Mi in enumerate(M):
        if (why := covariance_problem(Mi)) is not None:
            raise InvalidArgument(f"{where}: {name}[{i}] {why}")
    return M
