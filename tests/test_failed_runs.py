"""An estimator that raises fails its run, not the table; a grid point that fails as a whole
leaves the others complete (issue: a factory that raises ended `dbnslam consistency` with a
49-line traceback naming neither the estimator nor the run)."""

from __future__ import annotations

import numpy as np
import pytest

import dbnslam as ds
from dbnslam import cli, compare
from dbnslam.compare import CompareError
from dbnslam.errors import RunWarning

RUNS, SEED = 8, 3


def picky(data):
    """An outside filter that raises on worlds whose first odometry drifts left."""
    if data.odometry[0, 1] > 0:
        raise ValueError("my filter cannot drift left")
    return ds.ekf.run(data).estimate("picky")


def _lefts():
    return [
        i
        for i, s in enumerate(compare.run_seeds(SEED, RUNS))
        if ds.datasets.simulate("loop", seed=s, steps=20).odometry[0, 1] > 0
    ]


def test_the_runs_an_outside_filter_fails_are_counted_named_and_left_out():
    failing = _lefts()
    assert 0 < len(failing) < RUNS  # the test needs both kinds of runs
    with pytest.warns(RunWarning, match=r"picky failed in \d of 8 runs, first in run \d+ \(seed"):
        mc = compare.monte_carlo(
            "loop", runs=RUNS, seed=SEED, estimators=("ekf",), executor="serial",
            external={"picky": picky}, steps=20,
        )  # fmt: skip
    failed = mc.failed_runs()
    assert failed["run"].tolist() == failing
    assert failed["seed"].tolist() == [compare.run_seeds(SEED, RUNS)[i] for i in failing]
    assert (failed["reason"] == "CompareError: external estimator 'picky' raised "
            "ValueError: my filter cannot drift left").all()  # fmt: skip
    assert "my filter cannot drift left" in failed["traceback"].iloc[0]
    table = mc.credibility()
    assert table.loc["picky", "failed_runs"] == len(failing)
    assert table.loc["ekf", "failed_runs"] == 0
    # the runs it ran: picky is the EKF, so its averages are the EKF's over those runs
    ran = np.setdiff1d(np.arange(RUNS), failing)
    assert table.loc["picky", "anees"] == pytest.approx(np.mean(mc.nees["ekf"][ran, 1:]))
    assert mc.verdicts().loc["picky", "verdict"] in {"consistent", "over-confident"}


def test_the_command_line_says_one_line_and_the_traceback_with_debug(tmp_path, monkeypatch, capsys):
    (tmp_path / "mine.py").write_text(
        "import dbnslam as ds\n\n\ndef picky(data):\n"
        "    if data.odometry[0, 1] > 0:\n        raise ValueError('my filter cannot drift left')\n"
        "    return ds.ekf.run(data).estimate('picky')\n",
        encoding="utf-8",
    )
    monkeypatch.chdir(tmp_path)
    args = ["consistency", "--world", "loop", "--runs", str(RUNS), "--seed", str(SEED)]
    args += ["--estimators", "ekf", "--estimate", "picky=mine:picky", "--no-progress"]
    assert cli.main([*args, "--out", "lab"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dbnslam: warning: monte_carlo: picky failed")
    assert "seed" in err[0] and "my filter cannot drift left" in err[0]
    assert (tmp_path / "lab" / "failed_runs.csv").is_file()
    assert cli.main([*args, "--out", "lab", "--debug"]) == 0
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "mine.py" in err


def test_a_grid_point_that_fails_as_a_whole_leaves_the_others(tmp_path, monkeypatch, capsys):
    real = compare.consistency.__globals__["monte_carlo"]
    calls = []

    def flaky(*args, **kwargs):  # the second point's cluster is lost, say
        calls.append(kwargs["options"]["isam2"].relinearize_threshold)
        if len(calls) == 2:
            raise CompareError("the scheduler went away")
        return real(*args, **kwargs)

    monkeypatch.setitem(compare.consistency.__globals__, "monte_carlo", flaky)
    args = ["consistency", "--world", "loop", "--runs", "4", "--estimators", "ekf", "isam2"]
    args += ["--sweep", "isam2.relinearize_threshold=0.1,0.01,0.001", "--no-progress"]
    assert cli.main([*args, "--out", str(tmp_path / "lab")]) == 1
    table = __import__("pandas").read_csv(tmp_path / "lab" / "consistency.csv")
    assert len(table) == 6
    failed = table[table["isam2.relinearize_threshold"] == 0.01]
    assert failed["error"].str.contains("the scheduler went away").all()
    assert failed["anees"].isna().all()
    assert table[table["isam2.relinearize_threshold"] != 0.01]["anees"].notna().all()
    err = capsys.readouterr().err
    assert "isam2.relinearize_threshold=0.01: CompareError: the scheduler" in err


def test_compare_takes_an_estimator_as_module_function_and_says_when_it_raises(
    tmp_path, monkeypatch, capsys
):
    (tmp_path / "mine_cmp.py").write_text(
        "import dbnslam as ds\n\n\ndef good(data):\n    return ds.ekf.run(data).estimate('x')\n\n"
        "def bad(data):\n    raise RuntimeError('boom')\n",
        encoding="utf-8",
    )
    monkeypatch.chdir(tmp_path)
    base = ["compare", "--dataset", "dissertation", "--estimators", "ekf", "--no-progress"]
    assert cli.main([*base, "--estimate", "mine=mine_cmp:good", "--out", "r"]) == 0
    summary = __import__("pandas").read_csv(tmp_path / "r" / "summary.csv")
    assert "mine" in summary["estimator"].values
    capsys.readouterr()
    assert cli.main([*base, "--estimate", "mine=mine_cmp:bad", "--out", "r2"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["dbnslam: error: external estimator 'mine' raised RuntimeError: boom"]
    assert not (tmp_path / "r2").exists()
    assert cli.main(["check", "--estimate", "mine=x.npz"]) == 1
    assert "an estimate file is of one dataset" in capsys.readouterr().err
