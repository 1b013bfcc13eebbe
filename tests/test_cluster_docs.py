"""The page "Run it on a cluster" (docs/cluster.md) runs as written, shortened: its Dask example
on a local Dask cluster, its SLURM array script with the array index set by hand (one shard
lost to a timeout, rerun alone as the page says), its submitit example in submitit's local mode
(the SLURM code path without a cluster); and what each gives equals one call with every run."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dbnslam import compare

ROOT = Path(__file__).resolve().parents[1]
PAGE = (ROOT / "docs" / "cluster.md").read_text(encoding="utf-8")
BLOCKS = re.findall(r"^```(\w*)\n(.*?)^```", PAGE, re.S | re.M)
#: The same commands, less work: a small world, few runs, two shards.
SHORTER = (
    ('"esde", runs=200', '"loop", runs=6, steps=10'),
    ('"esde", runs=10000', '"loop", runs=6, steps=10'),
    ("--world esde --runs 10000", "--world loop --runs 6"),
    ("SHARDS=20", "SHARDS=2"),
    ("SHARDS = 20", "SHARDS = 2"),
    ("4711:4712", "4:5"),
)


def _short(text: str) -> str:
    for long, short in SHORTER:
        text = text.replace(long, short)
    return text


def _blocks(kind: str) -> list[str]:
    return [_short(body) for tag, body in BLOCKS if tag == kind]


def _whole(runs=6, **kw):
    """The whole experiment in one call (the command line's worlds are at their full length)."""
    return compare.monte_carlo("loop", runs=runs, seed=7, executor="serial", progress=False, **kw)


def test_the_page_has_the_examples_this_test_runs():
    assert len(_blocks("python")) == 2 and len(_blocks("bash")) == 3
    assert "#SBATCH --array" in _blocks("bash")[0]


@pytest.mark.slow
def test_the_dask_example_runs_on_a_local_cluster(monkeypatch, tmp_path):
    distributed = pytest.importorskip("distributed")
    monkeypatch.chdir(tmp_path)
    code = _blocks("python")[0]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster:  # fmt: skip
        code = code.replace(
            'Client("tcp://scheduler:8786")', f'Client("{cluster.scheduler_address}")'
        )
        namespace: dict = {}
        exec(compile(code, "cluster.md", "exec"), namespace)  # noqa: S102 - the page's example
        namespace["client"].close()
    mc = namespace["mc"]
    direct = _whole(estimators=("ekf", "isam2"), timeout=600, steps=10)
    for name in direct.nees:
        assert np.array_equal(mc.nees[name], direct.nees[name], equal_nan=True)


@pytest.mark.slow
def test_the_slurm_array_script_and_its_merge_run_as_written(tmp_path):
    script, merge, rerun = _blocks("bash")
    env = {**os.environ, "MPLBACKEND": "Agg", "PATH": f"{Path(sys.executable).parent}:"
           f"{os.environ['PATH']}"}  # fmt: skip
    (tmp_path / "job.sh").write_text(script)
    for task in (0, 1):  # what SLURM does: one process per array index
        done = subprocess.run(["bash", "job.sh"], cwd=tmp_path, capture_output=True, text=True,
                              env={**env, "SLURM_ARRAY_TASK_ID": str(task)})  # fmt: skip
        assert done.returncode == 0, done.stderr[-1500:]
    done = subprocess.run(["bash", "-c", merge], cwd=tmp_path, env=env, capture_output=True,
                          text=True)  # fmt: skip
    assert done.returncode == 0, done.stderr[-1500:]
    merged = compare.MonteCarloResult.load(tmp_path / "lab.mc")
    direct = _whole(estimators=("ekf", "fej-ekf", "isam2"), bound=False)
    for name in direct.nees:
        assert np.array_equal(merged.nees[name], direct.nees[name], equal_nan=True)
    # a shard whose runs were lost (here: to a timeout no run can meet), then run 4 rerun alone
    lost = script.replace("--no-progress", "--no-progress --timeout 0.001")
    (tmp_path / "job.sh").write_text(lost)
    done = subprocess.run(["bash", "job.sh"], cwd=tmp_path, capture_output=True, text=True,
                          env={**env, "SLURM_ARRAY_TASK_ID": "1"})  # fmt: skip
    assert done.returncode == 0 and "3 lost" in done.stdout, done.stderr[-800:]
    done = subprocess.run(["bash", "-c", rerun], cwd=tmp_path, env=env, capture_output=True,
                          text=True)  # fmt: skip
    assert done.returncode == 0, done.stderr[-1500:]
    assert "runs 3, 5 gave nothing" in done.stderr  # the two not rerun are said, not hidden
    table = (tmp_path / "lab-report" / "failed_runs.csv").read_text()
    assert ",3," in table and ",5," in table and ",4," not in table


@pytest.mark.slow
def test_the_submitit_example_runs_in_submitits_local_mode(monkeypatch, tmp_path):
    pytest.importorskip("submitit")
    monkeypatch.chdir(tmp_path)
    code = _blocks("python")[1].replace(
        'AutoExecutor(folder="submitit-logs")',
        'AutoExecutor(folder="submitit-logs", cluster="local")',
    )
    namespace: dict = {"__name__": "cluster_page"}
    exec(compile(code, "cluster.md", "exec"), namespace)  # noqa: S102 - the page's example
    direct = _whole(estimators=("ekf", "isam2"), bound=False, steps=10)
    mc = namespace["mc"]
    assert mc.runs == 6 and not mc.lost_runs
    for name in direct.nees:
        assert np.array_equal(mc.nees[name], direct.nees[name], equal_nan=True)
