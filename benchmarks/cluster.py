"""Monte Carlo beyond one process (issue 39): throughput with workers, the per-task overhead,
memory per run, and what efficiency() costs beside the runs.  Ratios are measured in this one
run (the machine is shared and noisy).

1. **Throughput**: the consistency lab's table (8 estimators, esde range-bearing preset of the
   docs) on 1 local worker and on 2; prints the ratio (goal: at least 1.8 on 2 idle cores), and
   the same runs in this process (``executor="serial"``).
2. **Per-task overhead**: pickling one run's result (what a worker sends back) and its task,
   against the run's own time (goal: under 5 %).
3. **Memory**: ``monte_carlo`` with the bound on esde, 8 estimators, on 2 local workers: the
   parent's and the largest worker's peak RSS, the bytes the result holds per run and in its
   fixed-size sums, and what 10,000 runs would hold.
4. **efficiency()**: its time over the Monte Carlo's (goal: at most 0.1).

``python benchmarks/cluster.py [runs]`` (default 16 for 1-3; 4 uses the same runs).
"""

from __future__ import annotations

import math
import os
import pickle
import resource
import sys
import time

import numpy as np

from dbnslam import compare, datasets
from dbnslam.compare.montecarlo_run import one_run

PRESET = {
    "sensor": "range-bearing",
    "measurement_sigma": (math.radians(5.0), 0.05),
    "odometry_sigma": (0.025, 0.01, math.radians(5.0)),
}
ESTIMATORS = ("ekf", "ideal-ekf", "fej-ekf", "oc-ekf", "iekf", "ukf", "invariant-ekf", "isam2")


def _mb(kb: int) -> float:
    return kb / 1024.0


def _held(mc) -> tuple[int, int]:
    """Bytes ``mc`` holds per run (its per-run arrays) and in its fixed-size sums."""
    per_run = 0
    for field in ("nees", "errors", "covs", "seconds", "maps", "reference_ok", "association"):
        values = getattr(mc, field)
        per_run += sum(v.nbytes for v in (values or {}).values())
    for field in ("bound_information", "smoothing_information"):
        if getattr(mc, field) is not None:
            per_run += getattr(mc, field).nbytes
    sums = sum(s.nbytes for s in (mc.bound_sums, mc.smoothing_sums) if s is not None)
    sums += sum(s.nbytes for s in (mc.cov_sums or {}).values())
    return per_run // mc.runs, sums


def main() -> None:
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 16
    print(f"load average {os.getloadavg()[0]:.2f} at the start; {os.cpu_count()} cores")
    kw = dict(runs=runs, seed=2026, estimators=ESTIMATORS, progress=False, **PRESET)

    t0 = time.perf_counter()
    one = compare.monte_carlo("esde", workers=1, bound=False, **kw)
    t_one = time.perf_counter() - t0
    t0 = time.perf_counter()
    two = compare.monte_carlo("esde", workers=2, bound=False, **kw)
    t_two = time.perf_counter() - t0
    t0 = time.perf_counter()
    compare.monte_carlo("esde", executor="serial", bound=False, **kw)
    t_serial = time.perf_counter() - t0
    print(
        f"1. throughput, {runs} runs x {len(ESTIMATORS)} estimators: 1 worker {t_one:.1f} s, "
        f"2 workers {t_two:.1f} s: {t_one / t_two:.2f}x (goal >= 1.8); in this process "
        f"(executor='serial', BLAS threads as they are) {t_serial:.1f} s"
    )
    assert all(np.array_equal(one.nees[n], two.nees[n], equal_nan=True) for n in one.nees)

    seed = compare.run_seeds(2026, 1)[0]
    t0 = time.perf_counter()
    result = one_run("esde", seed, ESTIMATORS, PRESET, None, None, True)
    t_run = time.perf_counter() - t0
    t0 = time.perf_counter()
    blob = pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL)
    pickle.loads(blob)
    task = pickle.dumps(seed)
    t_pickle = time.perf_counter() - t0
    print(
        f"2. per-task overhead: a run with the bound {t_run:.2f} s; its result "
        f"{len(blob) / 1e6:.1f} MB pickled and unpickled in {t_pickle * 1e3:.1f} ms "
        f"({100 * t_pickle / t_run:.2f} % of the run; the task itself {len(task)} bytes, the "
        "work inherited by the workers)"
    )

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    mc = compare.monte_carlo("esde", executor=None, bound=True, **kw)
    t_mc = time.perf_counter() - t0
    parent = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    worker = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    per_run, sums = _held(mc)
    d = 3 + 2 * len(datasets.simulate("esde", noise=False, **PRESET).truth.landmark_ids)
    info_run = datasets.simulate("esde", noise=False).num_poses * d * d * 8
    print(
        f"3. memory, {runs} runs x {len(ESTIMATORS)} estimators with the bound on 2 workers: "
        f"parent peak RSS {_mb(parent):.0f} MB ({_mb(before):.0f} MB before), largest worker "
        f"{_mb(worker):.0f} MB; the result holds {per_run / 1e3:.1f} kB per run and "
        f"{sums / 1e6:.1f} MB of sums (fixed: at most 64 blocks); kept per run, the bound's "
        f"information alone would be {info_run / 1e6:.2f} MB a run. At 10,000 runs: "
        f"{(per_run * 10_000 + sums) / 1e9:.2f} GB held (goal: parent under 1 GB)"
    )

    t0 = time.perf_counter()
    mc.efficiency()
    t_eff = time.perf_counter() - t0
    print(
        f"4. efficiency(): {t_eff:.2f} s after a {t_mc:.1f} s Monte Carlo: {t_eff / t_mc:.3f}x "
        "(goal <= 0.1)"
    )


if __name__ == "__main__":
    main()
