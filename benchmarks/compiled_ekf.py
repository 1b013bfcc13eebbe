"""The compiled engine against the readable stages, per EKF variant, in one process.

For each variant that has kernels (EKF, ideal, FEJ, OC, iterated, invariant) and each world
(the consistency lab's esde range-bearing preset, Victoria Park's first 1000 steps, a
bearing-only loop), the best of three runs of ``ekf.run(data, variant)`` on each engine, and
the ratio readable / compiled measured in the same run; the largest difference of the two
engines' poses and final covariance is printed beside it (the tests hold it under 1e-10).
The kernels are loaded (or compiled, once per machine) before the clock starts.

``python benchmarks/compiled_ekf.py``
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

from dbnslam import datasets, ekf

VARIANTS = ("ekf", "ideal-ekf", "fej-ekf", "oc-ekf", "iekf", "invariant-ekf")


def _best(data, options, engine: str) -> tuple[float, ekf.EKFResult]:
    best, result = math.inf, None
    for _ in range(3):
        t0 = time.perf_counter()
        result = ekf.run(data, options, engine=engine, progress=False)
        best = min(best, time.perf_counter() - t0)
    return best, result


def main() -> None:
    compile_s = ekf.warm_up(progress=True)
    worlds = {
        "esde range-bearing": datasets.simulate(
            "esde",
            seed=2026,
            sensor="range-bearing",
            measurement_sigma=(math.radians(5.0), 0.05),
            odometry_sigma=(0.025, 0.01, math.radians(5.0)),
        ),
        "victoria-park-1k": datasets.load("victoria-park-1k"),
        "loop bearing-only": datasets.simulate("loop", seed=4, sensor="bearing"),
    }
    print(f"kernels loaded in {compile_s:.2f} s; load average {os.getloadavg()[0]:.2f} before")
    for name, data in worlds.items():
        for variant in VARIANTS:
            if variant == "ideal-ekf" and data.truth is None:
                continue
            options = ekf.VARIANTS[variant]
            slow, a = _best(data, options, "readable")
            fast, b = _best(data, options, "compiled")
            diff = max(
                np.abs(a.pose_mean - b.pose_mean).max(), np.abs(a.final.cov - b.final.cov).max()
            )
            per_step = 1e6 / (data.num_steps + 1)
            print(
                f"  {name:19s} {variant:14s} readable {slow * per_step:7.1f} us/step, "
                f"compiled {fast * per_step:6.1f} us/step: {slow / fast:5.1f}x "
                f"(largest difference {diff:.1e})"
            )
    print(f"load average {os.getloadavg()[0]:.2f} after")


if __name__ == "__main__":
    main()
