"""Tangent-space marginals of GTSAM to the toolkit's global coordinates, and back.

GTSAM's Pose2 marginals live in the body-frame tangent space of the point *at which GTSAM
linearized the problem*: a sample is ``x_lin * Exp(xi)``, ``xi = [vx, vy, omega]``.  For
``gtsam.Marginals(graph, values)`` that point is ``values``; for ``gtsam.ISAM2`` (and the
fixed-lag smoothers built on it) it is ``getLinearizationPoint()``, which for a variable not
relinearized since it was added is its initial guess, not the estimate (``x_lin *
Exp(delta)``): after a loop closure the two headings can differ by tens of degrees.  To first
order a tangent perturbation is the global perturbation ``J xi`` with ``J = blkdiag(R(theta),
1)`` (:func:`dbnslam.spatial.global_from_tangent_jacobian`), ``theta`` the linearization
point's heading, so ``Sigma_global = J Sigma_tangent J^T``; for a joint marginal the same holds
blockwise, with identity blocks for Point2 variables, whose tangent space is already global.

:func:`global_marginal` is the one place a marginal read from GTSAM is converted (DESIGN.md):
every smoother reads its marginals through it, naming the point GTSAM linearized at.
"""

from __future__ import annotations

from collections.abc import Sequence

import gtsam
import numpy as np

from ..errors import GraphError
from ..numerics import congruence
from ..spatial import global_from_tangent_jacobian

__all__ = ["global_marginal", "global_to_tangent", "tangent_to_global"]

_POSE = ord("x")  # the symbol of pose keys, X(k) (graph.factors)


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

    ``headings`` has one entry per variable in the order of ``cov``'s blocks: for a Pose2 the
    heading (rad) of the point the tangent space is at - where GTSAM linearized it, see
    :func:`global_marginal` - and ``None`` for a Point2.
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


def global_marginal(source, keys: Sequence[int], linearized_at: gtsam.Values) -> np.ndarray:
    """GTSAM's marginal covariance over ``keys`` in global coordinates, ``(d, d)``.

    ``source`` is anything with GTSAM's ``marginalCovariance`` / ``jointMarginalCovariance``
    (``gtsam.Marginals``, ``gtsam.ISAM2``, ``gtsam.IncrementalFixedLagSmoother``);
    ``linearized_at`` the ``gtsam.Values`` it linearized the problem at: the values given to
    ``gtsam.Marginals``, or ``getLinearizationPoint()`` of iSAM2.  Each pose's block is
    converted with that point's heading (module docstring), each landmark's is left as it is;
    the blocks are in the order of ``keys``.
    """
    keys = [int(k) for k in keys]
    headings = [
        linearized_at.atPose2(k).theta() if gtsam.Symbol(k).chr() == _POSE else None for k in keys
    ]
    if len(keys) == 1:
        cov = source.marginalCovariance(keys[0])
    else:
        cov = source.jointMarginalCovariance(gtsam.KeyVector(keys)).fullMatrix()
    if headings == [None]:
        return np.array(cov, dtype=float)
    return tangent_to_global(cov, headings)
