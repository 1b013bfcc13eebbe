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

from . import datasets, ekf, graph, plotting, scenes
from .datasets import Dataset
from .errors import DbnslamError, InvalidArgument
from .outputs import check_target, write_folder
from .stage import Stage

__all__ = ["LABELS", "WORLDS", "StageExplorer", "main"]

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
        self._stages = graph.ekf_stage_graphs(world)  # the same stages as graph operations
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

    def figure(self, index: int | None = None):
        """The six panels of stage ``index`` (default the current one) as a Figure."""
        if index is not None:
            self.go_to(index)
        view, stage = self.view, self._stages[self.index]
        previous = self._views[self.index - 1] if self.index else None
        fig, axes = plt.subplots(2, 3, figsize=(17, 9.5), layout="constrained")
        pos = plotting.layout(stage.directed)
        last = stage.result if stage.stage is not Stage.ASSOCIATION else stage.moral
        plotting.plot_dbn_on_axes(
            axes[0, 0],
            last,
            f"DBN after {stage.stage} (fill-in dashed red)",
            stage.fill_in,
            pos=pos,
        )
        scenes.plot_scene_on_axes(axes[0, 1], view, self.data, previous)
        cov = view.joint.cov
        plotting.plot_state_matrix_on_axes(axes[0, 2], cov, view.landmark_ids, "covariance Σ")
        info = np.linalg.inv(cov) if np.all(np.linalg.eigvalsh(cov) > 0) else None
        if info is None:  # an anchored first pose has a singular covariance
            axes[1, 0].text(0.5, 0.5, "information: Σ is singular", ha="center")
            axes[1, 0].axis("off")
        else:
            d = np.sqrt(np.abs(np.diag(info)))
            plotting.plot_state_matrix_on_axes(
                axes[1, 0], info / np.outer(d, d), view.landmark_ids, "normalized information Σ⁻¹"
            )
        prefix = self.data.prefix(view.step)
        plotting.plot_factor_graph_on_axes(axes[1, 1], graph.factor_graph(prefix))
        plotting.plot_bayes_tree_on_axes(axes[1, 2], graph.bayes_tree(prefix, "colamd"))
        fig.suptitle(
            f"{self.data.name}: stage {self.index + 1} of {self.num_stages} - {view.stage} at "
            f"step {view.step}; GTSAM's factor graph and Bayes tree of the same prefix",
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
    args = parser.parse_args(argv)
    check_target(args.out)
    explorer = StageExplorer(args.world)

    def fill(tmp: Path) -> None:
        for i in range(explorer.num_stages):
            fig = explorer.figure(i)
            fig.savefig(tmp / f"stage_{i + 1:02d}.png", dpi=80)
            plt.close(fig)

    out = write_folder(args.out, fill, "stage-explorer")  # all stages or nothing
    for i, view in enumerate(explorer._views):
        print(out / f"stage_{i + 1:02d}.png", view.stage, view.step)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
