"""The stage explorer: step through the EKF's stages on a world and see, for the same prefix, the
DBN of the stage, the scene with its ellipses, the covariance and information matrices, and
GTSAM's factor graph and Bayes tree.

In a notebook, ``StageExplorer("dissertation").widget()`` gives the controls (ipywidgets: world,
stage slider, previous / next); headless, :meth:`StageExplorer.go_to` and
:meth:`StageExplorer.figure` do the same, and ``python -m dbnslam.explorer --world loop --out
DIR`` writes one PNG per stage.  The filter is a :class:`~dbnslam.ekf.Stepper`, so the state
shown after step ``k`` is ``ekf.run(data.prefix(k))``'s, bit for bit.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from . import datasets, ekf, graph, models, plotting, scenes
from .datasets import Dataset
from .errors import DbnslamError, InvalidArgument
from .outputs import check_target, write_folder
from .progress import progress_bar
from .stage import Stage

__all__ = [
    "LABELS",
    "WORLDS",
    "StageExplorer",
    "main",
    "readable_dbn",
    "readable_factor_graph",
]

#: Worlds the explorer offers by short name (any Dataset can be passed instead).
WORLDS = {
    "dissertation": lambda: datasets.load("dissertation"),
    "dissertation-8": lambda: datasets.simulate("dissertation", duration=8, landmarks=5),
    "loop": lambda: datasets.simulate("loop", seed=0).prefix(30),
}

#: What each world is, for menus and help.
LABELS = {
    "dissertation": "dissertation (duration 3, 2 landmarks: figs. 2.5-2.13)",
    "dissertation-8": "dissertation, 8 steps, 5 landmarks",
    "loop": "loop (its first 30 steps)",
}
_ALIASES = {  # the labels of earlier versions
    "dissertation, 8 steps, 5 landmarks": "dissertation-8",
    "loop (first 30 steps)": "loop",
}


#: The most landmarks a DBN panel draws, and the most poses a factor-graph panel draws, before
#: it summarizes (and says so on the panel): beyond them the boxes overlap.
READABLE_LANDMARKS = 6
READABLE_POSES = 6


def readable_dbn(g, directed, most: int = READABLE_LANDMARKS):
    """``(graph, note)``: ``g`` itself when it has at most ``most`` landmarks, else the subgraph
    with the landmarks the stage's own edges touch (its new part) first, then the most recently
    seen, ``most`` in all, and a note saying how many are left out."""
    landmarks = [v for v, d in g.nodes(data=True) if d.get("kind") == "landmark"]
    if len(landmarks) <= most:
        return g, ""
    touched = {v for e in directed.edges if not directed.edges[e].get("prior") for v in e}
    ranked = sorted(landmarks, key=lambda v: (v not in touched, -g.nodes[v].get("time", 0), v))
    keep = set(ranked[:most]) | {v for v in g if v not in landmarks}
    left = len(landmarks) - most
    return g.subgraph(keep).copy(), f"\n({left} more landmarks, connected alike, not drawn)"


def readable_factor_graph(g, most: int = READABLE_POSES):
    """``(graph, note)``: the factor graph itself when it has at most ``most`` poses, else the
    window of the last ``most`` poses, the landmarks their factors involve and those factors
    only, and a note saying what was left out."""
    poses = sorted(
        (v for v, d in g.nodes(data=True) if d.get("kind") == "pose"),
        key=lambda v: g.nodes[v]["time"],
    )
    if len(poses) <= most:
        return g, ""
    window = set(poses[-most:])
    factors = [f for f, d in g.nodes(data=True) if d.get("kind") == "factor"]
    kept = [f for f in factors if any(v in window for v in g[f])]
    variables = {v for f in kept for v in g[f]}
    kept = [f for f in kept if all(v in variables for v in g[f])]
    sub = g.subgraph(set(kept) | variables).copy()
    left = len(factors) - len(kept)
    return sub, f"\n(the last {most} of {len(poses)} poses; {left} older factors not drawn)"


class StageExplorer:
    """The EKF over ``world`` (a name of :data:`WORLDS` or a Dataset with known landmark ids),
    one stage at a time.  ``options`` is an :class:`~dbnslam.ekf.EKFOptions`.

    Attributes
    ----------
    index
        The stage shown (0 = the first stage); ``view`` its
        :class:`~dbnslam.ekf.stepper.StageView` (state after that stage, global frame).
    """

    def __init__(self, world: str | Dataset = "dissertation", options=None):
        if isinstance(world, str):
            world = _ALIASES.get(world, world)
            if world not in WORLDS:
                raise InvalidArgument(
                    f"StageExplorer: unknown world {world!r}; choose from {sorted(WORLDS)}"
                )
            self.world = world
            world = WORLDS[world]()
        else:
            self.world = None
        if not world.known_association:
            raise InvalidArgument(
                f"StageExplorer: dataset {world.name!r} has no landmark ids; the DBN of each "
                "stage needs them"
            )
        self.data = world
        self.options = options
        self._stepper = ekf.Stepper(world, options)
        placed_at = None
        if not models.sensor_model(world.sensor).places:  # landmarks wait for more sightings
            placed_at = _placed_at(world, options)
        # the same stages as graph operations
        self._stages = graph.ekf_stage_graphs(world, placed_at=placed_at)
        self.index = 0
        self._views: list = []
        self._reach(0)

    @property
    def num_stages(self) -> int:
        """Stages in the whole run (the DBN's count; the stepper follows the same walk)."""
        return len(self._stages)

    def _reach(self, index: int) -> None:
        while len(self._views) <= index:
            view = self._stepper.advance()
            if view is None:  # pragma: no cover - the walks are tested equal
                raise DbnslamError("StageExplorer: the run ended before the DBN's stages")
            self._views.append(view)

    @property
    def view(self):
        return self._views[self.index]

    def go_to(self, index: int):
        """Show stage ``index`` (0-based, may go back); returns its StageView."""
        if isinstance(index, bool) or not (
            isinstance(index, int | np.integer) and 0 <= index < self.num_stages
        ):
            raise InvalidArgument(
                f"StageExplorer.go_to: index must be in 0..{self.num_stages - 1}, got {index!r}"
            )
        self._reach(int(index))
        self.index = int(index)
        return self.view

    #: The panels :meth:`draw_panel` draws, by name; :meth:`figure` shows six of them.
    PANELS = (
        "dbn-directed",
        "dbn-moral",
        "dbn-eliminated",
        "scene",
        "covariance",
        "information",
        "factor-graph",
        "bayes-tree",
    )

    def draw_panel(self, ax, name: str) -> None:
        """Draw panel ``name`` (one of :attr:`PANELS`) of the current stage on ``ax``: the
        stage's DBN (directed model, after moralizing, after eliminating: figs. 2.7-2.13), the
        scene with its 95 % ellipses, the labelled covariance and normalized information of the
        state, GTSAM's factor graph and Bayes tree of the same prefix."""
        view, stage = self.view, self._stages[self.index]
        if name.startswith("dbn-"):
            which = name.removeprefix("dbn-")
            g = {"directed": stage.directed, "moral": stage.moral, "eliminated": stage.result}[
                which
            ]
            if stage.stage is Stage.ASSOCIATION and which == "eliminated":
                g = stage.moral  # association eliminates nothing
            shown, note = readable_dbn(g, stage.directed)
            pos = plotting.layout(stage.directed.subgraph(shown.nodes))
            fill = [e for e in stage.fill_in if e[0] in shown and e[1] in shown]
            title = {
                "directed": f"DBN of {stage.stage}: the model with its new directed edges",
                "moral": f"DBN of {stage.stage}, moralized",
                "eliminated": f"DBN after {stage.stage} (fill-in dashed red)",
            }[which]
            plotting.plot_dbn_on_axes(
                ax, shown, title + note, fill if which == "eliminated" else [], pos=pos
            )
        elif name == "scene":
            previous = self._views[self.index - 1] if self.index else None
            scenes.plot_scene_on_axes(ax, view, self.data, previous)
        elif name == "covariance":
            plotting.plot_state_matrix_on_axes(
                ax, view.joint.cov, view.landmark_ids, "covariance Σ"
            )
        elif name == "information":
            cov = view.joint.cov
            if not np.all(np.linalg.eigvalsh(cov) > 0):  # an anchored first pose: singular
                ax.text(0.5, 0.5, "information: Σ is singular", ha="center")
                ax.axis("off")
                return
            info = np.linalg.inv(cov)
            d = np.sqrt(np.abs(np.diag(info)))
            plotting.plot_state_matrix_on_axes(
                ax, info / np.outer(d, d), view.landmark_ids, "normalized information Σ⁻¹"
            )
        elif name == "factor-graph":
            factors, note = readable_factor_graph(graph.factor_graph(self.data.prefix(view.step)))
            plotting.plot_factor_graph_on_axes(ax, factors)
            if note:
                ax.set_title(ax.get_title() + note, fontsize="small")
        elif name == "bayes-tree":
            prefix = self.data.prefix(view.step)
            plotting.plot_bayes_tree_on_axes(ax, graph.bayes_tree(prefix, "colamd"))
        else:
            raise InvalidArgument(
                f"StageExplorer.draw_panel: unknown panel {name!r}; {self.PANELS}"
            )

    def title(self) -> str:
        """What the current stage is: its number, the stage and the step."""
        view = self.view
        return f"stage {self.index + 1} of {self.num_stages} - {view.stage} at step {view.step}"

    def figure(self, index: int | None = None):
        """The six panels of stage ``index`` (default the current one) as a Figure."""
        if index is not None:
            self.go_to(index)
        fig, axes = plt.subplots(2, 3, figsize=(17, 9.5), layout="constrained")
        names = ("dbn-eliminated", "scene", "covariance", "information", "factor-graph")
        for ax, name in zip(axes.flat, names + ("bayes-tree",), strict=True):
            self.draw_panel(ax, name)
        fig.suptitle(
            f"{self.data.name}: {self.title()}; GTSAM's factor graph and Bayes tree of the same "
            "prefix",
            fontsize="medium",
        )
        return fig

    def widget(self):
        """ipywidgets controls (world, stage slider, previous / next) and the figure."""
        import ipywidgets as widgets

        world = widgets.Dropdown(options=[(LABELS[k], k) for k in WORLDS], description="world")
        if self.world in WORLDS:
            world.value = self.world
        slider = widgets.IntSlider(0, 0, self.num_stages - 1, description="stage")
        back, forward = widgets.Button(description="previous"), widgets.Button(description="next")
        out = widgets.Output()
        explorer = self

        def show(*_):
            explorer.go_to(slider.value)
            fig = explorer.figure()
            # the figure goes into the Output widget's state, not through its capture context
            # (which needs a front end's message routing and can stall headless runners)
            out.outputs = ()
            out.append_display_data(fig)
            plt.close(fig)

        def pick_world(change):
            fresh = StageExplorer(change["new"], explorer.options)
            explorer.__dict__.update(fresh.__dict__)
            slider.max, slider.value = explorer.num_stages - 1, 0
            show()

        slider.observe(show, names="value")
        world.observe(pick_world, names="value")
        back.on_click(lambda _: setattr(slider, "value", max(slider.value - 1, 0)))
        forward.on_click(lambda _: setattr(slider, "value", min(slider.value + 1, slider.max)))
        box = widgets.VBox([widgets.HBox([world, back, forward, slider]), out])
        box.controls = {"world": world, "slider": slider, "previous": back, "next": forward}
        show()
        return box


def main(argv: list[str] | None = None) -> int:
    """Without a notebook: every stage of a world as ``stage_NN.png`` in ``--out``."""
    parser = argparse.ArgumentParser(
        prog="python -m dbnslam.explorer",
        description="The stage explorer without a notebook: draws every stage of the EKF on a "
        "world (its DBN, the scene, the covariance and information, GTSAM's factor graph and "
        "Bayes tree of the same prefix) as stage_NN.png in a folder, all or nothing.",
        epilog="worlds: " + "; ".join(f"{k}: {v}" for k, v in LABELS.items()),
    )
    parser.add_argument(
        "--world",
        default="dissertation",
        choices=list(WORLDS),
        help="the world to step through (default %(default)s)",
    )
    parser.add_argument(
        "--out",
        default="stage-explorer",
        help="the folder for the PNGs, written whole or not at all (default %(default)s)",
    )
    parser.add_argument(
        "--stages",
        default=None,
        metavar="A-B",
        help="only stages A to B (1-based, inclusive; e.g. 1-10); default: every stage",
    )
    parser.add_argument(
        "--every", type=int, default=1, metavar="N", help="every N-th of those stages"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    explorer = StageExplorer(args.world)
    try:
        chosen = stage_selection(explorer.num_stages, args.stages, args.every)
    except InvalidArgument as exc:
        parser.error(str(exc))
    check_target(args.out)
    show = False if args.no_progress else None

    def fill(tmp: Path) -> None:
        with progress_bar(len(chosen), f"stages of {args.world}", show, "figure") as bar:
            for i in chosen:
                fig = explorer.figure(i)
                fig.savefig(tmp / f"stage_{i + 1:02d}.png", dpi=80)
                plt.close(fig)
                bar.update()

    out = write_folder(args.out, fill, "stage-explorer")  # all chosen stages or nothing
    for i in chosen:
        view = explorer._views[i]
        print(out / f"stage_{i + 1:02d}.png", view.stage, view.step)
    return 0


def stage_selection(count: int, stages: str | None, every: int) -> list[int]:
    """The 0-based indices of ``stages`` (``"A-B"``, 1-based and inclusive, or one ``"A"``) of
    ``count``, every ``every``-th; :class:`~dbnslam.errors.InvalidArgument` naming what is
    wrong."""
    first, last = 1, count
    if stages is not None:
        a, sep, b = stages.partition("-")
        try:
            first, last = int(a), int(b) if sep else int(a)
        except ValueError:
            raise InvalidArgument(f"--stages {stages!r}: expected A-B, e.g. 1-10") from None
        if not 1 <= first <= last <= count:
            raise InvalidArgument(f"--stages {stages}: the world has stages 1..{count}")
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise InvalidArgument(f"--every must be a whole number >= 1, got {every!r}")
    return list(range(first - 1, last, every))


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())


def _placed_at(data, options) -> dict[int, int]:
    """``{landmark: step}``: where the EKF's state first holds each landmark (data whose one
    sighting does not place one: its sightings wait until then)."""
    run = ekf.run(data, options, joint_every=1, progress=False)
    out: dict[int, int] = {}
    for k in sorted(run.joints):
        for j in run.joints[k].landmark_ids.tolist():
            out.setdefault(int(j), k)
    return out
