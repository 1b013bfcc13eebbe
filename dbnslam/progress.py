"""The progress bar both estimators show on long runs: tqdm on stderr, by default only when
stderr is a terminal (so notebooks, pipes and CI stay quiet)."""

from __future__ import annotations

import sys

from tqdm import tqdm

__all__ = ["progress_bar"]


def progress_bar(total: int, description: str, show: bool | None = None) -> tqdm:
    """A step counter; ``show=None`` shows it only on a terminal."""
    show = sys.stderr.isatty() if show is None else show
    return tqdm(
        total=total,
        desc=description,
        unit="step",
        file=sys.stderr,
        disable=not show,
        mininterval=0.5,
        leave=False,
    )
