"""The figures of a comparison, assembled from the drawing primitives of :mod:`dbnslam.plotting`;
each ``plot_*_on_axes`` draws into a given Axes and returns it.

The library never calls ``plt.show()``; :func:`comparison_figures` assembles the report's
figures.  Ellipses are 95 % confidence regions of the 2-D position marginals.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib import ticker

from .. import graph, plotting
from ..joint import information_sparsity
from ..plotting import (
    bayes_tree_figure,
    legend_on_axes,
    plot_correlation_on_axes,
    plot_covariance_on_axes,
    plot_ellipses_on_axes,
    plot_fill_in_on_axes,
    plot_information_spy_on_axes,
)
from ..text import figure_label
from . import metrics
from .builtins import CompareError

__all__ = [
    "FIGURES",
    "comparison_figures",
    "estimate_colors",
    "plot_nees_on_axes",
    "plot_trajectories_on_axes",
]

COLORS = {
    "truth": "0.2",
    "ekf": "tab:red",
    "isam2": "tab:blue",
    "batch": "tab:green",
    "fixed-lag": "tab:purple",
    "batch-fixed-lag": "tab:brown",
}
_SPARE = ("tab:orange", "tab:cyan", "tab:pink", "tab:olive", "tab:gray", "tab:brown")


def estimate_colors(names) -> dict[str, str]:
    """A colour per estimator: the built-in ones keep theirs, others get the next free one."""
    spare = iter(c for c in _SPARE if c not in COLORS.values())
    out = {}
    for name in names:
        out[name] = COLORS.get(name) or next(spare, None) or "black"
    return out


def plot_trajectories_on_axes(ax, cmp, estimators=None, ellipses_every: int | None = None):
    """Trajectories and landmarks with 95 % ellipses: the reference smoothers wide and
    translucent underneath, every other estimate drawn over them."""
    data = cmp.data
    refs = [n for n in dict.fromkeys(cmp.references.values()) if n is not None]
    names = [n for n in refs if n in cmp.estimates]
    names += [n for n in cmp.estimates if n not in names]
    if estimators is not None:
        names = [n for n in names if n in estimators]
    colors = estimate_colors(cmp.estimates)
    if data.truth is not None:
        t = data.truth
        ax.plot(t.poses[:, 0], t.poses[:, 1], "--", color=COLORS["truth"], lw=1, label="truth")
        ax.plot(t.landmarks[:, 0], t.landmarks[:, 1], "k+", ms=7, label="true landmarks")
    every = ellipses_every or max(1, data.num_steps // 10)
    for name in names:
        est = cmp.estimates[name]
        c = colors[name]
        underneath = name in refs
        # smoothers wide and translucent underneath, so coinciding estimates stay visible
        width = 3.0 - 0.7 * refs.index(name) if underneath else 1.0
        ax.plot(
            est.pose_mean[:, 0],
            est.pose_mean[:, 1],
            color=c,
            lw=width,
            alpha=0.55 if underneath else 1.0,
            label=f"{figure_label(name)} ({est.distribution})",
        )
        ax.plot(est.landmark_mean[:, 0], est.landmark_mean[:, 1], "o", ms=3, color=c)
        plot_ellipses_on_axes(ax, est.landmark_mean, est.landmark_cov, c, linewidth=0.8)
        rows = np.arange(0, est.num_poses, every)
        rows = rows[np.all(np.isfinite(est.pose_cov[rows]), axis=(1, 2))]
        plot_ellipses_on_axes(
            ax, est.pose_mean[rows], est.pose_cov[rows], c, linestyle=":", linewidth=0.6
        )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{figure_label(data.name)}: estimates with {plotting.CONFIDENCE:.0%} ellipses")
    legend_on_axes(ax, loc="best", fontsize="small")
    return ax


def plot_nees_on_axes(
    ax, steps, nees_by_estimator: dict, dof: int = 3, runs: int = 1, confidence: float = 0.95
):
    """Average pose NEES per step with the two-sided chi-square band for ``runs`` runs."""
    lo, hi = metrics.chi2_band(dof, runs, confidence)
    ax.axhspan(lo, hi, color="0.85", label=f"{confidence:.0%} band ({runs} run{'s' * (runs > 1)})")
    ax.axhline(dof, color="0.5", lw=0.8, ls="--")
    colors = estimate_colors(nees_by_estimator)
    for name, values in nees_by_estimator.items():
        if isinstance(values, tuple):  # (steps, values) of an estimate covering some steps
            ax.plot(*values, color=colors[name], lw=1, label=figure_label(name))
        else:
            ax.plot(steps, values, color=colors[name], lw=1, label=figure_label(name))
    ax.set_yscale("log")
    ax.yaxis.set_major_locator(ticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(ticker.FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(ticker.NullFormatter())
    ax.set_xlabel("step")
    ax.set_ylabel("pose NEES")
    legend_on_axes(ax, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    return ax


def comparison_figures(cmp, names=None) -> dict:
    """``{name: Figure}``: trajectories, per-step NEES (with truth), covariance and
    correlation heatmaps of every final joint beside the reference smoother's, information
    matrices; ``names`` picks some (an unknown name raises :class:`CompareError`)."""
    if names is not None:
        names = [names] if isinstance(names, str) else list(names)
        if unknown := [n for n in names if n not in FIGURES]:
            raise CompareError(f"figures: unknown names {unknown}; choose from {FIGURES}")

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
        nees = {}
        for n in cmp.estimates:
            rows = ps[ps["estimator"] == n]
            nees[n] = (rows["step"].to_numpy(), rows["nees"].to_numpy())
        plot_nees_on_axes(ax, None, nees)
        ax.set_title(f"{figure_label(cmp.data.name)}: pose NEES per step (one run)")
        figs["nees"] = fig
    ref_name = cmp.references.get("joint")
    ref = None if ref_name is None else cmp.estimates[ref_name].final
    tested = [
        n
        for n, e in cmp.estimates.items()
        if n != ref_name and e.final is not None and len(e.final.landmark_ids)
    ]
    if want("covariances") and ref is not None and tested:
        figs["covariances"] = _covariance_figure(cmp, ref_name, ref, tested)
    if want("information") and tested:
        figs["information"] = _information_figure(cmp, ref_name, tested)
    if want("fill_in") and ref is not None:
        table = graph.elimination_table(cmp.data, cmp.association)
        fig, ax = plt.subplots(figsize=(7, 4.5), layout="constrained")
        plot_fill_in_on_axes(ax, table)
        figs["fill_in"] = fig
    if want("bayes_tree") and ref is not None:
        figs["bayes_tree"] = bayes_tree_figure(cmp.data, cmp.association)
    unknown = not cmp.data.known_association  # with known ids, association is exact
    if want("association") and unknown and "da_wrong" in cmp.per_step and _association_errors(cmp):
        figs["association"] = _association_figure(cmp)
    return figs


#: The figures :func:`comparison_figures` can draw.
FIGURES = (
    "trajectories",
    "nees",
    "covariances",
    "information",
    "fill_in",
    "bayes_tree",
    "association",
)
_ERROR_COLUMNS = ("da_wrong", "da_spurious_new", "da_missed")


def _association_errors(cmp) -> list[str]:
    """The estimates whose association was scored, in table order."""
    scored = cmp.per_step.dropna(subset=["da_wrong"])
    return [n for n in cmp.estimates if n in set(scored["estimator"])]


def _association_figure(cmp):
    """Per-step association errors (wrong landmark, spurious new, missed re-sighting) of each
    scored estimate under its per-step NEES, so a wrong association is seen where it makes the
    filter over-confident."""
    names = _association_errors(cmp)
    truth = cmp.data.truth is not None
    fig, axes = plt.subplots(
        1 + len(names) if truth else len(names),
        1,
        figsize=(9, 2.2 + 1.6 * len(names) + 2.4 * truth),
        sharex=True,
        layout="constrained",
        squeeze=False,
        height_ratios=([2.5] if truth else []) + [1] * len(names),
    )
    axes = axes[:, 0]
    ps = cmp.per_step
    if truth:
        nees = {}
        for n in names:
            rows = ps[ps["estimator"] == n]
            nees[n] = (rows["step"].to_numpy(), rows["nees"].to_numpy())
        plot_nees_on_axes(axes[0], None, nees)
        axes[0].set_xlabel("")
        axes[0].set_title(
            f"{figure_label(cmp.data.name)}: pose NEES and association errors per step"
        )
    colors = {"da_wrong": "tab:red", "da_spurious_new": "tab:orange", "da_missed": "tab:purple"}
    labels = {
        "da_wrong": "wrong landmark",
        "da_spurious_new": "spurious new",
        "da_missed": "missed",
    }
    for ax, n in zip(axes[1:] if truth else axes, names, strict=True):
        rows = ps[ps["estimator"] == n]
        bottom = np.zeros(len(rows))
        for column in _ERROR_COLUMNS:
            values = rows[column].to_numpy(dtype=float)
            ax.bar(
                rows["step"],
                values,
                bottom=bottom,
                width=1.0,
                color=colors[column],
                label=labels[column],
            )
            bottom += values
        total = int(bottom.sum())
        ax.set_ylabel(f"{figure_label(n, 16)}\nerrors")
        ax.text(
            0.01,
            0.85,
            f"{figure_label(n)}: {total} association errors",
            transform=ax.transAxes,
            fontsize="small",
        )
        ax.yaxis.set_major_locator(ticker.MaxNLocator(integer=True))
    axes[-1].set_xlabel("step")
    axes[1 if truth else 0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    return fig


def _covariance_figure(cmp, ref_name: str, ref, tested: list[str]):
    """Covariance (top) and correlation (bottom) of each tested final joint beside the
    reference's (first panel), all in the first tested estimate's landmark order."""
    pairs = {n: cmp.correspondences[n].pairs() for n in [ref_name, *tested]}
    tested = [n for n in tested if cmp.correspondences[n].available]
    # the same landmarks in every panel, matched through the measurements (never by raw id)
    common = [lab for lab in pairs[ref_name] if all(lab in pairs[n] for n in tested)]
    panels = [
        (
            f"{figure_label(ref_name)} (reference)",
            ref.reordered([pairs[ref_name][c] for c in common]).cov,
        )
    ]
    for n in tested:
        e = cmp.estimates[n].final
        panels.append((figure_label(n), e.reordered([pairs[n][c] for c in common]).cov))
    cols = len(panels)
    # a fixed layout: the constrained layout engine doubled the time of this figure (its
    # tick labels measured on every pass), and equal square panels need no engine
    fig, axes = plt.subplots(2, cols, figsize=(4.8 * cols + 0.4, 9), squeeze=False)
    fig.subplots_adjust(left=0.05, right=0.93, bottom=0.06, top=0.95, wspace=0.3, hspace=0.25)
    vmax = float(max(np.abs(c).max() for _, c in panels))
    for i, (title, cov) in enumerate(panels):
        plot_covariance_on_axes(axes[0, i], cov, f"{title}: joint covariance", vmax, False)
        plot_correlation_on_axes(axes[1, i], cov, f"{title}: correlation", False)
        axes[1, i].set_xlabel("pose (0-2), then landmarks, 2 rows each")
    for row in axes:  # one scale per row: one colour bar
        fig.colorbar(row[0].images[0], ax=list(row), fraction=0.046 / cols, shrink=0.9)
    return fig


def _information_figure(cmp, ref_name: str | None, tested: list[str]):
    """Each tested estimate's normalized information over (pose, landmarks), and the
    smoother's exactly sparse information over every pose and landmark."""
    cols = len(tested) + (ref_name is not None)
    fig, axes = plt.subplots(1, cols, figsize=(5 * cols, 5), squeeze=False)
    # square spy panels with two-line titles: a fixed layout (as the covariance figure's)
    width = 5.0 * cols  # inches: room for four-digit tick labels on the left
    fig.subplots_adjust(
        left=0.6 / width, right=1 - 0.15 / width, bottom=0.06, top=0.86, wspace=0.25
    )
    for ax, n in zip(axes[0], tested, strict=False):
        cov = cmp.estimates[n].final.cov
        w = np.linalg.eigvalsh(cov) if np.all(np.isfinite(cov)) else np.array([np.nan])
        if not np.all(np.isfinite(w)) or w[0] <= 1e-12 * max(w[-1], np.finfo(float).tiny):
            why = "is not finite" if not np.all(np.isfinite(w)) else "is singular"
            ax.text(0.5, 0.5, f"{figure_label(n)}: no information to draw\n(its final joint "
                    f"covariance {why})", ha="center", va="center", transform=ax.transAxes,
                    fontsize="small")  # fmt: skip
            ax.axis("off")
            continue
        info = np.linalg.inv(cov)
        sd = np.sqrt(np.abs(np.diag(info)))
        normalized = info / np.outer(sd, sd)
        small = information_sparsity(info, 1e-3)
        plot_information_spy_on_axes(
            ax,
            normalized,
            f"{figure_label(n)} information over (pose, landmarks),\n"
            f"normalized: {small:.0%} of entries < 1e-3",
            1e-3,
        )
    if ref_name is not None:
        blocks = graph.information_pattern(cmp.data, cmp.association, level="variable").tocoo()
        poses = cmp.data.num_poses
        dims = np.r_[np.full(poses, 3), np.full(blocks.shape[0] - poses, 2)]
        nonzero = float(np.sum(dims[blocks.row] * dims[blocks.col]))
        zero = 1.0 - nonzero / float(dims.sum()) ** 2
        ax = axes[0, -1]
        plot_information_spy_on_axes(
            ax,
            blocks,
            f"smoother information, one dot per block (poses, then landmarks):\n"
            f"{zero:.1%} of all entries exactly zero",
        )
        ax.axhline(poses - 0.5, color="0.6", lw=0.6)
        ax.axvline(poses - 0.5, color="0.6", lw=0.6)
    return fig
