"""Drawing primitives for Gaussians and matrices over the EKF state: confidence ellipses (one
patch, or many as one collection), covariance, correlation and information heatmaps, and
matrices labelled by pose and landmark.  Re-exported by :mod:`dbnslam.plotting`, the toolkit's
one place for drawing primitives; each ``plot_*_on_axes(ax, ...)`` draws into a given Axes and
returns it."""

from __future__ import annotations

import numpy as np
from matplotlib.collections import EllipseCollection
from matplotlib.patches import Ellipse
from scipy import stats

__all__ = [
    "CONFIDENCE",
    "label_state_axes",
    "plot_correlation_on_axes",
    "plot_covariance_on_axes",
    "plot_ellipse_on_axes",
    "plot_ellipses_on_axes",
    "plot_information_spy_on_axes",
    "plot_state_matrix_on_axes",
]


def label_state_axes(ax, landmark_ids) -> None:
    """Tick labels of a matrix over the EKF state ``[x, y, theta, m_1, ...]``: the robot's three
    rows by name, each landmark's two rows by its id (``m7``), block edges drawn thin."""
    ids = [int(j) for j in landmark_ids]
    every = max(1, len(ids) // 12)  # at most about a dozen landmark labels
    ticks = [0, 1, 2] + [3 + 2 * i + 0.5 for i in range(0, len(ids), every)]
    labels = ["x", "y", "θ"] + [f"m{ids[i]}" for i in range(0, len(ids), every)]
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_ticks(ticks, labels, fontsize="x-small")
    for edge in [2.5] + [3 + 2 * i + 1.5 for i in range(len(ids) - 1)]:
        ax.axhline(edge, color="0.8", lw=0.3)
        ax.axvline(edge, color="0.8", lw=0.3)


def plot_state_matrix_on_axes(ax, matrix, landmark_ids, title: str):
    """A signed heatmap of a matrix over the state, its axes labelled by pose and landmark."""
    vmax = float(np.max(np.abs(matrix))) or 1.0
    im = ax.imshow(matrix, cmap="RdBu_r", vmin=-vmax, vmax=vmax, interpolation="nearest")
    label_state_axes(ax, landmark_ids)
    ax.set_title(title, fontsize="small")
    ax.figure.colorbar(im, ax=ax, fraction=0.046)
    return ax


# ------------------------------------------------------------ Gaussians and matrices

#: The confidence of every ellipse the toolkit draws.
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


def plot_ellipses_on_axes(
    ax, means, covs, color="black", confidence: float = CONFIDENCE, linestyle="-", linewidth=0.8
):
    """The ``confidence`` regions of many 2-D Gaussians ``N(means[i, :2], covs[i, :2, :2])``
    as one :class:`~matplotlib.collections.EllipseCollection` (the same ellipses as
    :func:`plot_ellipse_on_axes`, drawn as one artist: adding 450 patches one by one cost
    0.3 s on Victoria Park); the data limits grow to hold them."""
    means = np.asarray(means, dtype=float).reshape(-1, np.shape(means)[-1])[:, :2]
    covs = np.asarray(covs, dtype=float).reshape(len(means), *np.shape(covs)[-2:])[:, :2, :2]
    if not len(means):
        return ax
    w, V = np.linalg.eigh(covs)
    scale = np.sqrt(stats.chi2.ppf(confidence, 2) * np.clip(w, 0, None))  # (n, 2) half-axes
    angles = np.degrees(np.arctan2(V[:, 1, 1], V[:, 0, 1]))
    ellipses = EllipseCollection(
        2 * scale[:, 1],
        2 * scale[:, 0],
        angles,
        units="xy",
        offsets=means,
        offset_transform=ax.transData,
        facecolors="none",
        edgecolors=color,
        linestyles=linestyle,
        linewidths=linewidth,
    )
    ax.add_collection(ellipses)
    reach = np.sqrt(np.clip(np.diagonal(covs, axis1=1, axis2=2), 0, None))  # extent per axis
    reach *= np.sqrt(stats.chi2.ppf(confidence, 2))
    ax.update_datalim(np.concatenate([means - reach, means + reach]))
    ax.autoscale_view()
    return ax


def plot_covariance_on_axes(ax, cov, title: str, vmax=None, colorbar: bool = True):
    """Heatmap of a covariance matrix (signed, symmetric colour scale); ``colorbar=False``
    leaves the colour bar to the caller (one for a row of panels on one scale)."""
    vmax = vmax or float(np.max(np.abs(cov)))
    im = ax.imshow(cov, cmap="RdBu_r", vmin=-vmax, vmax=vmax, interpolation="nearest")
    ax.set_title(title, fontsize="small")
    if colorbar:
        ax.figure.colorbar(im, ax=ax, fraction=0.046)
    return ax


def plot_correlation_on_axes(ax, cov, title: str, colorbar: bool = True):
    """Heatmap of the correlation matrix of ``cov`` (``colorbar`` as in
    :func:`plot_covariance_on_axes`)."""
    sd = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    im = ax.imshow(cov / np.outer(sd, sd), cmap="RdBu_r", vmin=-1, vmax=1, interpolation="nearest")
    ax.set_title(title, fontsize="small")
    if colorbar:
        ax.figure.colorbar(im, ax=ax, fraction=0.046)
    return ax


def plot_information_spy_on_axes(ax, matrix, title: str, threshold: float = 0.0):
    """Non-zero pattern of an information matrix (entries with ``|a_ij| > threshold``)."""
    ax.spy(matrix, markersize=0.6, precision=threshold)
    ax.set_title(title, fontsize="small")
    return ax
