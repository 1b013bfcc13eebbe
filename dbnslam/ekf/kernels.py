"""The EKF's stages compiled (numba): the same equations as :mod:`dbnslam.ekf.stages`, in loops.

This module is the compiled engine's arithmetic, nothing else: :mod:`dbnslam.ekf.compiled`
decides which step runs here, reads the linearization points of the variants
(:mod:`dbnslam.ekf.linearization`) and keeps the records.  The readable stages are the
definition; every kernel is tested equal to them to 1e-10 (tests/test_compiled_ekf.py).

Three kernels change an :class:`~dbnslam.ekf.state.EKFState`'s mean ``x`` ``(n,)`` and
covariance ``P`` ``(n, n)`` in place:

:func:`predict`
    eqs. 2.20-2.22: ``x_r <- x_r (+) u``, ``P_rr <- F P_rr F^T + G Q G^T``, ``P_rm <- F P_rm``.
:func:`update`
    eqs. 2.23-2.29 for ``p`` sightings: ``grad h`` on its non-zero columns, ``S = L L^T``,
    ``V = P grad h^T L^-T``, ``x <- x + V L^-1 nu``, ``P <- P - V V^T`` (one triangle computed,
    mirrored: exactly symmetric).  Options: ``grad h`` at given points (ideal, FEJ), projected
    on a nullspace (OC), iterated (Bell & Cathey), or the right-invariant group step and
    transport (:mod:`dbnslam.ekf.invariant`).
:func:`initialize`
    eqs. 2.16-2.19 for one landmark whose two rows the state has just reserved.

Sensors are numbered by :attr:`dbnslam.models.Sensor.kernel` (:data:`RELATIVE_POSITION`,
:data:`RANGE_BEARING`, :data:`RANGE`, :data:`BEARING`); a sensor without a number (one
registered from outside) runs on the readable stages.

One module on purpose: numba's cache checks the stamp of the file a kernel is defined in, not
of the files its callees are in, so a kernel split from its helpers could be read stale from
the cache after an edit of the helpers.

Compiled once per machine into numba's on-disk cache (:func:`cache_directory`: the
environment variable ``DBNSLAM_KERNEL_CACHE`` moves it, ``off`` disables it).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numba
import numpy as np

__all__ = [
    "BEARING",
    "RANGE",
    "RANGE_BEARING",
    "RELATIVE_POSITION",
    "cache_directory",
    "finite",
    "initialize",
    "predict",
    "update",
]

#: The measurement models the kernels know (:attr:`dbnslam.models.Sensor.kernel`).
RELATIVE_POSITION, RANGE_BEARING, RANGE, BEARING = 0, 1, 2, 3

#: :func:`update`'s outcomes: done, or left the state untouched because ...
OK, UNDEFINED, NOT_FINITE, NOT_POSITIVE = 0, 1, 2, 3

_ENV = "DBNSLAM_KERNEL_CACHE"


def cache_directory() -> Path | None:
    """Where the compiled kernels are kept: ``$DBNSLAM_KERNEL_CACHE`` if set (``off``: nowhere,
    compiled again in every process), else ``$XDG_CACHE_HOME/dbnslam/kernels`` (default
    ``~/.cache/dbnslam/kernels``)."""
    given = os.environ.get(_ENV)
    if given is not None:
        return None if given.strip().lower() in ("off", "0", "no", "") else Path(given)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "dbnslam" / "kernels"


_CACHE = cache_directory()


def _compiled(fn):
    """``numba.njit`` with the cache at :func:`cache_directory` (numba's own setting is left as
    the user had it: the directory is read once, when the cache is attached)."""
    if _CACHE is None:
        return numba.njit(cache=False, nogil=True)(fn)
    saved = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(_CACHE)
    try:
        return numba.njit(cache=True, nogil=True)(fn)
    finally:
        numba.config.CACHE_DIR = saved


# ------------------------------------------------------------------------------ scalars


@_compiled
def _wrap(t):
    """:func:`dbnslam.spatial.wrap_angle` of one angle: to (-pi, pi]."""
    if not math.isfinite(t):
        return math.nan
    if not -math.pi < t <= math.pi:
        t -= 2.0 * math.pi * math.ceil((t - math.pi) / (2.0 * math.pi))
        if t > math.pi:
            t -= 2.0 * math.pi
        elif t <= -math.pi:
            t += 2.0 * math.pi
    return t


@_compiled
def _angle_of(kind):
    """The component of ``kind``'s measurement that is an angle, -1 for none."""
    if kind == RANGE_BEARING or kind == BEARING:
        return 0
    return -1


@_compiled
def _dimension(kind):
    return 1 if kind == RANGE or kind == BEARING else 2


# --------------------------------------------------------------------- measurement models


@_compiled
def _measure(kind, x0, x1, x2, m0, m1, z):
    """``h(x, m)`` into ``z`` (eq. 2.25 and the other sensors' models)."""
    c, s = math.cos(x2), math.sin(x2)
    dx, dy = m0 - x0, m1 - x1
    qx, qy = c * dx + s * dy, -s * dx + c * dy
    if kind == RELATIVE_POSITION:
        z[0], z[1] = qx, qy
    elif kind == RANGE_BEARING:
        z[0], z[1] = math.atan2(qy, qx), math.hypot(qx, qy)
    elif kind == RANGE:
        z[0] = math.hypot(dx, dy)
    else:
        z[0] = math.atan2(qy, qx)


@_compiled
def _jacobian(kind, x0, x1, x2, m0, m1, H):
    """``[H_x, H_m]`` ``(d, 5)`` of ``h`` at ``(x, m)``; False where it is undefined (a
    landmark at the robot, for every sensor but the relative position)."""
    c, s = math.cos(x2), math.sin(x2)
    dx, dy = m0 - x0, m1 - x1
    qx, qy = c * dx + s * dy, -s * dx + c * dy
    # d q / d[x, m]: [[-c, -s, qy, c, s], [s, -c, -qx, -s, c]]
    Q0 = (-c, -s, qy, c, s)
    Q1 = (s, -c, -qx, -s, c)
    if kind == RELATIVE_POSITION:
        for j in range(5):
            H[0, j], H[1, j] = Q0[j], Q1[j]
        return True
    if kind == RANGE:
        r = math.hypot(dx, dy)
        if r == 0.0:
            return False
        H[0, 0], H[0, 1], H[0, 2], H[0, 3], H[0, 4] = -dx / r, -dy / r, 0.0, dx / r, dy / r
        return True
    r2 = qx * qx + qy * qy
    if r2 == 0.0:
        return False
    b0, b1 = -qy / r2, qx / r2  # d bearing / d q
    for j in range(5):
        H[0, j] = b0 * Q0[j] + b1 * Q1[j]
    if kind == RANGE_BEARING:
        r = math.sqrt(r2)
        for j in range(5):
            H[1, j] = (qx / r) * Q0[j] + (qy / r) * Q1[j]
    return True


@_compiled
def _inverse(kind, x0, x1, x2, z, G_x, G_z, mean):
    """``g(x, z)`` into ``mean`` (eq. 2.18) and its Jacobians ``G_x`` ``(2, 3)``, ``G_z``
    ``(2, 2)`` (2.19), for the sensors one sighting places."""
    c, s = math.cos(x2), math.sin(x2)
    if kind == RANGE_BEARING:
        b, r = z[0], z[1]
        q0, q1 = r * math.cos(b), r * math.sin(b)
        L = ((-r * math.sin(b), math.cos(b)), (r * math.cos(b), math.sin(b)))  # dq / dz
    else:
        q0, q1 = z[0], z[1]
        L = ((1.0, 0.0), (0.0, 1.0))
    mean[0], mean[1] = x0 + c * q0 - s * q1, x1 + s * q0 + c * q1
    G_x[0, 0], G_x[0, 1], G_x[0, 2] = 1.0, 0.0, -s * q0 - c * q1
    G_x[1, 0], G_x[1, 1], G_x[1, 2] = 0.0, 1.0, c * q0 - s * q1
    Rot = ((c, -s), (s, c))
    for i in range(2):
        for j in range(2):
            G_z[i, j] = Rot[i][0] * L[0][j] + Rot[i][1] * L[1][j]


# ------------------------------------------------------------------------------ predict


@_compiled
def predict(xb, Pb, n, u, Q, F, G, given):
    """Eqs. 2.20-2.22 in place on the state of size ``n`` held in the buffers ``xb``, ``Pb``
    (:class:`~dbnslam.ekf.state.EKFState`'s); ``F``, ``G`` ``(3, 3)`` are used when ``given``
    (the variants' points), else filled with ``grad1(+)``, ``grad2(+)`` at ``(x_r, u)``."""
    x, P = xb[:n], Pb[:n, :n]
    c, s = math.cos(x[2]), math.sin(x[2])
    if not given:
        F[:] = 0.0
        F[0, 0] = F[1, 1] = F[2, 2] = 1.0
        F[0, 2], F[1, 2] = -s * u[0] - c * u[1], c * u[0] - s * u[1]
        G[:] = 0.0
        G[0, 0], G[0, 1], G[1, 0], G[1, 1], G[2, 2] = c, -s, s, c, 1.0
    x0 = x[0] + c * u[0] - s * u[1]
    x1 = x[1] + s * u[0] + c * u[1]
    x[0], x[1], x[2] = x0, x1, _wrap(x[2] + u[2])
    A = F @ P[0:3, 0:3].copy() @ F.T + G @ Q @ G.T  # (2.22)
    for j in range(3, n):  # P_rm <- F P_rm, and its transpose
        a0, a1, a2 = P[0, j], P[1, j], P[2, j]
        for i in range(3):
            v = F[i, 0] * a0 + F[i, 1] * a1 + F[i, 2] * a2
            P[i, j] = v
            P[j, i] = v
    for i in range(3):
        for j in range(3):
            P[i, j] = 0.5 * (A[i, j] + A[j, i])


# ------------------------------------------------------------------------------ update


@_compiled
def _inverse_3x3(A):
    """``A^-1`` of a ``(3, 3)`` matrix by its adjugate (``N^T N`` of the OC-EKF: positive
    definite, well scaled)."""
    out = np.empty((3, 3))
    out[0, 0] = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    out[0, 1] = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    out[0, 2] = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    out[1, 0] = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    out[1, 1] = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    out[1, 2] = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    out[2, 0] = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    out[2, 1] = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    out[2, 2] = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    det = A[0, 0] * out[0, 0] + A[0, 1] * out[1, 0] + A[0, 2] * out[2, 0]
    return out / det


@_compiled
def _columns(starts):
    """The non-zero columns of ``grad h``: the robot, then each landmark's two rows once (in
    order of appearance), and each sighting's landmark column within them."""
    p = starts.shape[0]
    where = np.empty(p, dtype=np.int64)
    unique = np.empty(p, dtype=np.int64)
    u = 0
    for i in range(p):
        found = -1
        for k in range(u):
            if unique[k] == starts[i]:
                found = k
                break
        if found < 0:
            unique[u] = starts[i]
            found = u
            u += 1
        where[i] = found
    cols = np.empty(3 + 2 * u, dtype=np.int64)
    cols[0], cols[1], cols[2] = 0, 1, 2
    for k in range(u):
        cols[3 + 2 * k], cols[4 + 2 * k] = unique[k], unique[k] + 1
    return cols, where


@_compiled
def _gain(x, P, kind, z, R, starts, cols, where, at_pose, at_m, use_at, N, use_N):
    """One linearization of the update at mean ``x`` (eqs. 2.23-2.24): ``(status, z_hat
    (p, d), H (dp, c), nu (dp,), S (dp, dp), W = P grad h^T (n, dp), L_inv)``."""
    n, p, d = x.shape[0], starts.shape[0], _dimension(kind)
    c, m = cols.shape[0], d * starts.shape[0]
    angle = _angle_of(kind)
    z_hat = np.empty((p, d))
    H = np.zeros((m, c))
    nu = np.empty(m)
    Hi = np.empty((d, 5))
    for i in range(p):
        r0 = starts[i]
        _measure(kind, x[0], x[1], x[2], x[r0], x[r0 + 1], z_hat[i])
        if use_at:
            ok = _jacobian(kind, at_pose[0], at_pose[1], at_pose[2], at_m[i, 0], at_m[i, 1], Hi)
        else:
            ok = _jacobian(kind, x[0], x[1], x[2], x[r0], x[r0 + 1], Hi)
        if not ok:
            return UNDEFINED, z_hat, H, nu, H, H, H
        if use_N:  # H <- H - H N (N^T N)^-1 N^T (the OC-EKF)
            Ni = N[i]
            Hi = Hi - Hi @ Ni @ _inverse_3x3(Ni.T @ Ni) @ Ni.T
        for a in range(d):
            row = d * i + a
            for j in range(3):
                H[row, j] = Hi[a, j]
            H[row, 3 + 2 * where[i]] = Hi[a, 3]
            H[row, 4 + 2 * where[i]] = Hi[a, 4]
            e = z[i, a] - z_hat[i, a]  # (2.23), measured - predicted
            nu[row] = _wrap(e) if a == angle else e
    # a row of grad h has five non-zeros: the robot's three and its landmark's two columns
    state_col = np.empty((p, 5), dtype=np.int64)
    for i in range(p):
        state_col[i, 0], state_col[i, 1], state_col[i, 2] = 0, 1, 2
        state_col[i, 3], state_col[i, 4] = starts[i], starts[i] + 1
    W = np.zeros((n, m))  # P grad h^T
    for r in range(n):
        for i in range(p):
            for a in range(d):
                row, t = d * i + a, 0.0
                for j in range(5):
                    h = H[row, j] if j < 3 else H[row, 3 + 2 * where[i] + j - 3]
                    t += P[r, state_col[i, j]] * h
                W[r, row] = t
    S = np.zeros((m, m))  # grad h P grad h^T
    for i in range(p):
        for a in range(d):
            row = d * i + a
            for b in range(m):
                t = 0.0
                for j in range(5):
                    h = H[row, j] if j < 3 else H[row, 3 + 2 * where[i] + j - 3]
                    t += h * W[state_col[i, j], b]
                S[row, b] = t
    for i in range(p):  # + R_i on measurement i's block (2.24)
        for a in range(d):
            for b in range(d):
                S[d * i + a, d * i + b] += R[i, a, b]
    S = 0.5 * (S + S.T)
    if not (np.all(np.isfinite(nu)) and np.all(np.isfinite(S))):
        return NOT_FINITE, z_hat, H, nu, S, W, S
    L = np.zeros((m, m))  # S = L L^T
    for j in range(m):
        t = S[j, j]
        for k in range(j):
            t -= L[j, k] * L[j, k]
        if not t > 0.0:
            return NOT_POSITIVE, z_hat, H, nu, S, W, S
        L[j, j] = math.sqrt(t)
        for i in range(j + 1, m):
            t = S[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / L[j, j]
    L_inv = np.zeros((m, m))  # L^-1 by forward substitution
    for j in range(m):
        L_inv[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, m):
            t = 0.0
            for k in range(j, i):
                t -= L[i, k] * L_inv[k, j]
            L_inv[i, j] = t / L[i, i]
    return OK, z_hat, H, nu, S, W, L_inv


@_compiled
def _lower_times(L_inv, v):
    """``L_inv @ v`` for a lower-triangular ``L_inv``."""
    m = v.shape[0]
    out = np.zeros(m)
    for i in range(m):
        t = 0.0
        for k in range(i + 1):
            t += L_inv[i, k] * v[k]
        out[i] = t
    return out


@_compiled
def _iterate(x, P, kind, z, R, starts, cols, where, W, L_inv, y, iterations, tol):
    """Bell & Cathey's iterated update (:func:`dbnslam.ekf.stages._update`): the last iterate
    and the ``W``, ``L_inv`` there, or a status other than OK where a linearization fails."""
    prior = x.copy()
    iterate = prior + W @ (L_inv.T @ y)
    empty = np.zeros((0, 2))
    noN = np.zeros((0, 5, 3))
    for _ in range(iterations - 1):
        iterate[2] = _wrap(iterate[2])
        status, _, H, nu_i, _, W, L_inv = _gain(
            iterate, P, kind, z, R, starts, cols, where, prior, empty, False, noN, False
        )
        if status != OK:
            return status, iterate, W, L_inv
        delta = prior[cols] - iterate[cols]  # x - x_i
        delta[2] = _wrap(delta[2])
        new = prior + W @ (L_inv.T @ _lower_times(L_inv, nu_i - H @ delta))
        step = 0.0
        for r in range(x.shape[0]):
            e = new[r] - iterate[r]
            if r == 2:
                e = _wrap(e)
            step = max(step, abs(e))
        iterate = new
        if step < tol:
            break
    return OK, iterate, W, L_inv


@_compiled
def _group_step(x, correction, heading):
    """The right-invariant EKF's mean ``exp(T(x) correction) X(x)`` into ``x`` and the heading
    column ``c`` of the transport (:func:`dbnslam.ekf.invariant._group_step`); ``heading`` ``(n,)``
    marks the first rows of the blocks that hold a pose clone's ``[heading, 0]``."""
    n = x.shape[0]
    omega = correction[2]
    co, so = math.cos(omega), math.sin(omega)
    if abs(omega) < 1e-6:
        vs, vc = 1.0 - omega**2 / 6.0, omega / 2.0 - omega**3 / 24.0
    else:
        vs, vc = so / omega, (1.0 - co) / omega
    c = np.zeros(n)
    prior_heading = x[2]
    r = 0
    while r < n:
        if r == 2:
            r = 3
            continue
        if r >= 3 and heading[r]:  # an angle beside a zero: moved by its own correction
            x[r] = _wrap(x[r] + correction[r])
            r += 2
            continue
        b0, b1 = x[r], x[r + 1]
        v0 = correction[r] + omega * b1  # xi = T(x_minus) d: d - omega J b
        v1 = correction[r + 1] - omega * b0
        a0 = co * b0 - so * b1 + vs * v0 - vc * v1
        a1 = so * b0 + co * b1 + vc * v0 + vs * v1
        x[r], x[r + 1] = a0, a1
        c[r], c[r + 1] = -(a1 - b1), a0 - b0
        r += 2
    x[2] = _wrap(prior_heading + omega)
    return c


@_compiled
def update(
    xb, Pb, n, kind, z, R, starts, at_pose, at_m, use_at, N, use_N, iterations, tol,
    invariant, heading, d2,
):  # fmt: skip
    """Eqs. 2.23-2.29 in place for sightings ``z`` ``(p, d)`` with ``R`` ``(p, d, d)`` of the
    landmarks at state rows ``starts`` ``(p,)``; returns ``(status, nis)`` and fills ``d2``
    ``(p,)`` with each sighting's own squared distance (from ``S``'s blocks).

    ``use_at``: ``grad h`` at ``at_pose`` ``(3,)``, ``at_m`` ``(p, 2)``; ``use_N``: projected on
    the nullspaces ``N`` ``(p, 5, 3)``; ``iterations > 1``: iterated; ``invariant``: the
    right-invariant group step and transport (``heading`` ``(n,)``: rows of heading clones).
    A status other than :data:`OK` leaves the state untouched (the caller runs the readable
    stage, which raises the error it names).  ``xb``, ``Pb``: the state's buffers, ``n`` its
    size (as :func:`predict`)."""
    x, P = xb[:n], Pb[:n, :n]
    cols, where = _columns(starts)
    status, z_hat, H, nu, S, W, L_inv = _gain(
        x, P, kind, z, R, starts, cols, where, at_pose, at_m, use_at, N, use_N
    )
    if status != OK:
        return status, math.nan
    y = _lower_times(L_inv, nu)
    nis = 0.0
    for a in range(y.shape[0]):
        nis += y[a] * y[a]
    d = _dimension(kind)
    for i in range(starts.shape[0]):  # individual compatibility
        j = d * i
        if d == 1:
            d2[i] = nu[j] ** 2 / S[j, j]
        else:
            a, b, cc = S[j, j], S[j, j + 1], S[j + 1, j + 1]
            e0, e1 = nu[j], nu[j + 1]
            d2[i] = (cc * e0 * e0 - 2 * b * e0 * e1 + a * e1 * e1) / (a * cc - b * b)
    if iterations > 1:
        status, iterate, W, L_inv = _iterate(
            x, P, kind, z, R, starts, cols, where, W, L_inv, y, iterations, tol
        )
        if status != OK:
            return status, math.nan
        x[:] = iterate
    V = W @ L_inv.T  # (2.28): P - V V^T
    if invariant:
        correction = V @ (L_inv @ nu)  # K nu, (2.29)
        theta = P[:, 2] - V @ V[2]  # the heading column of P - V V^T
        c = _group_step(x, correction, heading)
        s = theta + 0.5 * theta[2] * c
        VVt = V @ V.T
        for i in range(n):
            for j in range(i, n):
                t = P[i, j] - VVt[i, j] + c[i] * s[j] + s[i] * c[j]
                P[i, j] = t
                P[j, i] = t
        return OK, nis
    if iterations <= 1:
        x += V @ y  # (2.27): K nu = V L^-1 nu
    x[2] = _wrap(x[2])
    VVt = V @ V.T  # BLAS; its upper triangle is mirrored: P stays exactly symmetric
    for i in range(n):
        for j in range(i, n):
            t = P[i, j] - VVt[i, j]
            P[i, j] = t
            P[j, i] = t
    return OK, nis


@_compiled
def finite(xb, Pb, n):
    """Whether the mean and the robot's covariance rows of the state of size ``n`` are finite
    (the sum's test, as :meth:`Filter._check_finite <dbnslam.ekf.Filter._check_finite>` makes
    it first)."""
    t = 0.0
    for i in range(n):
        t += xb[i] + Pb[0, i] + Pb[1, i] + Pb[2, i]
    return math.isfinite(t)


# -------------------------------------------------------------------------- initialize


@_compiled
def initialize(xb, Pb, start, kind, z, R, at_pose, at_z, use_at):
    """Eqs. 2.16-2.19 in place for one landmark seen as ``z`` ``(2,)`` with ``R`` ``(2, 2)``,
    whose rows ``start``, ``start + 1`` the state has just reserved (zero); the Jacobians at
    ``(at_pose, at_z)`` when ``use_at`` (the ideal EKF).  Returns the landmark's mean.
    ``xb``, ``Pb``: the state's buffers (as :func:`predict`)."""
    x, P = xb, Pb
    mean = np.empty(2)
    G_x, G_z = np.empty((2, 3)), np.empty((2, 2))
    _inverse(kind, x[0], x[1], x[2], z, G_x, G_z, mean)  # (2.18)
    if use_at:
        ignored = np.empty(2)
        _inverse(kind, at_pose[0], at_pose[1], at_pose[2], at_z, G_x, G_z, ignored)
    P_rr = P[0:3, 0:3].copy()
    A = G_x @ P_rr @ G_x.T + G_z @ R @ G_z.T  # (2.19), diagonal block
    for j in range(start):  # (2.19), against the robot and every landmark
        a0, a1, a2 = P[0, j], P[1, j], P[2, j]
        for i in range(2):
            v = G_x[i, 0] * a0 + G_x[i, 1] * a1 + G_x[i, 2] * a2
            P[start + i, j] = v
            P[j, start + i] = v
    for i in range(2):
        for j in range(2):
            P[start + i, start + j] = 0.5 * (A[i, j] + A[j, i])
    x[start], x[start + 1] = mean[0], mean[1]
    return mean
