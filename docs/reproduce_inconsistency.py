"""Reproduce the EKF-SLAM inconsistency experiment (Bailey et al. 2006; Huang, Mourikis &
Roumeliotis 2010) on the esde world and draw ``docs/inconsistency.png``.

The esde geometry (15 landmarks, 400 steps, 0.25 m and 0.075 rad per step, range 0.5-5 m) with a
range-bearing sensor (bearing 5 deg, range 5 cm) and odometry noise [2.5 cm, 1 cm, 5 deg] per
step: heading uncertainty is large, which is when the standard EKF becomes over-confident.
Prints the band and the share of steps outside it for the EKF, its variants (ideal: Jacobians
at the truth; FEJ: first-estimates Jacobians; OC: observability-constrained; IEKF: iterated
update; UKF: unscented; invariant: right-invariant error) and iSAM2's per-step
filtering marginal, with the time of each.  ``python docs/reproduce_inconsistency.py [runs]``.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dbnslam import compare  # noqa: E402
from dbnslam.compare.figures import plot_nees_on_axes  # noqa: E402

OPTIONS = {
    "sensor": "range-bearing",
    "measurement_sigma": (math.radians(5.0), 0.05),
    "odometry_sigma": (0.025, 0.01, math.radians(5.0)),
}


def main() -> None:
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 50
    estimators = ("ekf", "ideal-ekf", "fej-ekf", "oc-ekf", "iekf", "ukf", "invariant-ekf", "isam2")
    t0 = time.perf_counter()
    mc = compare.monte_carlo("esde", runs=runs, seed=2026, estimators=estimators, **OPTIONS)
    seconds = time.perf_counter() - t0
    avg = {name: values.mean(axis=0) for name, values in mc.nees.items()}
    fig, ax = plt.subplots(figsize=(8, 4), layout="constrained")
    plot_nees_on_axes(ax, np.arange(len(avg["ekf"])), avg, runs=runs)
    ax.set_title(f"esde world, range-bearing sensor: average pose NEES over {runs} runs")
    out = Path(__file__).with_name("inconsistency.png")
    fig.savefig(out, dpi=110)
    outside = mc.outside()
    print(f"{runs} runs, 95% band of the average NEES: [{mc.band[0]:.2f}, {mc.band[1]:.2f}]")
    for name, values in avg.items():
        print(
            f"{name:9s} mean NEES {values[1:].mean():5.2f}, "
            f"last 100 steps {values[-100:].mean():5.2f}, "
            f"steps outside the band {outside[name]:.0%}"
        )
    print(f"{runs} runs of {len(estimators)} estimators in {seconds:.1f} s; figure: {out}")


if __name__ == "__main__":
    main()
