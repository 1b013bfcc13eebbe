"""The one progress bar of every long job (the estimators' runs, Monte Carlo and sweeps, figures
and reports): tqdm on stderr, by default only when stderr is a terminal (so notebooks, pipes
and CI stay quiet), left on screen when done with its count and total time, so a user sees what
took how long."""

from __future__ import annotations

import sys

from tqdm import tqdm

__all__ = ["progress_bar"]


def progress_bar(
    total: int, description: str, show: bool | None = None, unit: str = "step"
) -> tqdm:
    r"""A counter of ``total`` ``unit``\ s; ``show=None`` shows it only on a terminal."""
    show = sys.stderr.isatty() if show is None else show
    return tqdm(
        total=total,
        desc=description,
        unit=unit,
        file=sys.stderr,
        disable=not show,
        mininterval=0.5,
        leave=True,
    )
