"""Does the reference check find a wrong reference, and leave a right one alone?  On the esde
range-bearing preset at 10 deg/step of heading noise (``docs/reference_at_10deg.py``), 50 runs
(seed 2026): ``compare(data, ("ekf", "isam2"))`` on each run, once as the toolkit runs it and
once with the error this check was made for planted (iSAM2's marginal rotated with the
estimate's heading instead of its linearization point's).  Prints, per row, the range of
``reference_cov_ratio_min`` / ``_max`` over the runs, the largest ``reference_kl_max`` and how many
runs were flagged (a ``ReferenceWarning``, prefix batch made the per-step reference).
``python docs/reference_check.py [runs]``.
"""

from __future__ import annotations

import math
import sys
import warnings
from concurrent.futures import ProcessPoolExecutor

import numpy as np

import dbnslam as ds
from dbnslam.graph import incremental

WORLD = {
    "sensor": "range-bearing",
    "measurement_sigma": (math.radians(5.0), 0.05),
    "odometry_sigma": (0.025, 0.01, math.radians(10.0)),
}


def _estimate_heading(self):
    """The error planted: iSAM2's marginal taken to be at its estimate, not where GTSAM
    linearized it."""
    return self.isam2, self.isam2.calculateEstimate()


def one(args):
    seed, planted = args
    if planted:
        incremental._OnISAM2.marginals = _estimate_heading
    data = ds.datasets.simulate("esde", seed=seed, **WORLD)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cmp = ds.compare.compare(data, ("ekf", "isam2"), progress=False)
    row = cmp.summary.loc["isam2"]
    flagged = "isam2" in cmp.reference_problems and "prefix-batch" in cmp.estimates
    return (
        row["reference_cov_ratio_min"],
        row["reference_cov_ratio_max"],
        row["reference_kl_max"],
        flagged,
    )


def main() -> None:
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 50
    seeds = ds.compare.run_seeds(2026, runs)
    print("| iSAM2's per-step covariance | ratio range over the runs | largest KL | runs flagged |")
    for label, planted in (("converted at the linearization point", False),
                           ("rotated with the estimate's heading", True)):  # fmt: skip
        with ProcessPoolExecutor(2) as pool:
            rows = np.array(list(pool.map(one, [(s, planted) for s in seeds])), dtype=float)
        print(
            f"| {label} | {rows[:, 0].min():.2f}–{rows[:, 1].max():.3g} | {rows[:, 2].max():.2g} "
            f"| {int(rows[:, 3].sum())} of {runs} |"
        )


if __name__ == "__main__":
    main()
