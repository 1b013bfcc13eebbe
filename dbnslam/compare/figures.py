"""Figures of a comparison; each ``plot_*_on_axes`` draws into a given Axes and returns it.

The library never calls ``plt.show()``; :func:`comparison_figures` assembles the report's
figures.  Ellipses are 95 % confidence regions of the 2-D position marginals.
"""

from __future__ import annotations

import gtsam
import matplotlib.pyplot as plt
import numpy as np
from matplotlib import ticker
from matplotlib.patches import Ellipse
from scipy import sparse, stats

from . import metrics

__all__ = [
    "comparison_figures",
    "plot_correlation_on_axes",
    "plot_covariance_on_axes",
    "plot_ellipse_on_axes",
    "plot_information_spy_on_axes",
    "plot_nees_on_axes",
    "plot_trajectories_on_axes",
]

COLORS = {
    "truth": "0.2",
    "ekf": "tab:red",
    "isam2": "tab:blue",
    "batch": "tab:green",
    "fixed-lag": "tab:purple",
}
CONFIDENCE = 0.95


def plot_ellipse_on_axes(ax, mean, cov, color="black", confidence: float = CONFIDENCE, **style):
    """The ``confidence`` region of the 2-D Gaussian ``N(mean[:2], cov[:2, :2])`` as an ellipse."""
    w, V = np.linalg.eigh(np.asarray(cov, dtype=float)[:2, :2])
    scale = np.sqrt(stats.chi2.ppf(confidence, 2) * np.clip(w, 0, None))
    angle = np.degrees(np.arctan2(V[1, 1], V[0, 1]))
    ellipse = Ellipse(
        np.asarray(mean)[:2],
        2 * scale[1],
        2 * scale[0],
        angle=angle,
        fill=False,
        edgecolor=color,
        **style,
    )
    ax.add_patch(ellipse)
    return ax


def plot_trajectories_on_axes(ax, cmp, estimators=None, ellipses_every: int | None = None):
    """Trajectories and landmarks with 95 % ellipses; the EKF drawn over the smoother."""
    data = cmp.data
    names = [
        n
        for n in ("batch", "isam2", "fixed-lag", "ekf")
        if n in cmp.results and (estimators is None or n in estimators)
    ]
    if data.truth is not None:
        t = data.truth
        ax.plot(t.poses[:, 0], t.poses[:, 1], "--", color=COLORS["truth"], lw=1, label="truth")
        ax.plot(t.landmarks[:, 0], t.landmarks[:, 1], "k+", ms=7, label="true landmarks")
    every = ellipses_every or max(1, data.num_steps // 10)
    for name in names:
        r = cmp.results[name]
        c = COLORS[name]
        # smoothers wide and translucent underneath, so coinciding estimates stay visible
        wide = {"batch": 3.0, "fixed-lag": 2.2, "isam2": 1.6}.get(name, 1.0)
        ax.plot(
            r.pose_mean[:, 0],
            r.pose_mean[:, 1],
            color=c,
            lw=wide,
            alpha=0.55 if name != "ekf" else 1.0,
            label=name,
        )
        ax.plot(r.landmark_mean[:, 0], r.landmark_mean[:, 1], "o", ms=3, color=c)
        for m, P in zip(r.landmark_mean, r.landmark_cov, strict=True):
            plot_ellipse_on_axes(ax, m, P, c, lw=0.8)
        for k in range(0, data.num_poses, every):
            if np.all(np.isfinite(r.pose_cov[k])):
                plot_ellipse_on_axes(ax, r.pose_mean[k], r.pose_cov[k], c, lw=0.6, ls=":")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{data.name}: estimates with {CONFIDENCE:.0%} ellipses")
    ax.legend(loc="best", fontsize="small")
    return ax


def plot_nees_on_axes(
    ax, steps, nees_by_estimator: dict, dof: int = 3, runs: int = 1, confidence: float = 0.95
):
    """Average pose NEES per step with the two-sided chi-square band for ``runs`` runs."""
    lo, hi = metrics.chi2_band(dof, runs, confidence)
    ax.axhspan(lo, hi, color="0.85", label=f"{confidence:.0%} band ({runs} run{'s' * (runs > 1)})")
    ax.axhline(dof, color="0.5", lw=0.8, ls="--")
    for name, values in nees_by_estimator.items():
        ax.plot(steps, values, color=COLORS.get(name, None), lw=1, label=name)
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(ticker.ScalarFormatter())
    ax.yaxis.set_minor_formatter(ticker.FormatStrFormatter("%g"))
    ax.set_xlabel("step")
    ax.set_ylabel("pose NEES")
    ax.legend(loc="upper left", fontsize="small")
    return ax


def plot_covariance_on_axes(ax, cov, title: str, vmax=None):
    """Heatmap of a covariance matrix (signed, symmetric colour scale)."""
    vmax = vmax or float(np.max(np.abs(cov)))
    im = ax.imshow(cov, cmap="RdBu_r", vmin=-vmax, vmax=vmax, interpolation="nearest")
    ax.set_title(title, fontsize="small")
    ax.figure.colorbar(im, ax=ax, fraction=0.046)
    return ax


def plot_correlation_on_axes(ax, cov, title: str):
    """Heatmap of the correlation matrix of ``cov``."""
    sd = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    im = ax.imshow(cov / np.outer(sd, sd), cmap="RdBu_r", vmin=-1, vmax=1, interpolation="nearest")
    ax.set_title(title, fontsize="small")
    ax.figure.colorbar(im, ax=ax, fraction=0.046)
    return ax


def plot_information_spy_on_axes(ax, matrix, title: str, threshold: float = 0.0):
    """Non-zero pattern of an information matrix (entries with ``|a_ij| > threshold``)."""
    ax.spy(matrix, markersize=0.6, precision=threshold)
    ax.set_title(title, fontsize="small")
    return ax


def smoother_information_pattern(result) -> sparse.csr_matrix:
    """Block pattern of the smoother's linearized information matrix over every variable."""
    g = result.gtsam["graph"]
    values = result.gtsam["values"]
    order = list(values.keys())
    dims = [3 if gtsam.Symbol(k).chr() == ord("x") else 2 for k in order]
    start = dict(zip(order, np.concatenate([[0], np.cumsum(dims)[:-1]]), strict=True))
    dim = dict(zip(order, dims, strict=True))
    rows, cols = [], []
    for i in range(g.size()):
        keys = list(g.at(i).keys())
        for a in keys:
            for b in keys:
                ra = np.arange(start[a], start[a] + dim[a])
                cb = np.arange(start[b], start[b] + dim[b])
                rows.append(np.repeat(ra, len(cb)))
                cols.append(np.tile(cb, len(ra)))
    n = int(sum(dims))
    r, c = np.concatenate(rows), np.concatenate(cols)
    return sparse.csr_matrix((np.ones(len(r)), (r, c)), shape=(n, n))


def comparison_figures(cmp, names=None) -> dict:
    """``{name: Figure}``: trajectories, per-step NEES (with truth), covariance and
    correlation heatmaps of the two final joints, information-matrix spy plots."""

    def want(name: str) -> bool:
        return names is None or name in names

    figs = {}
    if want("trajectories"):
        fig, ax = plt.subplots(figsize=(7, 6), layout="constrained")
        plot_trajectories_on_axes(ax, cmp)
        figs["trajectories"] = fig
    if cmp.data.truth is not None and want("nees"):
        fig, ax = plt.subplots(figsize=(8, 4), layout="constrained")
        ps = cmp.per_step
        nees = {n: ps.loc[ps["estimator"] == n, "nees"].to_numpy() for n in cmp.results}
        plot_nees_on_axes(ax, np.arange(cmp.data.num_poses), nees)
        ax.set_title(f"{cmp.data.name}: pose NEES per step (one run)")
        figs["nees"] = fig
    smoother = next(
        (cmp.results[n] for n in ("batch", "isam2", "fixed-lag") if n in cmp.results), None
    )
    if "ekf" not in cmp.results or smoother is None:
        return figs
    e = cmp.results["ekf"].final
    if want("covariances"):
        s = smoother.final.reordered(e.landmark_ids)
        fig, axes = plt.subplots(2, 2, figsize=(10, 9), layout="constrained")
        vmax = float(max(np.abs(e.cov).max(), np.abs(s.cov).max()))
        plot_covariance_on_axes(axes[0, 0], e.cov, "EKF joint covariance (pose, landmarks)", vmax)
        plot_covariance_on_axes(axes[0, 1], s.cov, f"{smoother.method} joint marginal", vmax)
        plot_correlation_on_axes(axes[1, 0], e.cov, "EKF correlation")
        plot_correlation_on_axes(axes[1, 1], s.cov, f"{smoother.method} correlation")
        figs["covariances"] = fig
    if want("information"):
        fig, axes = plt.subplots(1, 2, figsize=(10, 5), layout="constrained")
        info = np.linalg.inv(e.cov)
        sd = np.sqrt(np.abs(np.diag(info)))
        normalized = info / np.outer(sd, sd)
        small = float(np.mean(np.abs(normalized) < 1e-3))
        pattern = smoother_information_pattern(smoother)
        zero = 1.0 - pattern.nnz / (pattern.shape[0] ** 2)
        plot_information_spy_on_axes(
            axes[0],
            normalized,
            f"EKF information over (pose, landmarks), normalized: {small:.0%} of entries < 1e-3",
            1e-3,
        )
        plot_information_spy_on_axes(
            axes[1],
            pattern,
            f"{smoother.method} information over all poses and landmarks: {zero:.1%} exactly zero",
        )
        figs["information"] = fig
    if want("fill_in"):
        from .structure import elimination_table, plot_fill_in_on_axes

        association = None if cmp.data.known_association else cmp.results["ekf"].association
        table = elimination_table(cmp.data, association)
        fig, ax = plt.subplots(figsize=(7, 4.5), layout="constrained")
        plot_fill_in_on_axes(ax, table)
        figs["fill_in"] = fig
    return figs
