"""The consistency lab's cost: ``dbnslam consistency`` with every built-in filter variant and
iSAM2 on the esde range-bearing preset of the docs, 50 runs on local processes
(``compare.consistency``, what the command runs, without writing its report).

Prints, from one run: the wall time of the whole table (goal 35 s on an idle 2-core machine),
the load average, and per estimator its mean time per run and runs per second (one process), so
that the cost of each variant beside the standard EKF is a ratio measured in the same run.
``python benchmarks/consistency.py [runs]`` (default 50).
"""

from __future__ import annotations

import math
import os
import sys
import time

from dbnslam import compare

PRESET = {
    "sensor": "range-bearing",
    "measurement_sigma": (math.radians(5.0), 0.05),
    "odometry_sigma": (0.025, 0.01, math.radians(5.0)),
}
ESTIMATORS = ("ekf", "ideal-ekf", "fej-ekf", "oc-ekf", "iekf", "ukf", "invariant-ekf", "isam2")


def timed_lab(runs: int, estimators: tuple) -> tuple:
    """``(wall seconds, MonteCarloResult, load average before)`` of the lab on the preset."""
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    lab = compare.consistency(
        "esde", runs=runs, seed=2026, estimators=estimators, progress=False, **PRESET
    )
    return time.perf_counter() - t0, lab.results[None], load


def main() -> None:
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 50
    wall, mc, load = timed_lab(runs, ESTIMATORS)
    print(
        f"{runs} runs x {len(ESTIMATORS)} estimators on esde (range-bearing): {wall:.1f} s wall "
        f"(goal 35 s; load average {load:.2f} before)"
    )
    base = mc.seconds["ekf"].mean()
    for name in ESTIMATORS:
        per_run = mc.seconds[name].mean()
        print(
            f"  {name:13s} {per_run:7.3f} s per run, {1 / per_run:6.2f} runs/s, "
            f"{per_run / base:5.2f} x the EKF"
        )


if __name__ == "__main__":
    main()
