"""Progress in the form its output can show (issue 38: bars appeared only on a terminal: none in
Jupyter, none in a CI log or a pipe, even for the README's 50-run Monte Carlo)."""

from __future__ import annotations

import sys
import types

from tqdm.notebook import tqdm as notebook_tqdm

from dbnslam import compare, progress


def test_a_pipe_gets_plain_lines_for_a_long_job(capsys, monkeypatch):
    monkeypatch.setattr(progress, "QUIET_S", 0.0)  # every job counts as long here
    monkeypatch.setattr(progress, "LINE_EVERY_S", 0.0)
    compare.monte_carlo("loop", runs=4, seed=1, estimators=("ekf",), executor="serial",
                        steps=10, bound=False)  # fmt: skip
    err = capsys.readouterr().err
    assert "\r" not in err and "\x1b" not in err  # lines, not a redrawn bar
    lines = [ln for ln in err.splitlines() if ln.startswith("monte_carlo loop")]
    assert lines[-1].startswith("monte_carlo loop: 4 runs of 1 estimators: 4/4 runs (100 %), ")
    assert len(lines) >= 2  # while it ran, and when it was done


def test_a_short_job_on_a_pipe_says_nothing(capsys):
    compare.monte_carlo("loop", runs=2, seed=1, estimators=("ekf",), executor="serial",
                        steps=5, bound=False)  # fmt: skip
    assert capsys.readouterr().err == ""


def test_jupyter_gets_the_notebook_widget(monkeypatch):
    class ZMQInteractiveShell:  # what get_ipython() returns in a Jupyter kernel
        pass

    fake = types.ModuleType("IPython")
    fake.get_ipython = lambda: ZMQInteractiveShell()
    monkeypatch.setitem(sys.modules, "IPython", fake)
    bar = progress.progress_bar(3, "runs")
    try:
        assert isinstance(bar, notebook_tqdm)
    finally:
        bar.close()
    assert not isinstance(progress.progress_bar(3, "runs", show=False), notebook_tqdm)
