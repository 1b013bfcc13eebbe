"""The same Monte Carlo, bit for bit, wherever its runs run (issue 39, first part): the toolkit's
process pool, a ``concurrent.futures`` pool, a duck-typed executor (``submit`` and ``result``
only), submitit's local mode (SLURM's code path) and a Dask cluster; and ``--executor`` on the
command line."""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import signal
import warnings

import numpy as np
import pytest

from dbnslam import cli, compare
from dbnslam.cli_executors import slurm_options
from dbnslam.errors import DbnslamError

RUNS, SEED = 4, 21
WORLD = {"steps": 12}


def _mc(executor):
    return compare.monte_carlo("loop", runs=RUNS, seed=SEED, estimators=("ekf", "isam2"),
                               executor=executor, progress=False, bound=False, **WORLD)  # fmt: skip


@pytest.fixture(scope="module")
def serial():
    return _mc("serial")


def _same(a, b):
    for name in a.nees:
        assert np.array_equal(a.nees[name], b.nees[name], equal_nan=True), name
        assert np.array_equal(a.errors[name], b.errors[name], equal_nan=True), name
        assert np.array_equal(a.claimed_mean(name), b.claimed_mean(name), equal_nan=True), name
    cols = ["anees", "frac_outside", "nci", "inclination", "pos_rmse"]
    assert a.credibility()[cols].equals(b.credibility()[cols])


class _Eager:
    """Anything with ``submit``: runs the task at once; its future has ``result`` only."""

    class _Done:
        def __init__(self, value):
            self.value = value

        def result(self):
            return self.value

    def submit(self, fn, *args):
        return self._Done(fn(*args))


def test_the_process_pool_a_futures_pool_and_a_duck_typed_executor_agree_bit_for_bit(serial):
    _same(_mc(None), serial)
    context = multiprocessing.get_context("fork")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=context) as pool:
        _same(_mc(pool), serial)
    _same(_mc(_Eager()), serial)


@pytest.mark.slow
def test_submitits_local_mode_agrees_bit_for_bit(serial, tmp_path):
    import submitit  # in the test extras

    executor = submitit.AutoExecutor(folder=str(tmp_path / "logs"), cluster="local")
    executor.update_parameters(timeout_min=10)
    _same(_mc(executor), serial)


@pytest.mark.slow
def test_a_dask_cluster_agrees_bit_for_bit(serial):
    import distributed

    previous = signal.getsignal(signal.SIGINT)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Dask's own notes
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      dashboard_address=None) as cluster, \
                distributed.Client(cluster) as client:  # fmt: skip
            got = _mc(client)
    signal.signal(signal.SIGINT, previous)
    _same(got, serial)


def test_slurm_options_pass_through_as_submitit_names_them():
    assert slurm_options("partition=gpu,time=60,mem_gb=4,timeout_min=30") == {
        "slurm_partition": "gpu", "slurm_time": 60, "mem_gb": 4, "timeout_min": 30
    }  # fmt: skip
    with pytest.raises(DbnslamError, match="expected KEY=VALUE"):
        slurm_options("partition")


@pytest.mark.slow
def test_the_command_line_runs_on_submitits_local_mode(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    args = ["consistency", "--world", "loop", "--runs", "4", "--estimators", "ekf",
            "--no-progress", "--out", "lab"]  # fmt: skip
    assert cli.main([*args, "--executor", "submitit-local"]) == 0
    on_submitit = (tmp_path / "lab" / "consistency.csv").read_text()
    assert (tmp_path / "lab-submitit").is_dir()  # its job logs, beside the lab
    assert cli.main([*args, "--executor", "serial"]) == 0
    assert (tmp_path / "lab" / "consistency.csv").read_text().split("\n")[1].split(",")[:4] == \
        on_submitit.split("\n")[1].split(",")[:4]  # fmt: skip
    capsys.readouterr()
    assert cli.main([*args, "--executor", "sge"]) == 1
    assert (
        "--executor 'sge': choose from local, serial, dask://HOST:PORT" in capsys.readouterr().err
    )
    assert cli.main([*args, "--slurm", "partition=x"]) == 1
    assert "--slurm goes with --executor slurm" in capsys.readouterr().err
