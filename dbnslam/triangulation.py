"""Placing a landmark from bearings alone: the delayed initialization of bearing-only SLAM.

A bearing ``b = atan2(q_y, q_x) + w`` (``q`` the landmark in the robot frame) puts a landmark
on a ray from the robot, at any depth: one sighting places nothing (the DBN's landmark node has
one parent edge too few), two from the same place add nothing, and two from places a baseline
apart place it only as well as the angle between the rays (the *parallax*) allows (Bailey,
"Constrained initialisation for bearing-only SLAM", ICRA 2003).  Delayed initialization waits
until the rays of a landmark's bearings cross at a parallax of at least ``min_parallax``.

:func:`triangulate` intersects the rays ``p_i + t (cos phi_i, sin phi_i)``, ``phi_i = theta_i
+ b_i`` in least squares, each weighted by the inverse variance of its perpendicular miss
``d_i^2 sigma_i^2`` (``d_i`` the depth; twice: the first pass unweighted gives the depths),
and accepts the point when

* at least ``min_bearings`` bearings were taken;
* the point lies in front of every ray (positive depth, ``min_depth`` metres at least);
* the largest angle between two of the rays, seen from the point, is at least
  ``min_parallax`` (rad; default 40 degrees: :data:`MIN_PARALLAX`).

The covariance returned is ``(A^T W A)^-1`` of that weighted fit (the robot's pose
uncertainty not included); the EKF's stochastic cloning (:mod:`dbnslam.ekf.cloning`) and the
smoothers (:mod:`dbnslam.graph.arrivals`) use the point as a linearization point and start,
and place the landmark from the bearings themselves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["MIN_PARALLAX", "Triangulation", "triangulate"]

#: The default parallax test: the rays must cross at 40 degrees at least (on the loop world
#: with 1 degree bearings, 16 runs: the EKF and iSAM2 average pose NEES 3.29 and 3.13 at
#: 40 degrees, 3.35 and 5.04 at 30, 18.1 and 3.45 at 20, 3110 and 293 at 5: rays crossing
#: at a few degrees place a landmark whose error is far from Gaussian).
MIN_PARALLAX = math.radians(40.0)


@dataclass(frozen=True)
class Triangulation:
    """A landmark placed from bearings: ``mean`` ``(2,)`` and ``cov`` ``(2, 2)`` (world frame,
    metres), the ``parallax`` its rays cross at (rad) and the number of bearings used."""

    mean: np.ndarray
    cov: np.ndarray
    parallax: float
    bearings: int


def _intersect(p: np.ndarray, phi: np.ndarray, w: np.ndarray) -> np.ndarray | None:
    """The weighted least-squares point of the rays (``None`` when they are parallel)."""
    normal = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)  # (n, 2): n_i^T (m - p_i) = 0
    A = (normal * w[:, None]).T @ normal
    b = (normal * w[:, None]).T @ np.einsum("ij,ij->i", normal, p)
    if np.linalg.cond(A) > 1e12:
        return None
    return np.linalg.solve(A, b)


def triangulate(
    poses,
    bearings,
    variances,
    *,
    min_bearings: int = 2,
    min_parallax: float = MIN_PARALLAX,
    min_depth: float = 1e-3,
) -> Triangulation | None:
    """The landmark that ``n`` bearings imply, or ``None`` while it is not determined.

    ``poses`` ``(n, 3)`` robot poses ``[x, y, theta]`` (world frame, m and rad), ``bearings``
    ``(n,)`` from the robot's forward axis, counter-clockwise (rad), ``variances`` ``(n,)``
    their noise variances (rad^2).  See the module docstring."""
    x = np.asarray(poses, dtype=float).reshape(-1, 3)
    b = np.asarray(bearings, dtype=float).reshape(-1)
    s = np.asarray(variances, dtype=float).reshape(-1)
    if len(b) < min_bearings:
        return None
    p, phi = x[:, :2], x[:, 2] + b
    m = _intersect(p, phi, np.ones(len(b)))
    if m is None:
        return None
    direction = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    depth = np.einsum("ij,ij->i", m - p, direction)
    if np.any(depth < min_depth):
        return None
    w = 1.0 / (depth**2 * s)
    m = _intersect(p, phi, w)
    if m is None or np.any(np.einsum("ij,ij->i", m - p, direction) < min_depth):
        return None
    seen = np.arctan2(*(p - m).T[::-1])  # the direction of each robot from the point
    spread = np.abs(np.angle(np.exp(1j * (seen[:, None] - seen[None, :]))))
    parallax = float(spread.max())
    if parallax < min_parallax:
        return None
    normal = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)
    cov = np.linalg.inv((normal * w[:, None]).T @ normal)
    return Triangulation(m, 0.5 * (cov + cov.T), parallax, len(b))
