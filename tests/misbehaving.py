"""Outside filters that misbehave on chosen runs, keyed by the simulated world's seed: the
tests of worker deaths, hangs and exceptions (tests/test_workers.py).  Module-level so that a
process pool or a Dask worker can import them."""

from __future__ import annotations

import os
import signal
import sys
import time

import dbnslam as ds

#: What to do on the world with this seed; set by the test (inherited by forked workers).
PLAN: dict[int, str] = {}


def act(how: str) -> None:
    if how == "os._exit":
        os._exit(7)
    if how == "sys.exit":
        sys.exit(3)
    if how == "sigkill":
        os.kill(os.getpid(), signal.SIGKILL)
    if how == "raise":
        raise RuntimeError("my filter gave up")
    if how == "sleep":
        time.sleep(120)


def filter_on(data):
    """The toolkit's EKF, except on the worlds :data:`PLAN` names."""
    how = PLAN.get(int(data.metadata["seed"]))
    if how is not None:
        act(how)
    return ds.ekf.run(data).estimate("mine")


def square(task):
    """``task ** 2``, or ``act(task)`` for a string task (run_tasks' own tests)."""
    if isinstance(task, str):
        act(task)
    return task**2


def bad(how):
    """A filter that always does ``how`` (the check's tests)."""

    def f(data):
        act(how)
        return ds.ekf.run(data).estimate("mine")

    return f


def slow_filter(data):
    """The toolkit's EKF after a nap of ``$MISBEHAVING_NAP`` seconds (none when unset): where
    it is set (a Dask worker of the test's own), a run long enough to be caught mid-way."""
    time.sleep(float(os.environ.get("MISBEHAVING_NAP", "0")))
    return ds.ekf.run(data).estimate("mine")
