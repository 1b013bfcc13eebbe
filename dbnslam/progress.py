"""The one progress bar of every long job (the estimators' runs, Monte Carlo and sweeps, figures
and reports), in the form its output can show (``show=None``, the default):

* on a terminal, tqdm's bar on stderr, left on screen when done with its count and total time;
* in Jupyter, tqdm's notebook widget (``ipywidgets``; tqdm's text bar without it);
* on a pipe or a file (a CI log, ``2> log``), plain lines: none for a job done within
  :data:`QUIET_S` seconds, then ``label: 12/50 runs (24 %), 10.2 s`` at most every
  :data:`LINE_EVERY_S` seconds and a last line with the count and the total time;
* ``show=False``: nothing; ``show=True``: tqdm's bar wherever stderr goes.
"""

from __future__ import annotations

import sys
import time

from tqdm import tqdm

__all__ = ["LINE_EVERY_S", "QUIET_S", "progress_bar"]

#: A job done within this many seconds prints no line on a pipe.
QUIET_S = 5.0
#: Seconds between two lines on a pipe.
LINE_EVERY_S = 30.0


def _in_notebook() -> bool:
    """Whether this runs in a Jupyter kernel (IPython's ZMQ shell)."""
    shell = sys.modules.get("IPython")
    try:
        ip = shell.get_ipython() if shell is not None else None
    except Exception:  # noqa: BLE001 - any IPython oddity: not a notebook
        return False
    return ip is not None and type(ip).__name__ == "ZMQInteractiveShell"


class _Lines:
    """The bar's interface (``update``, ``set_postfix_str``, ``close``, a context manager) as
    plain lines on stderr (module docstring)."""

    def __init__(self, total: int, description: str, unit: str):
        self.total, self.description, self.unit = total, description, unit
        self.n, self.postfix = 0, ""
        self.start = self.last = time.monotonic()
        self.said = self.closed = False

    def _line(self, now: float) -> None:
        share = f" ({100 * self.n / self.total:.0f} %)" if self.total else ""
        extra = f", {self.postfix}" if self.postfix else ""
        print(f"{self.description}: {self.n}/{self.total} {self.unit}s{share}, "
              f"{now - self.start:.1f} s{extra}", file=sys.stderr, flush=True)  # fmt: skip
        self.last, self.said = now, True

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.monotonic()
        if now - self.start >= QUIET_S and (not self.said or now - self.last >= LINE_EVERY_S):
            self._line(now)

    def set_postfix_str(self, text: str = "", refresh: bool = True) -> None:
        self.postfix = text

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        now = time.monotonic()
        if self.said or now - self.start >= QUIET_S:
            self._line(now)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def progress_bar(total: int, description: str, show: bool | None = None, unit: str = "step"):
    r"""A counter of ``total`` ``unit``\ s on stderr, in the form its output can show (module
    docstring); ``show=None`` picks it, ``False`` hides it, ``True`` forces tqdm's bar."""
    if show is None:
        if _in_notebook():
            try:
                import ipywidgets  # noqa: F401 - tqdm's notebook widget needs it
                from tqdm.notebook import tqdm as notebook_tqdm

                return notebook_tqdm(total=total, desc=description, unit=unit, leave=True)
            except ImportError:
                show = True
        elif sys.stderr is not None and sys.stderr.isatty():
            show = True
        else:
            return _Lines(total, description, unit)
    return tqdm(
        total=total,
        desc=description,
        unit=unit,
        file=sys.stderr,
        disable=not show,
        mininterval=0.5,
        leave=True,
    )
