"""The 1,000-run consistency lab of issue 40: ``compare.consistency`` with the EKF, FEJ and
iSAM2 on the esde range-bearing preset of the docs (what ``dbnslam consistency --runs 1000
--estimators ekf,fej-ekf,isam2`` runs, without writing its report), on local processes.

Prints the wall time of the runs asked for, and what 1,000 runs would take at that rate (goal:
under 5 minutes on an idle 2-core machine), with the load average and per estimator its mean
time per run.  ``python benchmarks/lab.py [runs]`` (default 1000; 200 is a fifth of it).
"""

from __future__ import annotations

import sys

from consistency import timed_lab

ESTIMATORS = ("ekf", "fej-ekf", "isam2")


def main() -> None:
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    wall, mc, load = timed_lab(runs, ESTIMATORS)
    print(
        f"{runs} runs x {len(ESTIMATORS)} estimators on esde (range-bearing): {wall:.1f} s wall, "
        f"{wall * 1000 / runs:.0f} s per 1,000 runs (goal 300 s; load average {load:.2f} before)"
    )
    for name in ESTIMATORS:
        print(f"  {name:8s} {mc.seconds[name].mean():7.3f} s per run")


if __name__ == "__main__":
    main()
