"""Long chains never crash the process: GTSAM's recursive elimination runs on a deep stack
(``graph/stack.py``), and a problem beyond what it holds is refused before GTSAM is called."""

from __future__ import annotations

import resource
import subprocess
import sys

import pytest

from dbnslam import datasets, graph
from dbnslam.errors import GraphError

_CHAIN = """
import sys
from dataclasses import replace

import numpy as np
import dbnslam as ds

n, methods = int(sys.argv[1]), sys.argv[2].split(",")
base = ds.datasets.simulate("loop", steps=n, seed=0)
none = np.zeros(0, dtype=int)  # odometry only: the deepest elimination tree there is
data = replace(
    base,
    measurement_step=base.measurement_step[none],
    measurement_value=base.measurement_value[none],
    measurement_cov=base.measurement_cov[none],
    measurement_landmark=base.measurement_landmark[none],
    truth=None,
)
for method in methods:
    result = ds.graph.smooth(data, method, pose_marginals=method == "batch", progress=False)
    assert np.isfinite(result.final.cov).all() and result.final.cov[0, 0] > 0
    print(method, "ok", flush=True)
"""


def _run(n: int, methods: str, stack_bytes: int | None = None) -> subprocess.CompletedProcess:
    def limit():  # the main thread's stack: small, so that a short chain shows the overflow
        resource.setrlimit(resource.RLIMIT_STACK, (stack_bytes, resource.RLIM_INFINITY))

    return subprocess.run(
        [sys.executable, "-c", _CHAIN, str(n), methods],
        capture_output=True,
        text=True,
        preexec_fn=limit if stack_bytes else None,
        timeout=900,
    )


def test_a_chain_too_deep_for_the_main_threads_stack_is_smoothed():
    # with a 256 KiB main stack an 8000-pose chain overflows it inside GTSAM (SIGSEGV before
    # the deep stack); batch and iSAM2 now finish with a clean result
    out = _run(8000, "batch,isam2", stack_bytes=256 * 1024)
    assert out.returncode == 0, (out.returncode, out.stderr[-2000:])
    assert out.stdout.split() == ["batch", "ok", "isam2", "ok"]


@pytest.mark.slow
def test_a_chain_of_a_hundred_thousand_poses_through_batch():
    # the case that crashed: 1e5 poses, the default 8 MiB main stack (about 40 s)
    out = _run(100_000, "batch")
    assert out.returncode == 0, (out.returncode, out.stderr[-2000:])
    assert out.stdout.split() == ["batch", "ok"]


def test_a_problem_beyond_the_stack_is_refused_before_gtsam(monkeypatch):
    from dbnslam.graph import stack

    monkeypatch.setattr(stack, "MAX_VARIABLES", 50)
    data = datasets.simulate("loop", steps=60)
    with pytest.raises(GraphError, match=r"graph.smooth: 8\d variables are more than the smooth"):
        graph.smooth(data, "batch")


def test_the_deep_stack_hands_back_results_and_errors():
    from dbnslam.graph.stack import deep_stack

    @deep_stack
    def f(x):
        if x < 0:
            raise ValueError("negative")
        return x * 2

    assert f(21) == 42
    with pytest.raises(ValueError, match="negative"):
        f(-1)
