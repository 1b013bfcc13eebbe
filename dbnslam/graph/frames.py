"""Tangent-space marginals of GTSAM to the toolkit's global coordinates, and back.

GTSAM's Pose2 marginals live in the body-frame tangent space of the estimate: a sample is
``x * Exp(xi)``, ``xi = [vx, vy, omega]``.  To first order that is the global perturbation
``J xi`` with ``J = blkdiag(R(theta), 1)`` (:func:`dbnslam.spatial.global_from_tangent_jacobian`),
so ``Sigma_global = J Sigma_tangent J^T``; for a joint marginal the same holds blockwise, with
identity blocks for Point2 variables, whose tangent space is already global.  This module is
the one place the conversion is done (DESIGN.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import GraphError
from ..numerics import congruence
from ..spatial import global_from_tangent_jacobian

__all__ = ["global_to_tangent", "tangent_to_global"]


def _jacobian(headings: Sequence[float | None]) -> np.ndarray:
    """Block-diagonal ``J``: ``blkdiag(R(theta), 1)`` per pose (a heading), ``I_2`` per point
    (``None``)."""
    dims = [3 if h is not None else 2 for h in headings]
    J = np.zeros((sum(dims), sum(dims)))
    i = 0
    for h, d in zip(headings, dims, strict=True):
        J[i : i + d, i : i + d] = global_from_tangent_jacobian(h) if h is not None else np.eye(2)
        i += d
    return J


def _check(cov: np.ndarray, headings) -> np.ndarray:
    cov = np.asarray(cov, dtype=float)
    n = sum(3 if h is not None else 2 for h in headings)
    if cov.shape != (n, n):
        raise GraphError(
            f"covariance of shape {cov.shape} does not match the variables "
            f"({n} rows for {len(headings)} blocks)"
        )
    return cov


def tangent_to_global(cov, headings: Sequence[float | None]) -> np.ndarray:
    """``J Sigma J^T``: a (joint) marginal from GTSAM's tangent spaces into global coordinates.

    ``headings`` has one entry per variable in the order of ``cov``'s blocks: the pose's
    estimated heading (rad) for a Pose2, ``None`` for a Point2.
    """
    cov = _check(cov, headings)
    if len(headings) == 1 and headings[0] is not None:  # one pose (each step's marginal)
        c, s = np.cos(float(headings[0])), np.sin(float(headings[0]))  # as spatial.rotation
        J = np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))
        return J @ cov @ J.T
    return congruence(_jacobian(headings), cov)


def global_to_tangent(cov, headings: Sequence[float | None]) -> np.ndarray:
    """``J^T Sigma J``: the inverse of :func:`tangent_to_global` (``J`` is orthogonal)."""
    cov = _check(cov, headings)
    return congruence(_jacobian(headings).T, cov)
