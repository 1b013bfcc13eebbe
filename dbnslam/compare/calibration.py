"""Noise calibration from the smoother: which standard deviation of the model the data support.

At the batch optimum each factor's residual, whitened by the standard deviations the model
claims, has an expected square per component of one minus its leverage (the share of it the fit
absorbs).  Per factor class and component - odometry ``dx``, ``dy``, ``dtheta``; each sensor
component - the ratio of the observed sum of squares to that expected sum is the square of the
factor by which the data say the model's standard deviation should be multiplied::

    scale_c^2 = sum_i w_ic^2 / sum_i (1 - lev_ic),      w_i = (residual_i) / sigma_i

with ``residual`` the DBN's own (odometry: ``(-)x_k-1 (+) x_k - u_k``, heading wrapped; a
sighting: ``z - h(x_k, m)``, bearing wrapped) and ``lev_ic`` the ``c``-th diagonal entry of
``W_i A_i Sigma A_i^T W_i`` (``A_i`` its Jacobian in global coordinates, ``W_i =
diag(1/sigma_i)``, ``Sigma`` the joint marginal of the factor's variables).  A correct model
gives ``scale`` 1.  The 95 % interval takes the sum of squares as ``scale^2`` times a
chi-square with ``sum (1 - lev)`` degrees of freedom (exact for a linear model with independent
components; checked for its coverage on simulated worlds in the test suite).

The leverages are exact (GTSAM's joint marginal of each factor's pair of variables,
:func:`dbnslam.graph.leverage.pair_marginals`) up to :data:`EXACT_LIMIT` factors, and beyond it a
stochastic trace estimate per class and component (Hutchinson: random signs ``v`` on every
whitened component, ``v^T W A Sigma A^T W v`` by two back-substitutions through GTSAM's
elimination, :class:`~dbnslam.graph.leverage.CovarianceSolver`), whose standard error is in the
table (``leverage_se``) and widens the interval.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from .. import graph, models
from ..datasets import UNKNOWN, Dataset
from ..graph.factors import L, X
from ..graph.leverage import CovarianceSolver, pair_marginals
from ..numerics import wrapped_difference
from ..spatial import tail_to_tail, tail_to_tail_jacobians
from .builtins import CompareError, run_builtins

__all__ = ["EXACT_LIMIT", "PROBE_VECTORS", "calibrate", "calibrated"]

#: Up to this many factors, every leverage is GTSAM's exact joint marginal (about 1.5 ms
#: each); beyond, the stochastic trace estimate (3500 factors: 0.6 s against 5.2 s).
EXACT_LIMIT = 600
#: The most batch solves of the iteration, and the relative change of every scale that ends it.
MAX_ITERATIONS = 5
TOLERANCE = 0.01
#: The over-relaxation of each iteration's step in log scale (the plain iteration, 1, closes
#: about 55 % of the remaining gap per solve on the loop world with a 2x planted odometry sigma).
RELAXATION = 1.8
#: Random-sign probes of the stochastic trace estimate beyond :data:`EXACT_LIMIT`.
PROBE_VECTORS = 32
ODOMETRY_COMPONENTS = ("dx [m]", "dy [m]", "dtheta [rad]")


def _odometry_terms(data: Dataset, poses: np.ndarray):
    """Whitened DBN residuals ``(K, 3)`` of the odometry and their Jacobians w.r.t. ``x_k-1``
    and ``x_k`` ``(K, 3, 3)`` each, whitened by the model's standard deviations ``(K, 3)``."""
    sigma = np.sqrt(np.diagonal(data.odometry_cov, axis1=1, axis2=2))
    rel = tail_to_tail(poses[:-1], poses[1:])
    v = wrapped_difference(rel, data.odometry)
    Ja, Jb = tail_to_tail_jacobians(poses[:-1], poses[1:])
    return v / sigma, Ja / sigma[..., None], Jb / sigma[..., None], sigma


def _sensor_terms(data: Dataset, poses, landmarks: dict, labels):
    """The same for every sighting used: rows ``(M',)``, whitened residuals ``(M', d)``,
    Jacobians w.r.t. the pose ``(M', d, 3)`` and the landmark ``(M', d, 2)``, sigmas."""
    sensor = models.sensor_model(data.sensor)
    rows = np.flatnonzero((labels != UNKNOWN) & np.isin(labels, list(landmarks)))
    steps = data.measurement_step[rows]
    m = np.array([landmarks[int(j)] for j in labels[rows]]).reshape(-1, 2)
    x = poses[steps]
    z_hat, Hx, Hm = sensor.linearize(x, m)
    sigma = np.sqrt(np.diagonal(data.measurement_cov[rows], axis1=1, axis2=2))
    w = sensor.residual(data.measurement_value[rows], z_hat) / sigma
    return rows, w, Hx / sigma[..., None], Hm / sigma[..., None], sigma


def calibrate(
    data: Dataset,
    *,
    association=None,
    result=None,
    iterations: int = MAX_ITERATIONS,
    solve_iterations: int | None = None,
    exact_limit: int = EXACT_LIMIT,
    probes: int = PROBE_VECTORS,
    seed: int = 0,
) -> pd.DataFrame:
    """The noise calibration of ``data`` (module docstring): one row per factor class and
    component with ``factor`` (``odometry`` / the sensor), ``component``, ``sigma`` (the model's
    median standard deviation), ``scale`` (what the data say it should be multiplied by),
    ``lo`` / ``hi`` (95 %), ``count`` (residuals), ``dof`` (``sum (1 - lev)``), ``leverage``
    (``"exact"`` / ``"stochastic"``), ``leverage_se``, ``iterations`` and ``converged`` (the
    last solve changed no scale by more than :data:`TOLERANCE`; a component that keeps growing
    is one the model does not describe: its residuals take whatever noise they are given).

    A model that is wrong moves the optimum the residuals are read at (too loose an odometry
    lets the fit bend it), so the scales are found by iterating (variance-component estimation,
    Helmert/Förstner): re-solve batch with the covariances scaled so far, re-read the residuals,
    until every scale changes by less than :data:`TOLERANCE` (relative) or after ``iterations``
    solves; ``scale`` and its interval are the product over the iterations.

    ``solve_iterations``: Levenberg-Marquardt iterations of each re-solve (default: to its
    optimum; 1, a step from the previous optimum, sizes the scales nearly as well at a fraction
    of the cost: ``validate`` uses it).

    ``result``: a batch :class:`~dbnslam.graph.SmootherResult` of ``data`` to start from
    (default: batch from the EKF's estimate, as :func:`~dbnslam.compare.compare` runs it);
    ``association``: the landmark of each measurement when the dataset has no ids (default:
    the EKF's)."""
    if result is None:
        runs = run_builtins(["batch"], data, where="calibrate")
        result, association = runs.results["batch"], runs.association
    if getattr(result, "method", None) != "batch" or "marginals" not in result.gtsam:
        raise CompareError("calibrate: needs a batch smoother result with its GTSAM objects")
    applied = None  # the multiplier of each sigma of the model the last solve used
    model = data
    for done in range(1, int(iterations) + 1):
        table = _calibrate_once(model, association, result, exact_limit, probes, seed)
        total = table if applied is None else _chain(applied, table)
        if done == iterations or np.all(np.abs(table["scale"] - 1) < TOLERANCE):
            break
        # over-relaxed: the plain iteration closes about half the remaining (log) gap a solve
        step = table.copy()
        scale = table["scale"].to_numpy()
        # over-relaxed where the step is moderate; a large one (a model far off) taken as it is
        step["scale"] = np.where(np.abs(np.log(scale)) < np.log(2), scale**RELAXATION, scale)
        applied = step if applied is None else _chain(applied, step)
        model = calibrated(data, applied)
        start = (result.pose_mean, dict(zip(result.landmark_ids.tolist(), result.landmark_mean,
                                            strict=True)))  # fmt: skip
        params = None if solve_iterations is None else graph.BatchParams(solve_iterations)
        result = graph.smooth(model, "batch", params=params, initial=start,
                              association=association, pose_marginals=False, progress=False,
                              check=False)  # fmt: skip
    total["sigma"] = _row_sigmas(data, total)
    total["iterations"] = done
    total["converged"] = bool(np.all(np.abs(table["scale"] - 1) < TOLERANCE))
    return total


def _chain(total: pd.DataFrame, step: pd.DataFrame) -> pd.DataFrame:
    """The scales of two iterations multiplied (the interval of the last, scaled)."""
    out = step.copy()
    for col in ("scale", "lo", "hi"):
        out[col] = step[col].to_numpy() * total["scale"].to_numpy()
    return out


def _row_sigmas(data: Dataset, table: pd.DataFrame) -> np.ndarray:
    """The model's median standard deviation of each row's component (the original data's)."""
    sensor = models.sensor_model(data.sensor)
    out = []
    for _, r in table.iterrows():
        if r["factor"] == "odometry":
            c = ODOMETRY_COMPONENTS.index(r["component"])
            out.append(float(np.median(np.sqrt(data.odometry_cov[:, c, c]))))
        else:
            c = list(sensor.components).index(r["component"])
            out.append(float(np.median(np.sqrt(data.measurement_cov[:, c, c]))))
    return np.array(out)


def _calibrate_once(data, association, result, exact_limit, probes, seed) -> pd.DataFrame:
    """One reading of the residuals at ``result``'s optimum (module docstring)."""
    labels = (
        np.asarray(data.measurement_landmark)
        if association is None
        else np.array([-1 if a is None else int(a) for a in association])
    )
    poses = result.pose_mean
    landmarks = dict(zip(result.landmark_ids.tolist(), result.landmark_mean, strict=True))
    w_o, Ja, Jb, sig_o = _odometry_terms(data, poses)
    rows, w_s, Hx, Hm, sig_s = _sensor_terms(data, poses, landmarks, labels)
    n_factors = len(w_o) + len(rows)
    if n_factors <= exact_limit:
        (lev_o, sq_o), (lev_s, sq_s) = _exact_leverage(result, data, Ja, Jb, rows, labels, Hx, Hm)
        se_o, se_s, how = np.zeros(3), np.zeros(w_s.shape[1]), "exact"
    else:
        lev_o, lev_s, se_o, se_s = _stochastic_leverage(
            result, data, Ja, Jb, rows, labels, Hx, Hm, probes, seed
        )
        sq_o, sq_s = np.full(3, np.nan), np.full(w_s.shape[1], np.nan)
        how = "stochastic"
    sensor = models.sensor_model(data.sensor)
    out = []
    for name, w, lev, sq, se, sigma, parts in (
        ("odometry", w_o, lev_o, sq_o, se_o, sig_o, ODOMETRY_COMPONENTS),
        (data.sensor, w_s, lev_s, sq_s, se_s, sig_s, sensor.components),
    ):
        for c, component in enumerate(parts):
            if not len(w):
                continue
            out.append(_row(name, component, w[:, c], lev[c], sq[c], se[c], sigma[:, c], how))
    return pd.DataFrame(out)


def _row(factor, component, w, lev_sum, lev_sq, lev_se, sigma, how) -> dict:
    """One calibration row from whitened residuals ``w``, their summed leverage and (exact
    leverage) the sum of ``(1 - lev)^2``."""
    count = len(w)
    dof = max(count - lev_sum, 1e-9)
    ss = float(np.sum(w**2))
    scale = np.sqrt(ss / dof)
    # The interval: the sum of squares is scale^2 times a chi-square of nu degrees of freedom
    # scaled to its mean dof (Satterthwaite: nu = dof^2 / sum (1 - lev)^2, from the residuals'
    # own variances; nu = dof where only the leverage's sum is known), the leverage's own error
    # added.  (Correlations between residuals of a class shrink the variance further, so the
    # interval errs on the wide side.)
    nu = dof**2 / lev_sq if np.isfinite(lev_sq) and lev_sq > 0 else dof
    lo_dof = max(dof - 2 * lev_se, 1e-9)
    hi_dof = dof + 2 * lev_se
    lo = np.sqrt(ss / dof * nu / stats.chi2.ppf(0.975, nu) * dof / hi_dof)
    hi = np.sqrt(ss / dof * nu / stats.chi2.ppf(0.025, nu) * dof / lo_dof)
    return {
        "factor": factor,
        "component": component,
        "sigma": float(np.median(sigma)),
        "scale": float(scale),
        "lo": float(lo),
        "hi": float(hi),
        "count": int(count),
        "dof": float(dof),
        "leverage": how,
        "leverage_se": float(lev_se),
    }


def _exact_leverage(result, data, Ja, Jb, rows, labels, Hx, Hm):
    """Per class and component, ``(sum of the leverages, tr((I - H_c)^2))``: ``H_c = A_c Sigma
    A_c^T`` over the class's whitened rows, ``Sigma`` GTSAM's joint marginal of every variable
    (global coordinates): the first gives the expected sum of squares, the second its variance
    (Satterthwaite's degrees of freedom, :func:`_row`)."""
    K1 = data.num_poses
    ids = [int(j) for j in result.landmark_ids]
    where = {j: i for i, j in enumerate(ids)}
    keys = [X(k) for k in range(K1)] + [L(j) for j in ids]
    Sigma = pair_marginals(result, [tuple(keys)])[0]  # every variable, one joint
    n = len(Sigma)

    def stats_of(A: np.ndarray) -> tuple[float, float]:
        H = A @ Sigma @ A.T
        M = np.eye(len(H)) - H
        return float(np.trace(H)), float(np.sum(M * M))

    out_o, out_s = (np.zeros(3), np.zeros(3)), (np.zeros(Hx.shape[1]), np.zeros(Hx.shape[1]))
    K = data.num_steps
    if K:
        lev, sq = np.zeros(3), np.zeros(3)
        for c in range(3):
            A = np.zeros((K, n))
            for k in range(K):
                A[k, 3 * k : 3 * k + 3] = Ja[k, c]
                A[k, 3 * k + 3 : 3 * k + 6] = Jb[k, c]
            lev[c], sq[c] = stats_of(A)
        out_o = (lev, sq)
    if len(rows):
        d = Hx.shape[1]
        steps = data.measurement_step[rows]
        cols = [3 * K1 + 2 * where[int(j)] for j in labels[rows]]
        lev, sq = np.zeros(d), np.zeros(d)
        for c in range(d):
            A = np.zeros((len(rows), n))
            for i, (k, col) in enumerate(zip(steps, cols, strict=True)):
                A[i, 3 * k : 3 * k + 3] = Hx[i, c]
                A[i, col : col + 2] = Hm[i, c]
            lev[c], sq[c] = stats_of(A)
        out_s = (lev, sq)
    return out_o, out_s


def _stochastic_leverage(result, data, Ja, Jb, rows, labels, Hx, Hm, probes, seed):
    """Hutchinson estimates of the per-component leverage sums (module docstring) and their
    standard errors."""
    solver = CovarianceSolver(result)
    index = {j: i for i, j in enumerate(solver.landmark_ids)}
    steps = data.measurement_step[rows]
    lm = np.array([index[int(j)] for j in labels[rows]], dtype=int)
    K1, nl = solver.num_poses, len(solver.landmark_ids)
    rng = np.random.default_rng(seed)
    d = Hx.shape[1]
    samples_o, samples_s = np.zeros((probes, 3)), np.zeros((probes, d))
    for p in range(probes):
        vo = rng.choice([-1.0, 1.0], size=(K1 - 1, 3))
        vs = rng.choice([-1.0, 1.0], size=(len(rows), d))
        gp = np.zeros((K1, 3))
        gl = np.zeros((nl, 2))
        np.add.at(gp, np.arange(K1 - 1), np.einsum("kab,ka->kb", Ja, vo))
        np.add.at(gp, np.arange(1, K1), np.einsum("kab,ka->kb", Jb, vo))
        np.add.at(gp, steps, np.einsum("kab,ka->kb", Hx, vs))
        np.add.at(gl, lm, np.einsum("kab,ka->kb", Hm, vs))
        yp, yl = solver.solve(gp, gl)
        uo = np.einsum("kab,kb->ka", Ja, yp[:-1]) + np.einsum("kab,kb->ka", Jb, yp[1:])
        us = np.einsum("kab,kb->ka", Hx, yp[steps]) + np.einsum("kab,kb->ka", Hm, yl[lm])
        samples_o[p] = np.sum(vo * uo, axis=0)
        samples_s[p] = np.sum(vs * us, axis=0)
    se = lambda s: s.std(axis=0, ddof=1) / np.sqrt(len(s))  # noqa: E731
    return samples_o.mean(axis=0), samples_s.mean(axis=0), se(samples_o), se(samples_s)


def calibrated(data: Dataset, table: pd.DataFrame) -> Dataset:
    """``data`` with every standard deviation multiplied by its ``scale`` from ``table``
    (:func:`calibrate`): the covariances scaled as ``diag(s) C diag(s)``."""
    from dataclasses import replace

    sensor = models.sensor_model(data.sensor)
    s_o = np.ones(3)
    s_s = np.ones(sensor.dim)
    for _, r in table.iterrows():
        if r["factor"] == "odometry":
            s_o[ODOMETRY_COMPONENTS.index(r["component"])] = r["scale"]
        else:
            s_s[list(sensor.components).index(r["component"])] = r["scale"]
    Q = data.odometry_cov * np.outer(s_o, s_o)
    R = data.measurement_cov * np.outer(s_s, s_s)
    return replace(data, odometry_cov=Q, measurement_cov=R, name=f"{data.name} (calibrated)")
