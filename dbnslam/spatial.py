"""Spatial relationships of Smith, Self & Cheeseman (1990), as used in Wang (2004) sec. 2.1-2.2.

Poses are ``[x, y, theta]`` (metres, radians, theta wrapped to (-pi, pi]); points are
``[x, y]``.  Every function accepts a single vector or a stack of them with leading batch
dimensions (``(..., 3)`` for poses, ``(..., 2)`` for points) and broadcasts.

Operations and the Jacobians named after what they differentiate:

=========================  ==============================  ==================================
relationship               function                        Jacobians
=========================  ==============================  ==================================
compounding  a (+) b       :func:`compound`                :func:`compound_jacobians` ->
                                                           (J_a = grad1(+), J_b = grad2(+))
inverse      (-) a         :func:`inverse`                 :func:`inverse_jacobian` = grad(-)
tail-to-tail (+)((-)a, b)  :func:`tail_to_tail` (2.8)      :func:`tail_to_tail_jacobians`
pose (+) point             :func:`compound_point`          :func:`compound_point_jacobians`
point in the robot frame   :func:`relative_point`          :func:`relative_point_jacobians`
=========================  ==============================  ==================================

Propagation of a joint Gaussian over the inputs through a relationship (first order, eq.
2.10; unscented; Monte Carlo) is in :mod:`dbnslam.propagation`, which builds on these.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import SpatialError

__all__ = [
    "COMPOUND",
    "COMPOUND_POINT",
    "INVERSE",
    "RELATIONSHIPS",
    "RELATIVE_POINT",
    "TAIL_TO_TAIL",
    "Propagated",  # noqa: F822 - provided by __getattr__ (re-export)
    "Relationship",
    "compound",
    "compound_jacobians",
    "compound_linearization",
    "compound_point",
    "compound_point_jacobians",
    "global_from_tangent_jacobian",
    "inverse",
    "inverse_jacobian",
    "propagate",  # noqa: F822 - provided by __getattr__ (re-export)
    "propagate_first_order",  # noqa: F822 - provided by __getattr__ (re-export)
    "propagate_monte_carlo",  # noqa: F822 - provided by __getattr__ (re-export)
    "propagate_unscented",  # noqa: F822 - provided by __getattr__ (re-export)
    "relative_point",
    "relative_point_jacobians",
    "relative_point_linearization",
    "rotation",
    "tail_to_tail",
    "tail_to_tail_jacobians",
    "wrap_angle",
]


def wrap_angle(theta):
    """Wrap angles (radians) to the half-open interval (-pi, pi].

    Angles already in the interval are returned unchanged; for the others the quotient can
    round (e.g. -3.1415926535897927 would land one ulp above pi), so the result is folded back.
    """
    if isinstance(theta, float | int | np.floating):  # one angle: the filter's hot path
        t = float(theta)
        if not math.isfinite(t):  # NaN and +-inf wrap to NaN, as in the array path
            return np.float64(math.nan)
        if not -math.pi < t <= math.pi:
            t -= 2.0 * math.pi * math.ceil((t - math.pi) / (2.0 * math.pi))
            t = t - 2.0 * math.pi if t > math.pi else (t + 2.0 * math.pi if t <= -math.pi else t)
        return np.float64(t)
    theta = np.asarray(theta, dtype=float)
    inside = (theta > -np.pi) & (theta <= np.pi)
    if inside.all():  # the common case (innovations, small differences): nothing to fold
        return theta.copy()
    with np.errstate(invalid="ignore"):  # +-inf gives NaN, like NaN itself
        out = theta - 2.0 * np.pi * np.ceil((theta - np.pi) / (2.0 * np.pi))
    out = np.where(out > np.pi, out - 2.0 * np.pi, out)
    out = np.where(out <= -np.pi, out + 2.0 * np.pi, out)
    return np.where(inside, theta, out)


def _as(vec, dim: int, what: str) -> np.ndarray:
    arr = np.asarray(vec, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != dim:
        raise SpatialError(f"{what} must have shape (..., {dim}), got {arr.shape}")
    return arr


def rotation(theta) -> np.ndarray:
    """Rotation matrices ``R(theta)``, shape ``(..., 2, 2)``, rotating robot into world frame."""
    theta = np.asarray(theta, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    R = np.empty(theta.shape + (2, 2))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1] = c, -s, s, c
    return R


def global_from_tangent_jacobian(theta) -> np.ndarray:
    """``J = blkdiag(R(theta), 1)``, shape ``(..., 3, 3)``.

    Maps a right (body-frame) perturbation ``xi = [vx, vy, omega]`` of a pose
    ``x * Exp(xi)`` (GTSAM's Pose2 tangent space) to first order onto the global
    perturbation ``[dx, dy, dtheta]``.  Its transpose maps a global perturbation into
    the tangent space (DESIGN.md, conventions).
    """
    theta = np.asarray(theta, dtype=float)
    J = np.zeros(theta.shape + (3, 3))
    J[..., :2, :2] = rotation(theta)
    J[..., 2, 2] = 1.0
    return J


# --------------------------------------------------------------------------- operations


def compound(a, b) -> np.ndarray:
    """Compounding ``a (+) b``: pose ``b`` given in the frame of ``a``, expressed in ``a``'s parent.

    Same as ``gtsam.Pose2.compose``.  Shapes ``(..., 3)``; result ``(..., 3)``.
    """
    a, b = _as(a, 3, "pose a"), _as(b, 3, "pose b")
    if a.ndim == b.ndim == 1:  # one pose each: scalar arithmetic, the filter's hot path
        c, s = math.cos(a[2]), math.sin(a[2])
        return np.array(
            [a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], float(wrap_angle(a[2] + b[2]))]
        )
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    out[..., 1] = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    out[..., 2] = wrap_angle(a[..., 2] + b[..., 2])
    return out


def inverse(a) -> np.ndarray:
    """Inverse ``(-) a``: the parent frame seen from ``a`` (``gtsam.Pose2.inverse``)."""
    a = _as(a, 3, "pose a")
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.empty(a.shape)
    out[..., 0] = -c * a[..., 0] - s * a[..., 1]
    out[..., 1] = s * a[..., 0] - c * a[..., 1]
    out[..., 2] = wrap_angle(-a[..., 2])
    return out


def tail_to_tail(a, b) -> np.ndarray:
    """Tail-to-tail ``(+)((-)a, b)``, eq. (2.8): pose ``b`` in the frame of ``a`` (``between``)."""
    return compound(inverse(a), b)


def compound_point(x, p) -> np.ndarray:
    """``x (+) p``: point ``p`` given in the frame of pose ``x``, in world coordinates.

    Same as ``gtsam.Pose2.transformFrom``.  ``x`` is ``(..., 3)``, ``p`` is ``(..., 2)``.
    """
    x, p = _as(x, 3, "pose x"), _as(p, 2, "point p")
    c, s = np.cos(x[..., 2]), np.sin(x[..., 2])
    out = np.empty(np.broadcast_shapes(x.shape[:-1], p.shape[:-1]) + (2,))
    out[..., 0] = x[..., 0] + c * p[..., 0] - s * p[..., 1]
    out[..., 1] = x[..., 1] + s * p[..., 0] + c * p[..., 1]
    return out


def relative_point(x, m) -> np.ndarray:
    """Tail-to-tail of a point: world point ``m`` in the frame of pose ``x`` (eq. 2.25).

    This is the dissertation's perception model ``h`` for one landmark, and the same as
    ``gtsam.Pose2.transformTo``.  ``x`` is ``(..., 3)``, ``m`` is ``(..., 2)``.
    """
    x, m = _as(x, 3, "pose x"), _as(m, 2, "point m")
    c, s = np.cos(x[..., 2]), np.sin(x[..., 2])
    dx, dy = m[..., 0] - x[..., 0], m[..., 1] - x[..., 1]
    out = np.empty(np.broadcast_shapes(x.shape[:-1], m.shape[:-1]) + (2,))
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy
    return out


# ---------------------------------------------------------------------------- Jacobians


def compound_jacobians(a, b) -> tuple[np.ndarray, np.ndarray]:
    """``(grad1(+), grad2(+))`` of ``a (+) b``: derivatives with respect to ``a`` and to ``b``.

    Each has shape ``(..., 3, 3)``.
    """
    a, b = _as(a, 3, "pose a"), _as(b, 3, "pose b")
    if a.ndim == b.ndim == 1:
        c, s = math.cos(a[2]), math.sin(a[2])
        J_a = np.array(
            [[1.0, 0.0, -s * b[0] - c * b[1]], [0.0, 1.0, c * b[0] - s * b[1]], [0.0, 0.0, 1.0]]
        )
        return J_a, np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    shape = np.broadcast_shapes(a.shape, b.shape)[:-1]
    J_a = np.zeros(shape + (3, 3))
    J_a[..., 0, 0] = J_a[..., 1, 1] = J_a[..., 2, 2] = 1.0
    J_a[..., 0, 2] = -s * b[..., 0] - c * b[..., 1]
    J_a[..., 1, 2] = c * b[..., 0] - s * b[..., 1]
    J_b = np.zeros(shape + (3, 3))
    J_b[..., :2, :2] = rotation(a[..., 2])
    J_b[..., 2, 2] = 1.0
    return J_a, J_b


_Z1 = (0.0, 0.0, 1.0)  # the heading row of both Jacobians of compounding


def compound_linearization(a, b) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(a (+) b, grad1(+), grad2(+))`` in one pass: :func:`compound` and
    :func:`compound_jacobians` (the EKF's prediction needs both: eqs. 2.21-2.22)."""
    a, b = _as(a, 3, "pose a"), _as(b, 3, "pose b")
    if a.ndim == b.ndim == 1:  # one pose each: Python floats, the filter's hot path
        (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
        c, s = math.cos(a2), math.sin(a2)
        mean = np.array([a0 + c * b0 - s * b1, a1 + s * b0 + c * b1, float(wrap_angle(a2 + b2))])
        J_a = np.array(((1.0, 0.0, -s * b0 - c * b1), (0.0, 1.0, c * b0 - s * b1), _Z1))
        J_b = np.array(((c, -s, 0.0), (s, c, 0.0), _Z1))
        return mean, J_a, J_b
    return (compound(a, b), *compound_jacobians(a, b))


def inverse_jacobian(a) -> np.ndarray:
    """``grad(-)``: derivative of ``(-) a`` with respect to ``a``, shape ``(..., 3, 3)``."""
    a = _as(a, 3, "pose a")
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    J = np.zeros(a.shape[:-1] + (3, 3))
    J[..., 0, 0], J[..., 0, 1], J[..., 0, 2] = -c, -s, s * a[..., 0] - c * a[..., 1]
    J[..., 1, 0], J[..., 1, 1], J[..., 1, 2] = s, -c, c * a[..., 0] + s * a[..., 1]
    J[..., 2, 2] = -1.0
    return J


def tail_to_tail_jacobians(a, b) -> tuple[np.ndarray, np.ndarray]:
    """Derivatives of ``(+)((-)a, b)`` with respect to ``a`` and ``b`` (the chain of eq. 2.10).

    ``J_a = grad1(+)((-)a, b) @ grad(-)(a)`` and ``J_b = grad2(+)((-)a, b)``.
    """
    inv_a = inverse(a)
    J1, J2 = compound_jacobians(inv_a, b)
    return J1 @ inverse_jacobian(a), J2


def compound_point_jacobians(x, p) -> tuple[np.ndarray, np.ndarray]:
    """Derivatives of ``x (+) p`` w.r.t. the pose ``(..., 2, 3)`` and the point ``(..., 2, 2)``."""
    x, p = _as(x, 3, "pose x"), _as(p, 2, "point p")
    c, s = np.cos(x[..., 2]), np.sin(x[..., 2])
    shape = np.broadcast_shapes(x.shape[:-1], p.shape[:-1])
    J_x = np.zeros(shape + (2, 3))
    J_x[..., 0, 0] = J_x[..., 1, 1] = 1.0
    J_x[..., 0, 2] = -s * p[..., 0] - c * p[..., 1]
    J_x[..., 1, 2] = c * p[..., 0] - s * p[..., 1]
    J_p = np.broadcast_to(rotation(x[..., 2]), shape + (2, 2)).copy()
    return J_x, J_p


def relative_point_jacobians(x, m) -> tuple[np.ndarray, np.ndarray]:
    """Derivatives of ``m`` seen from ``x``, w.r.t. pose ``(..., 2, 3)`` and ``m`` ``(..., 2, 2)``.

    These are the blocks of the dissertation's ``grad h`` in (2.24) for one landmark.
    """
    return relative_point_linearization(x, m)[1:]


def relative_point_linearization(x, m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(z, J_x, J_m)``: :func:`relative_point` and :func:`relative_point_jacobians` in one
    pass (the EKF's update needs both: eqs. 2.23-2.25).  ``x`` ``(..., 3)``, ``m`` ``(..., 2)``;
    ``z`` ``(..., 2)``, ``J_x = [-R^T, [z_y, -z_x]^T]`` ``(..., 2, 3)``, ``J_m = R^T``
    ``(..., 2, 2)``."""
    x, m = _as(x, 3, "pose x"), _as(m, 2, "point m")
    if x.ndim == 1:  # one pose (the filter's hot path): scalar trigonometry
        c, s = math.cos(x[2]), math.sin(x[2])
    else:
        c, s = np.cos(x[..., 2]), np.sin(x[..., 2])
    dx, dy = m[..., 0] - x[..., 0], m[..., 1] - x[..., 1]
    shape = dx.shape  # x and m broadcast
    z = np.empty(shape + (2,))
    z[..., 0] = c * dx + s * dy
    z[..., 1] = -s * dx + c * dy
    J_x = np.empty(shape + (2, 3))
    J_x[..., 0, 0], J_x[..., 0, 1], J_x[..., 0, 2] = -c, -s, z[..., 1]
    J_x[..., 1, 0], J_x[..., 1, 1], J_x[..., 1, 2] = s, -c, -z[..., 0]
    J_m = np.empty(shape + (2, 2))
    J_m[..., 0, 0], J_m[..., 0, 1], J_m[..., 1, 0], J_m[..., 1, 1] = c, s, -s, c
    return z, J_x, J_m


# ------------------------------------------------------------------------ relationships


@dataclass(frozen=True)
class Relationship:
    """A spatial relationship as a function of its stacked inputs, for propagation.

    ``function(*inputs)`` and ``jacobians(*inputs)`` take one array per input;
    ``input_dims`` gives their sizes; ``output_angles`` and ``input_angles`` index the
    components that are angles (averaged on the circle, residuals wrapped).
    """

    name: str
    function: Callable[..., np.ndarray]
    jacobians: Callable[..., tuple[np.ndarray, ...]]
    input_dims: tuple[int, ...]
    output_dim: int
    output_angles: tuple[int, ...]
    input_angles: tuple[int, ...]

    @property
    def input_dim(self) -> int:
        return sum(self.input_dims)

    def split(self, stacked: np.ndarray) -> list[np.ndarray]:
        """Cut a stacked input ``(..., input_dim)`` into the per-argument arrays."""
        out, start = [], 0
        for d in self.input_dims:  # views, as np.split gives, at a tenth of its cost
            out.append(stacked[..., start : start + d])
            start += d
        return out

    def __call__(self, stacked) -> np.ndarray:
        return self.function(*self.split(np.asarray(stacked, dtype=float)))

    def jacobian(self, stacked) -> np.ndarray:
        """Jacobian with respect to the stacked input, shape ``(..., output_dim, input_dim)``."""
        return np.concatenate(self.jacobians(*self.split(np.asarray(stacked, dtype=float))), -1)


COMPOUND = Relationship("compound", compound, compound_jacobians, (3, 3), 3, (2,), (2, 5))
INVERSE = Relationship("inverse", inverse, lambda a: (inverse_jacobian(a),), (3,), 3, (2,), (2,))
TAIL_TO_TAIL = Relationship(
    "tail_to_tail", tail_to_tail, tail_to_tail_jacobians, (3, 3), 3, (2,), (2, 5)
)
COMPOUND_POINT = Relationship(
    "compound_point", compound_point, compound_point_jacobians, (3, 2), 2, (), (2,)
)
RELATIVE_POINT = Relationship(
    "relative_point", relative_point, relative_point_jacobians, (3, 2), 2, (), (2,)
)
RELATIONSHIPS = {
    r.name: r for r in (COMPOUND, INVERSE, TAIL_TO_TAIL, COMPOUND_POINT, RELATIVE_POINT)
}
