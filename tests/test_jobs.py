"""Estimators side by side (issue 40, part 2): ``compare(jobs=2)`` runs iSAM2 in a process of its
own beside the EKF and batch, with the numbers of one after another bit for bit; an error or a
death there is the same error as here, or a failed estimator where failures are recorded."""

from __future__ import annotations

import os

import numpy as np
import pytest

from dbnslam import cli, compare, datasets, graph
from dbnslam.compare.builtins import run_builtins
from dbnslam.errors import DbnslamError, GraphError


@pytest.fixture(scope="module")
def data():
    return datasets.simulate("loop", seed=4, steps=40)


def _arrays(est):
    return [est.pose_mean, est.pose_cov, est.landmark_mean, est.landmark_cov, est.final_cov]


def test_a_comparison_with_isam2_beside_the_others_is_the_same_bit_for_bit(data):
    one = compare.compare(data, progress=False, jobs=1)
    two = compare.compare(data, progress=False, jobs=2)
    assert one.beside == () and two.beside == ("isam2",)
    assert list(one.estimates) == list(two.estimates)
    for name in one.estimates:
        for a, b in zip(_arrays(one.estimates[name]), _arrays(two.estimates[name]), strict=True):
            assert (a is None and b is None) or np.array_equal(a, b, equal_nan=True), name
    timing = [c for c in one.summary.columns if "runtime" in c or c.endswith("_s")]
    assert one.summary.drop(columns=timing).equals(two.summary.drop(columns=timing))
    assert one.per_step.equals(two.per_step)


def test_without_ids_every_smoother_waits_for_the_ekf(data):
    blind = datasets.simulate("loop", seed=4, steps=30, known_association=False)
    runs = run_builtins(("ekf", "isam2", "batch"), blind, progress=False, jobs=2)
    assert runs.beside == ()  # they replay the EKF's association


def _raising(original):
    def smooth(data, method, **kw):
        if method == "isam2":
            raise GraphError("planted: isam2 gave up")
        return original(data, method, **kw)

    return smooth


def _exiting(original):
    def smooth(data, method, **kw):
        if method == "isam2":
            os._exit(7)
        return original(data, method, **kw)

    return smooth


def test_an_error_beside_is_the_same_error_and_a_death_is_said(data, monkeypatch):
    # the worker is forked from here: it runs the patched smoother
    monkeypatch.setattr(graph, "smooth", _raising(graph.smooth))
    with pytest.raises(GraphError, match="planted: isam2 gave up"):
        run_builtins(("ekf", "isam2"), data, progress=False, jobs=2)
    failures: dict = {}
    runs = run_builtins(("ekf", "isam2"), data, progress=False, jobs=2, failures=failures)
    assert list(runs.estimates) == ["ekf"] and "planted" in failures["isam2"]["error"]
    monkeypatch.undo()
    monkeypatch.setattr(graph, "smooth", _exiting(graph.smooth))
    with pytest.raises(DbnslamError, match="isam2: the worker running it exited with status 7"):
        run_builtins(("ekf", "isam2"), data, progress=False, jobs=2)


def test_jobs_is_checked(data, capsys):
    with pytest.raises(DbnslamError, match="jobs must be a whole number >= 1"):
        compare.compare(data, jobs=0)
    assert cli.main(["compare", "--jobs", "0", "--no-progress"]) == 1
    assert "--jobs must be at least 1" in capsys.readouterr().err


def test_the_default_runs_beside_only_where_processes_fork(data, monkeypatch):
    import multiprocessing

    monkeypatch.setattr(multiprocessing, "get_start_method", lambda *a, **k: "spawn")
    assert compare.compare(data, ("ekf", "isam2"), progress=False).beside == ()
    monkeypatch.setattr(multiprocessing, "get_start_method", lambda *a, **k: "fork")
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    assert compare.compare(data, ("ekf", "isam2"), progress=False).beside == ("isam2",)
