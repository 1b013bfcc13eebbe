"""Argument checks at the public entry points: one clear error naming the parameter.

A covariance passed where a matrix is expected is checked for its shape (a vector of variances
``np.diag(Q)`` is refused, not broadcast into a wrong answer), finiteness, symmetry and positive
semi-definiteness; a dataset argument must be a :class:`~dbnslam.datasets.Dataset`.
"""

from __future__ import annotations

import numpy as np

from .errors import InvalidArgument, InvalidType

__all__ = ["covariance", "covariances", "dataset", "vector"]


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


def _problem(M: np.ndarray) -> str | None:
    if not np.all(np.isfinite(M)):
        return "is not finite"
    scale = max(float(np.max(np.abs(M))), 1e-300)
    if np.max(np.abs(M - M.T)) > 1e-9 * scale:
        return "is not symmetric"
    if np.linalg.eigvalsh(0.5 * (M + M.T))[0] < -1e-9 * max(float(np.trace(M)), 1e-300):
        return "is not positive semi-definite"
    return None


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
    if (why := _problem(M)) is not None:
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
        if (why := _problem(Mi)) is not None:
            raise InvalidArgument(f"{where}: {name}[{i}] {why}")
    return M


def dataset(data, where: str):
    """``data`` if it is a :class:`~dbnslam.datasets.Dataset`."""
    from .datasets import Dataset

    if not isinstance(data, Dataset):
        raise InvalidType(
            f"{where}: data must be a dbnslam Dataset (datasets.load or datasets.simulate), "
            f"not {type(data).__name__}"
        )
    return data
