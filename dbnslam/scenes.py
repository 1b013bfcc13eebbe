"""The spatial figures of section 2.2, drawn from the EKF's own numbers: fig. 2.4 (the
tail-to-tail relationship) and the scenes of figs. 2.6, 2.8, 2.10 and 2.12 (the robot, the
stationary objects and their distributions after each stage).

Each scene is one :class:`~dbnslam.ekf.stepper.StageView` of a :class:`~dbnslam.ekf.Stepper`,
so the ellipse of fig. 2.12 is the covariance the update computed.  Conventions of the captions
(Wang 2004): the robot a black solid circle with its heading, stationary objects solid squares,
distributions ellipses (95 %), new measurements irregular stars.  Drawing only: the numbers come
from :mod:`dbnslam.ekf` and :mod:`dbnslam.propagation`; the primitives from :mod:`dbnslam.plotting`.
"""

from __future__ import annotations

import textwrap

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.path import Path

from . import plotting, spatial
from .datasets import Dataset
from .ekf.stepper import StageView, Stepper
from .errors import DbnslamError
from .graph.dbn import STAGE_FIGURES, ekf_stage_graphs
from .models import sensor_model
from .plotting import plot_ellipse_on_axes
from .propagation import propagate_first_order
from .stage import Stage

__all__ = [
    "SCENE_CAPTIONS",
    "SCENE_FIGURES",
    "SECTION_CAPTIONS",
    "bearing_only_figure",
    "plot_scene_on_axes",
    "section_figures",
    "spatial_figures",
]

#: The dissertation's spatial figure of each stage (the first occurrence of it in a run).
SCENE_FIGURES = {s: s.scene for s in Stage}

SCENE_CAPTIONS = {
    "2.4": "The tail-to-tail relationship: robot x_ij and object x_ik in the world frame give the "
    "object in the robot frame, x_jk = (-)x_ij (+) x_ik, with its first-order covariance "
    "(eqs. 2.8-2.10)",
    "2.6": "The initialization stage: solid squares are stationary objects, the black solid "
    "circle the robot; distributions are ellipses",
    "2.8": "The prediction stage: the robot moves with u and its ellipse grows",
    "2.10": "The data association stage: irregular stars are the new measurements, put where "
    "the predicted robot sees them",
    "2.12": "The update stage: the ellipses the update computed (the predicted ones dotted)",
}

#: An irregular star (the captions' marker for new measurements).
_STAR = Path(
    [
        (np.cos(a) * r, np.sin(a) * r)
        for a, r in zip(
            np.linspace(0, 2 * np.pi, 15)[:-1] + np.pi / 2,
            [1.0, 0.35, 0.8, 0.45, 1.1, 0.3, 0.75, 0.5, 0.95, 0.35, 0.7, 0.4, 1.05, 0.45],
            strict=True,
        )
    ]
    + [(0.0, 1.0)],
    closed=True,
)


def _landmarks(view: StageView):
    joint = view.joint
    for i, j in enumerate(joint.landmark_ids):
        rows = slice(3 + 2 * i, 5 + 2 * i)
        yield int(j), joint.mean[rows], joint.cov[rows, rows]


def _robot(ax, pose, cov, color="black", alpha=1.0, label=None, ellipse_style="-", arrow=0.35):
    plot_ellipse_on_axes(ax, pose[:2], cov[:2, :2], color=color, ls=ellipse_style, alpha=alpha)
    ax.plot(*pose[:2], "o", color=color, ms=9, alpha=alpha, label=label, zorder=4)
    d = arrow * np.array([np.cos(pose[2]), np.sin(pose[2])])
    ax.annotate(
        "",
        xy=pose[:2] + d,
        xytext=pose[:2],
        arrowprops=dict(arrowstyle="-|>", color=color, alpha=alpha),
        zorder=4,
    )


def plot_scene_on_axes(ax, view: StageView, data: Dataset, previous: StageView | None = None):
    """The scene after ``view``'s stage: robot, objects and ellipses; for a prediction the
    previous pose faded, for data association the new measurements as stars, for an update the
    predicted ellipses dotted (``previous``: the view before this stage)."""
    joint = view.joint
    pose, pose_cov = joint.mean[:3], joint.cov[:3, :3]
    points = [pose[:2], joint.mean[3:].reshape(-1, 2)]
    if previous is not None:
        points.append(previous.joint.mean[:2])
    points = np.vstack(points)
    arrow = 0.06 * max(float(np.ptp(points, axis=0).max()), 1.0)  # heading tick, scene-scaled
    if view.stage is Stage.UPDATE and previous is not None:
        _robot(ax, previous.joint.mean[:3], previous.joint.cov, "0.45", 0.8, None, ":", arrow)
        for _, m, P in _landmarks(previous):
            plot_ellipse_on_axes(ax, m, P, color="0.45", ls=":")
    if view.stage is Stage.PREDICTION and previous is not None:
        before = previous.joint.mean[:3]
        _robot(ax, before, previous.joint.cov, "0.55", 0.6, f"x{view.step - 1}", arrow=arrow)
        ax.annotate(
            "",
            xy=pose[:2],
            xytext=before[:2],
            arrowprops=dict(arrowstyle="->", ls="--", color="0.4"),
        )
    _robot(ax, pose, pose_cov, label=f"robot x{view.step}", arrow=arrow)
    for j, m, P in _landmarks(view):
        plot_ellipse_on_axes(ax, m, P, color="tab:blue")
        ax.plot(*m, "s", color="tab:blue", ms=8, zorder=3)
        ax.annotate(f"m{j}", m, xytext=(6, 6), textcoords="offset points", fontsize="small")
    rows = view.measurements
    sensor = sensor_model(data.sensor)
    reach = 1.5 * max(float(np.ptp(points, axis=0).max()), 2.0)  # a ray: past the scene's edge
    if sensor.drawn_as == "circle" and view.stage is Stage.ASSOCIATION:
        for i, r in enumerate(data.measurement_value[rows, 0]):  # a range: a circle, no point
            circle = plt.Circle(pose[:2], r, fill=False, ls=":", color="darkgoldenrod")
            circle.set_label("new ranges" if i == 0 else None)
            ax.add_patch(circle)
    elif sensor.drawn_as == "ray" and view.stage in (Stage.ASSOCIATION, Stage.INITIALIZATION):
        bearings = data.measurement_value[rows, 0]  # a bearing: a ray, no depth
        _rays(ax, np.tile(pose, (len(bearings), 1)), bearings, reach, "new bearings (rays)")
    elif sensor.drawn_as == "point" and view.stage in (Stage.ASSOCIATION, Stage.INITIALIZATION):
        seen = sensor.inverse(pose, data.measurement_value[rows])
        for p in np.atleast_2d(seen):
            ax.plot([pose[0], p[0]], [pose[1], p[1]], ":", color="0.5", lw=0.8)
        if view.stage is Stage.ASSOCIATION:
            ax.plot(
                *np.atleast_2d(seen).T,
                ls="none",
                marker=_STAR,
                ms=16,
                mfc="gold",
                mec="black",
                label="new measurements",
                zorder=5,
            )
    for i, (clones, bearings) in enumerate(view.waiting.values()):  # waiting in pose clones
        label = "clones of poses (waiting bearings)" if i == 0 else None
        ax.plot(*clones[:, :2].T, "o", mfc="none", mec="0.4", ms=7, label=label)
        _rays(ax, clones, bearings, reach, None, ls=":", lw=0.6, color="0.6")
    ax.set_aspect("equal", adjustable="datalim")
    ax.margins(0.25)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{view.stage} at step {view.step}", fontsize="small")
    ax.legend(loc="best", fontsize="x-small")
    return ax


def _tail_to_tail_figure(view: StageView):
    joint = view.joint
    pose = joint.mean[:3]
    point = joint.mean[3:5]
    # x_jk = (-)x_ij (+) x_ik with J Sigma J^T, the cross-covariance included (eqs. 2.8-2.10)
    seen = propagate_first_order("relative_point", joint.mean[:5], joint.cov[:5, :5])
    rel, rel_cov = seen.mean, seen.cov
    j = int(joint.landmark_ids[0])
    fig, (world, robot) = plt.subplots(1, 2, figsize=(10, 4.6), layout="constrained")
    world.annotate("", xy=pose[:2], xytext=(0, 0), arrowprops=dict(arrowstyle="->", lw=1.4))
    world.annotate("", xy=point, xytext=(0, 0), arrowprops=dict(arrowstyle="->", lw=1.4))
    world.annotate(
        "", xy=point, xytext=pose[:2], arrowprops=dict(arrowstyle="->", lw=1.4, color="tab:red")
    )
    for a, b, text, color, side in (
        (np.zeros(2), pose[:2], "$x_{ij}$", "black", 1.0),
        (np.zeros(2), point, "$x_{ik}$", "black", 1.0),
        (pose[:2], point, "$x_{jk}$", "tab:red", -1.0),
    ):  # each vector's name beside its middle, on the side away from the others
        d = (b - a) / max(np.linalg.norm(b - a), 1e-12)
        world.annotate(
            text,
            (a + b) / 2,
            xytext=side * 12 * np.array([-d[1], d[0]]),
            textcoords="offset points",
            color=color,
            ha="center",
            va="center",
            fontsize="medium",
        )
    world.plot(0, 0, "k+", ms=12)
    world.annotate(
        "i (world)", (0, 0), xytext=(-8, -8), textcoords="offset points", ha="right", va="top"
    )
    _robot(world, pose, joint.cov[:3, :3], label=f"j: robot x{view.step}")
    plot_ellipse_on_axes(world, point, joint.cov[3:5, 3:5], color="tab:blue")
    world.plot(*point, "s", color="tab:blue", ms=8, label=f"k: object m{j}")
    R = spatial.rotation(pose[2])  # the robot-frame ellipse, seen from the world
    plot_ellipse_on_axes(world, point, R @ rel_cov @ R.T, color="tab:red", ls="--")
    world.set_aspect("equal", adjustable="datalim")
    world.margins(0.2)
    world.set_title("world frame i: x_jk's ellipse dashed red", fontsize="small")
    world.set_xlabel("x [m]")
    world.set_ylabel("y [m]")
    world.legend(loc="best", fontsize="x-small")
    robot.plot(0, 0, "ko", ms=9)
    robot.annotate("", xy=(0.35, 0), xytext=(0, 0), arrowprops=dict(arrowstyle="-|>"))
    robot.annotate("", xy=rel, xytext=(0, 0), arrowprops=dict(arrowstyle="->", color="tab:red"))
    plot_ellipse_on_axes(robot, rel, rel_cov, color="tab:red", ls="--")
    robot.plot(*rel, "s", color="tab:red", ms=8)
    robot.set_aspect("equal", adjustable="datalim")
    robot.margins(0.25)
    robot.set_title(
        f"robot frame j: x_jk = ({rel[0]:.2f}, {rel[1]:.2f}) m, "
        f"std ({np.sqrt(rel_cov[0, 0]):.3f}, {np.sqrt(rel_cov[1, 1]):.3f}) m",
        fontsize="small",
    )
    robot.set_xlabel("forward [m]")
    robot.set_ylabel("left [m]")
    return fig


def _first_views(data: Dataset, options=None) -> dict[Stage, tuple[StageView, StageView | None]]:
    """``{stage: (its first view, the view before it)}`` over one run; before the first stage of
    a run whose first step sees nothing stands the prior."""
    stepper = Stepper(data, options)
    rows = data.measurement_slice(0)
    previous = None
    if rows.stop == rows.start:
        previous = StageView("prior", 0, None, stepper.run_to(0), rows)
    firsts: dict[Stage, tuple[StageView, StageView | None]] = {}
    for view in stepper:
        firsts.setdefault(view.stage, (view, previous))
        previous = view
    return firsts


def _missing(firsts, numbers: dict) -> list[tuple[str, str]]:
    """``(figure, stage)`` of each figure in ``{stage: figure}`` whose stage never ran."""
    return [(n, stage) for stage, n in numbers.items() if stage not in firsts]


def _draw_scenes(data: Dataset, firsts) -> dict:
    figs = {"2.4": _tail_to_tail_figure(firsts[Stage.UPDATE][0])}
    for stage, number in SCENE_FIGURES.items():
        view, before = firsts[stage]
        fig, ax = plt.subplots(figsize=(6, 5), layout="constrained")
        plot_scene_on_axes(ax, view, data, before)
        figs[number] = fig
    for number, fig in figs.items():
        fig.suptitle(
            textwrap.fill(f"Figure {number} (regenerated): {SCENE_CAPTIONS[number]}", 80),
            fontsize="medium",
        )
    return figs


def spatial_figures(data: Dataset, options=None) -> dict:
    """``{figure number: Figure}``: fig. 2.4 and the scenes of figs. 2.6, 2.8, 2.10, 2.12 after
    the first stage of each kind in the EKF over ``data`` (``options``:
    :func:`dbnslam.ekf.run`'s).  Fig. 2.4 relates the robot and the first object after the
    first update, with their joint covariance from the filter.

    Raises
    ------
    DbnslamError
        naming the figures whose stage the run does not have.
    """
    firsts = _first_views(data, options)
    if missing := _missing(firsts, SCENE_FIGURES):
        what = ", ".join(f"{n} (no {stage} stage)" for n, stage in missing)
        raise DbnslamError(f"{data.name}: no figure {what} in this run")
    return _draw_scenes(data, firsts)


#: The captions of all ten figures of section 2.2 (``{n}``: the duration in fig. 2.5's).
SECTION_CAPTIONS = {**plotting.CAPTIONS, **SCENE_CAPTIONS}


def _number(number: str) -> tuple[int, ...]:
    return tuple(int(part) for part in number.split("."))


def section_figures(data: Dataset, options=None) -> dict:
    """All ten figures of section 2.2 for ``data``, ``{"2.4": Figure, ..., "2.13": Figure}``
    in order: the DBN and its stage graphs (:func:`dbnslam.plotting.dbn_figures`) and the
    spatial figures (:func:`spatial_figures`), each the first occurrence of its stage.

    Raises
    ------
    DbnslamError
        naming every figure whose stage this world does not have (nothing is drawn then).
    """
    firsts = _first_views(data, options)  # one run of the filter, one of the stage graphs
    graphs = {s.stage for s in ekf_stage_graphs(data)}
    missing = _missing(graphs, STAGE_FIGURES) + _missing(firsts, SCENE_FIGURES)
    if missing:
        missing.sort(key=lambda m: _number(m[0]))
        raise DbnslamError(
            ", ".join(f"figure {n} (no {st} stage)" for n, st in missing) + " in this world"
        )
    figures = {**plotting.dbn_figures(data), **_draw_scenes(data, firsts)}
    return dict(sorted(figures.items(), key=lambda item: _number(item[0])))


def _rays(ax, poses, bearings, reach: float, label: str | None, **style) -> None:
    """Each bearing ``(n,)`` as a ray of length ``reach`` from its pose ``(n, 3)``."""
    style = {"ls": ":", "color": "darkgoldenrod", **style}
    for i, (p, b) in enumerate(zip(poses, bearings, strict=True)):
        end = p[:2] + reach * np.array([np.cos(p[2] + b), np.sin(p[2] + b)])
        ax.plot(*np.c_[p[:2], end], label=label if i == 0 else None, **style)


def bearing_only_figure(data: Dataset, landmark: int | None = None, options=None):
    """Bearing-only SLAM's lesson, three scenes in the style of figs. 2.6-2.12, from the
    EKF's own numbers (:class:`~dbnslam.ekf.Stepper`): (a) a landmark's first bearing, a ray
    and no point (its DBN node has one parent edge too few: one bearing places nothing); (b)
    the bearings waiting, each in a clone of the pose it was taken at (hollow circles), the
    rays not yet crossing at the parallax; (c) the step they do: the landmark joins, with its
    95 % ellipse and its cross-covariances, and the clones are marginalized
    (:mod:`dbnslam.ekf.cloning`, :mod:`dbnslam.triangulation`).

    ``landmark``: the one to follow (default the first that waits).  Raises
    :class:`~dbnslam.errors.DbnslamError` for data whose sightings are not bearings, or a
    landmark that is never placed."""
    if sensor_model(data.sensor).drawn_as != "ray":
        raise DbnslamError(
            f"bearing_only_figure: dataset {data.name!r} is {data.sensor}, not bearing-only"
        )
    stepper, frames = Stepper(data, options), {}
    for k in range(data.num_steps + 1):
        joint = stepper.run_to(k)
        waiting = stepper.filter.waiting()
        if landmark is None and waiting:
            landmark = min(waiting)
        if landmark in waiting:  # (b): where the last bearing before the crossing joined
            frames.setdefault("first", (k, joint, waiting[landmark]))
            if len(waiting[landmark][1]) > len(frames.get("waiting", frames["first"])[2][1]):
                frames["waiting"] = (k, joint, waiting[landmark])
            frames.setdefault("waiting", frames["first"])
        elif landmark is not None and landmark in joint.landmark_ids:
            frames["placed"] = (k, joint, frames["waiting"][2])
            break
    if "placed" not in frames:
        raise DbnslamError(f"bearing_only_figure: landmark {landmark} is never placed")
    _, _, (poses, _) = frames["placed"]
    _, placed, _ = frames["placed"]
    at = list(placed.landmark_ids).index(landmark)
    m = placed.mean[3 + 2 * at : 5 + 2 * at]
    points = np.vstack([poses[:, :2], m, placed.mean[:2]])
    span = max(float(np.ptp(points, axis=0).max()), 2.0)
    fig, axes = plt.subplots(1, 3, figsize=(15, 5), sharex=True, sharey=True)
    titles = {
        "first": "(a) step {k}: one bearing, a ray: no depth",
        "waiting": "(b) step {k}: {n} bearings wait in clones of their poses",
        "placed": "(c) step {k}: the rays cross at the parallax: m{j} joins",
    }
    for ax, (name, (k, joint, (clones, bearings))) in zip(axes, frames.items(), strict=True):
        _robot(ax, joint.mean[:3], joint.cov, label=f"robot x{k}", arrow=0.06 * span)
        shown = clones[:1] if name == "first" else clones
        if name != "first":
            ax.plot(*shown[:, :2].T, "o", mfc="none", mec="0.3", ms=9, label="clones of poses")
        _rays(ax, shown, bearings[: len(shown)], 1.5 * span, "bearings")
        if name == "placed":  # the bearing that made the rays cross, from the robot now
            rows = data.measurement_slice(k)
            ids = data.measurement_landmark[rows]
            crossing = data.measurement_value[rows][ids == landmark, 0]
            robot = np.tile(joint.mean[:3], (len(crossing), 1))
            label = "the bearing that crosses"
            _rays(ax, robot, crossing, 1.5 * span, label, ls="-", lw=0.8, color="tab:red")
            P = joint.cov[3 + 2 * at : 5 + 2 * at, 3 + 2 * at : 5 + 2 * at]
            plot_ellipse_on_axes(ax, m, P, color="tab:blue")
            ax.plot(*m, "s", color="tab:blue", ms=8, zorder=3, label=f"m{landmark}")
        ax.set_title(titles[name].format(k=k, n=len(shown), j=landmark), fontsize="medium")
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.legend(fontsize="small", loc="best")
    axes[0].set_ylabel("y [m]")
    lo, hi = points.min(axis=0) - 0.3 * span, points.max(axis=0) + 0.3 * span
    axes[0].set_xlim(lo[0], hi[0])
    axes[0].set_ylim(lo[1], hi[1])
    fig.tight_layout()
    return fig
