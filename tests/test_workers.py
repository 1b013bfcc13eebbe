"""A worker that exits, is killed, raises or never returns is a failed run with its reason,
never a hang or the end of the others (issue 38: a user's ``sys.exit``/``os._exit`` or an
OOM kill left ``consistency`` and ``monte_carlo`` waiting forever; a function that never
returned hung ``consistency`` and ``check``)."""

from __future__ import annotations

import signal
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from dbnslam import cli, compare, parallel
from dbnslam.compare import CompareError

sys.path.insert(0, str(Path(__file__).parent))
import misbehaving  # noqa: E402

HOW = ["os._exit", "sys.exit", "sigkill", "raise", "sleep"]
KIND = {"os._exit": "died", "sys.exit": "died", "sigkill": "died", "raise": "raised",
        "sleep": "timeout"}  # fmt: skip
REASON = {
    "os._exit": "exited with status 7",
    "sys.exit": "exited with status 3",
    "sigkill": "killed by SIGKILL",
    "raise": "RuntimeError: my filter gave up",
    "sleep": "past the timeout of 4 s",
}


@pytest.mark.parametrize("how", HOW)
def test_a_task_that_misbehaves_fails_alone_on_the_process_pool(how):
    tasks = [1, 2, how, 4, 5, 6]
    t0 = time.monotonic()
    out = parallel.run_tasks(misbehaving.square, tasks, None, False, timeout=4, workers=2)
    assert time.monotonic() - t0 < 60
    assert [out[i] for i in (0, 1, 3, 4, 5)] == [1, 4, 16, 25, 36]  # the others all finished
    failure = out[2]
    assert isinstance(failure, parallel.TaskFailure)
    assert (failure.index, failure.kind) == (2, KIND[how])
    assert REASON[how] in failure.reason


RUNS, SEED = 6, 11


@pytest.fixture
def plan():
    seeds = compare.run_seeds(SEED, RUNS)
    yield seeds
    misbehaving.PLAN.clear()


@pytest.mark.parametrize("how", HOW)
def test_monte_carlo_counts_the_run_a_worker_lost_and_finishes_the_others(how, plan):
    seeds = plan
    misbehaving.PLAN.update({seeds[1]: how, seeds[4]: how})
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        mc = compare.monte_carlo(
            "loop", runs=RUNS, seed=SEED, estimators=("ekf",), external={"mine":
            misbehaving.filter_on}, progress=False, bound=False, timeout=4, steps=15,
        )  # fmt: skip
    said = [str(w.message) for w in said]
    assert any(m.startswith("monte_carlo: mine failed in 2 of 6 runs") for m in said), said
    assert not any("batch optimum failed its check" in m for m in said), said  # not that
    failed = mc.failed_runs()
    mine = failed[failed["estimator"] == "mine"]
    assert mine["run"].tolist() == [1, 4]
    assert mine["seed"].tolist() == [seeds[1], seeds[4]]
    assert set(mine["kind"]) == {KIND[how]}
    assert all(REASON[how] in r for r in mine["reason"])
    table = mc.credibility()
    assert table.loc["mine", "runs_used"] == 4 and table.loc["mine", "failed_runs"] == 2
    # the others' numbers are those of the EKF (mine is the EKF) on the runs that ran
    ran = [0, 2, 3, 5]
    assert table.loc["mine", "anees"] == pytest.approx(np.mean(mc.nees["ekf"][ran, 1:]))
    # the band is that of the runs behind the average (chi-square, 3 dof, 4 runs)
    from scipy import stats

    lo, hi = stats.chi2.ppf([0.025, 0.975], 3 * 4) / 4
    assert (table.loc["mine", "anees_lo"], table.loc["mine", "anees_hi"]) == pytest.approx((lo, hi))
    if KIND[how] != "raised":  # a whole run lost: no estimator has it
        assert table.loc["ekf", "runs_used"] == 4
    else:
        assert table.loc["ekf", "runs_used"] == RUNS


def test_the_command_line_lab_survives_a_worker_that_exits(tmp_path, monkeypatch, capsys, plan):
    seeds = plan
    (tmp_path / "exits_on_one_run.py").write_text(
        "import os\nimport dbnslam as ds\n\n\ndef f(data):\n"
        f"    if data.metadata['seed'] == {seeds[2]}:\n        os._exit(9)\n"
        "    return ds.ekf.run(data).estimate('mine')\n",
        encoding="utf-8",
    )
    monkeypatch.chdir(tmp_path)
    args = ["consistency", "--world", "loop", "--runs", str(RUNS), "--seed", str(SEED)]
    args += ["--estimators", "ekf", "--estimate", "mine=exits_on_one_run:f", "--no-progress"]
    code = cli.main([*args, "--timeout", "30", "--out", "lab"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "exited with status 9" in err
    rows = (tmp_path / "lab" / "failed_runs.csv").read_text().splitlines()
    assert any(",died," in r and str(seeds[2]) in r for r in rows[1:]), rows


@pytest.mark.parametrize("how", ["os._exit", "sys.exit", "sigkill", "raise", "sleep"])
def test_the_check_ends_a_filter_that_misbehaves_with_one_clear_error(how):
    t0 = time.monotonic()
    with pytest.raises(CompareError, match="external estimator 'mine'") as info:
        compare.model_check(misbehaving.bad(how), "loop", name="mine", timeout=4)
    assert time.monotonic() - t0 < 60
    assert REASON[how] in str(info.value)


def test_the_check_command_has_a_timeout(tmp_path, monkeypatch, capsys):
    source = "import time\n\n\ndef f(data):\n    time.sleep(120)\n"
    (tmp_path / "sleeps_forever.py").write_text(source, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    t0 = time.monotonic()
    code = cli.main(["check", "--estimate", "mine=sleeps_forever:f", "--timeout", "3"])
    assert time.monotonic() - t0 < 60
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1, err
    assert "past the timeout of 3 s" in err[0]
    assert cli.main(["check", "--estimate", "mine=sleeps_forever:f", "--timeout", "0"]) == 2


@pytest.mark.slow
def test_on_dask_a_lost_or_stuck_task_fails_alone():
    import cloudpickle
    import distributed

    cloudpickle.register_pickle_by_value(misbehaving)  # the workers need not import tests/
    previous = signal.getsignal(signal.SIGINT)  # Dask may take it over: given back below
    tasks = [1, "os._exit", 2, "raise", 4, "sleep"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Dask's own notes (ports in use, closing workers)
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      dashboard_address=":0") as cluster, \
                distributed.Client(cluster) as client:  # fmt: skip
            out = parallel.run_tasks(misbehaving.square, tasks, client, False, timeout=15)
    signal.signal(signal.SIGINT, previous)
    assert [out[i] for i in (0, 2, 4)] == [1, 4, 16]  # the others all finished
    kinds = {tasks[i]: out[i].kind for i in (1, 3, 5) if isinstance(out[i], parallel.TaskFailure)}
    assert kinds == {"os._exit": "raised", "raise": "raised", "sleep": "timeout"}
    assert "my filter gave up" in out[3].reason
