"""The four stages of the dissertation's EKF-SLAM step (Wang 2004, sec. 2.2), named once.

Every part of the toolkit that speaks of a stage (the EKF's step generator, the DBN's stage
graphs, the figures, the explorer, the timing columns) uses these members.  ``Stage`` is a
``str`` enum, so a member compares equal to its text (``Stage.UPDATE == "update"``).

>>> [str(s) for s in Stage]
['initialization', 'prediction', 'data association', 'update']
>>> Stage.ASSOCIATION.figure
'2.11'
"""

from __future__ import annotations

from enum import Enum

__all__ = ["STEP_ORDER", "Stage"]


class Stage(str, Enum):
    """A stage of section 2.2, with its text as value; :attr:`figure` is the number of the
    dissertation's figure of its DBN, :attr:`scene` that of its spatial figure."""

    INITIALIZATION = "initialization"  # eqs. 2.16-2.19, figs. 2.6-2.7
    PREDICTION = "prediction"  # eqs. 2.20-2.22, figs. 2.8-2.9
    ASSOCIATION = "data association"  # figs. 2.10-2.11
    UPDATE = "update"  # eqs. 2.23-2.29, figs. 2.12-2.13

    def __str__(self) -> str:
        return self.value

    @property
    def key(self) -> str:
        """A one-word name for columns and files: ``initialization``, ``prediction``,
        ``association``, ``update``."""
        return self.value.split()[-1]

    @property
    def figure(self) -> str:
        """The dissertation's figure of this stage's DBN (2.7, 2.9, 2.11, 2.13)."""
        return _FIGURES[self][1]

    @property
    def scene(self) -> str:
        """The dissertation's spatial figure of this stage (2.6, 2.8, 2.10, 2.12)."""
        return _FIGURES[self][0]


_FIGURES = {
    Stage.INITIALIZATION: ("2.6", "2.7"),
    Stage.PREDICTION: ("2.8", "2.9"),
    Stage.ASSOCIATION: ("2.10", "2.11"),
    Stage.UPDATE: ("2.12", "2.13"),
}

#: The order the stages run in within one step ``k >= 1`` (step 0 only initializes), which is
#: also the column order of :attr:`dbnslam.ekf.EKFResult.stage_seconds`.
STEP_ORDER = (Stage.PREDICTION, Stage.ASSOCIATION, Stage.UPDATE, Stage.INITIALIZATION)
