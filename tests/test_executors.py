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
                                      dashboard_address=":0") as cluster, \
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


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_a_lost_dask_scheduler_fails_the_unfinished_runs_at_once_and_they_rerun(tmp_path):
    # a scheduler and a worker of their own; the scheduler is killed mid-run: the runs it held
    # fail as cancelled with its address, the finished runs are kept, the call ends (no hang),
    # and the lost runs rerun elsewhere merge to the whole call's numbers
    import os
    import subprocess
    import sys
    import threading
    import time
    from pathlib import Path

    distributed = pytest.importorskip("distributed")
    import misbehaving

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(Path(misbehaving.__file__).parent)}
    env["MISBEHAVING_NAP"] = "2"  # on that worker only: 2 s a run
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": env}
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                                  "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                                 **quiet)  # fmt: skip
    worker = None
    try:
        client = distributed.Client(address, timeout=30)
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                   "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
                                  **quiet)  # fmt: skip
        client.wait_for_workers(1, timeout=60)
        # the worker imports the toolkit and the filter first: the runs' own time is then theirs
        client.submit(__import__, "misbehaving", pure=False).result(timeout=120)
        client.submit(__import__, "dbnslam.compare", pure=False).result(timeout=120)
        kw = dict(runs=6, seed=SEED, estimators=("ekf",), progress=False, bound=False, **WORLD)
        external = {"mine": misbehaving.slow_filter}  # 2 s a run: the kill lands mid-run

        def kill_when_two_finished():
            time.sleep(9.0)  # the first run (its imports on the worker: 5 s) and one more done
            scheduler.kill()

        threading.Thread(target=kill_when_two_finished, daemon=True).start()
        t0 = time.monotonic()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            mc = compare.monte_carlo("loop", executor=client, external=external,
                                     run_range=range(6), **kw)  # fmt: skip
        took = time.monotonic() - t0
    finally:
        for process in (scheduler, worker):
            if process is not None:
                process.kill()
                process.wait(30)
    from dbnslam.parallel import SCHEDULER_LOST_S

    assert took < 9.0 + SCHEDULER_LOST_S + 10
    failed = mc.failed_runs()
    assert 0 < len(mc.lost_runs) < 6, mc.lost_runs
    assert set(failed["kind"]) == {"cancelled"}
    assert failed["reason"].str.contains(f"Dask scheduler at {address} was lost").all()
    assert any("failed in" in str(w.message) for w in caught)
    # the lost runs rerun on this machine and merged: the whole call's numbers
    clean = compare.monte_carlo("loop", executor="serial", external=external, **kw)
    reruns = [
        compare.monte_carlo("loop", executor="serial", external=external,
                            run_range=range(r, r + 1), **kw)
        for r in sorted(mc.lost_runs)
    ]  # fmt: skip
    merged = compare.MonteCarloResult.merge([mc, *reruns])
    assert not merged.lost_runs
    for name in clean.nees:
        assert np.array_equal(merged.nees[name], clean.nees[name], equal_nan=True)
