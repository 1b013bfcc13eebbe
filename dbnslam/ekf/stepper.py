"""Stepping through :func:`dbnslam.ekf.run` one stage at a time (the stage explorer's engine).

>>> import dbnslam as ds
>>> stepper = ds.ekf.Stepper(ds.datasets.load("dissertation"))
>>> [(str(view.stage), view.step) for view in stepper][:4]
[('initialization', 0), ('prediction', 1), ('data association', 1), ('update', 1)]

The stepper drives the very generator :meth:`~dbnslam.ekf.Filter.step` that :func:`run`
exhausts at every step, so after any stage its state is the run's state at that point, bit for
bit.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from ..datasets import Dataset
from ..errors import EKFError, EKFOptionError
from ..joint import JointGaussian
from ..stage import Stage
from .filter import Filter
from .options import EKFOptions
from .state import EKFState

__all__ = ["StageView", "Stepper"]


@dataclass(frozen=True, eq=False)
class StageView:
    """The filter right after one stage.

    ``stage`` is a :class:`~dbnslam.stage.Stage` (initialization, prediction, data
    association, update; it compares equal to its text); ``step`` the time step; ``outcome``
    what the stage returned (:class:`~dbnslam.ekf.Prediction`; a list of
    :class:`~dbnslam.ekf.AssociationRecord`, :class:`~dbnslam.ekf.Update` or
    :class:`~dbnslam.ekf.Initialization`); ``joint`` the state's mean ``(n,)`` and covariance
    ``(n, n)`` after it (global frame; robot, then landmarks in order of first sighting).
    ``measurements`` are the rows of the dataset's measurements taken at this step;
    ``waiting`` ``{landmark: (poses (n, 3), bearings (n,))}`` the bearing-only landmarks whose
    sightings wait in clones of their poses (:meth:`Filter.waiting
    <dbnslam.ekf.Filter.waiting>`; empty for other data).
    """

    stage: Stage
    step: int
    outcome: object
    joint: JointGaussian
    measurements: slice
    waiting: dict = field(default_factory=dict)

    @property
    def landmark_ids(self) -> np.ndarray:
        return self.joint.landmark_ids


class Stepper:
    """The EKF over ``data``, advanced one stage at a time.

    ``options`` is an :class:`~dbnslam.ekf.EKFOptions` (default the dissertation's EKF), as
    :func:`dbnslam.ekf.run` takes it.  Iterating yields a
    :class:`StageView` after every stage; :meth:`advance` gives the next one (``None`` at the
    end), :meth:`run_to` finishes every stage up to and including step ``k``.

    Raises
    ------
    EKFOptionError
        for options that are not an EKFOptions or do not fit ``data``.
    """

    def __init__(self, data: Dataset, options: EKFOptions | None = None):
        self.data = data
        self.filter = Filter(data, options, where="ekf.Stepper")
        self.options = self.filter.options
        self.state: EKFState = self.filter.state
        self.step = -1  # the last step whose stages have started
        self.history: list[StageView] = []
        self._current: Iterator | None = None

    def _view(self, stage: Stage, outcome) -> StageView:
        joint = self.filter.joint(self.step)
        rows, waiting = self.data.measurement_slice(self.step), self.filter.waiting()
        view = StageView(stage, self.step, outcome, joint, rows, waiting)
        self.history.append(view)
        return view

    def _next_or_stop(self):
        """The next ``(stage, outcome)`` of the current step, or ``None`` when it is done."""
        try:
            return next(self._current)
        except StopIteration:
            self._current = None
            return None
        except EKFError as exc:
            k = self.step
            raise EKFError(f"step {k} (pose id {self.data.pose_ids[k]}): {exc}") from None

    def _begin(self) -> None:
        self.step += 1
        self._current = self.filter.step(self.step)

    def advance(self) -> StageView | None:
        """Run the next stage and return the filter after it; ``None`` when the data end."""
        with np.errstate(over="ignore", invalid="ignore"):  # as in run: finiteness is checked
            while True:
                if self._current is not None and (item := self._next_or_stop()) is not None:
                    return self._view(*item)
                if self.step >= self.data.num_steps:
                    return None
                self._begin()

    def __iter__(self) -> Iterator[StageView]:
        while (view := self.advance()) is not None:
            yield view

    @property
    def finished_step(self) -> int:
        """The last step all of whose stages have run (-1 before the first)."""
        return self.step if self._current is None else self.step - 1

    def run_to(self, k: int) -> JointGaussian:
        """Finish every stage up to and including step ``k``; the joint after it (what
        ``ekf.run(data.prefix(k)).final`` holds)."""
        if isinstance(k, bool) or not (
            isinstance(k, int | np.integer) and 0 <= k <= self.data.num_steps
        ):
            raise EKFOptionError(
                f"ekf.Stepper.run_to: k must be a step in 0..{self.data.num_steps}, got {k!r}"
            )
        if k < self.finished_step:
            raise EKFOptionError(
                f"ekf.Stepper.run_to({k}): step {self.finished_step} is done already; "
                "a stepper only moves forward (make a new one)"
            )
        with np.errstate(over="ignore", invalid="ignore"):
            while self.finished_step < k:
                if self._current is None:
                    self._begin()
                while (item := self._next_or_stop()) is not None:
                    self._view(*item)
        return self.filter.joint(k)
