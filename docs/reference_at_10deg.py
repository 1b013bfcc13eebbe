"""How far is iSAM2's per-step filtering marginal from the exact one where the heading noise is
large?  The esde range-bearing preset of ``docs/reproduce_inconsistency.py`` at 10 deg/step of
heading noise, 50 runs (seed 2026): the EKF, iSAM2 as the toolkit runs it by default (threshold
0.1, relinearization checked every 10 steps), iSAM2 relinearizing every step at threshold 0.001,
iSAM2 converged at every step (``ISAM2Params(converge=True)``, threshold 0.001), and the exact
MAP filtering marginal, batch on every prefix (``prefix-batch``), the same worlds for each.
Prints the Monte Carlo credibility table (ANEES with its band, share of steps outside, NCI,
runtime per run), the spread of the runs, and draws ``docs/reference_at_10deg.png``.
``python docs/reference_at_10deg.py [runs]``.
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
import pandas as pd  # noqa: E402

from dbnslam import compare, graph  # noqa: E402
from dbnslam.compare.figures import plot_nees_on_axes  # noqa: E402

WORLD = {
    "sensor": "range-bearing",
    "measurement_sigma": (math.radians(5.0), 0.05),
    "odometry_sigma": (0.025, 0.01, math.radians(10.0)),
}
FINE = {"relinearize_threshold": 1e-3, "relinearize_skip": 1}
#: label -> (estimators, their options); every configuration runs on the same seeds
CONFIGURATIONS = {
    "EKF, iSAM2 (default), prefix batch": (("ekf", "isam2", "prefix-batch"), {}),
    "iSAM2, threshold 0.001, every step": (("isam2",), {"isam2": graph.ISAM2Params(**FINE)}),
    "iSAM2 converged, threshold 0.001": (
        ("isam2",),
        {"isam2": graph.ISAM2Params(converge=True, **FINE)},
    ),
}
LABELS = {
    ("EKF, iSAM2 (default), prefix batch", "ekf"): "EKF",
    ("EKF, iSAM2 (default), prefix batch", "isam2"): "iSAM2 (default: 0.1, every 10 steps)",
    ("EKF, iSAM2 (default), prefix batch", "prefix-batch"): "prefix batch (exact)",
    ("iSAM2, threshold 0.001, every step", "isam2"): "iSAM2, threshold 0.001, every step",
    ("iSAM2 converged, threshold 0.001", "isam2"): "iSAM2 converged (threshold 0.001)",
}


def main() -> None:
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 50
    rows, spread, averages = [], [], {}
    t0 = time.perf_counter()
    for label, (estimators, options) in CONFIGURATIONS.items():
        mc = compare.monte_carlo(
            "esde", runs=runs, seed=2026, estimators=estimators, options=options, **WORLD
        )
        table = mc.credibility()
        quantiles = mc.run_quantiles()
        for name in estimators:
            shown = LABELS[(label, name)]
            rows.append({"estimator": shown, **table.loc[name].to_dict()})
            spread.append({"estimator": shown, **quantiles.loc[name].to_dict()})
            average = mc.average
            averages[shown] = average[average.estimator == name]["nees"].to_numpy()
    seconds = time.perf_counter() - t0
    table = pd.DataFrame(rows).set_index("estimator")
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(f"{runs} runs, band of the average NEES [{mc.band[0]:.2f}, {mc.band[1]:.2f}]")
        cols = ["anees", "frac_outside", "nci", "pos_rmse", "runtime_s"]
        print(table[cols].to_string(float_format=lambda v: f"{v:.3g}"))
        print(pd.DataFrame(spread).set_index("estimator").to_string(float_format="{:.3g}".format))
    fig, ax = plt.subplots(figsize=(9, 4.5), layout="constrained")
    steps = np.arange(len(next(iter(averages.values()))))
    plot_nees_on_axes(ax, steps, averages, runs=runs)
    for line in ax.get_lines():  # the exact one under converged iSAM2: draw it so it shows
        if line.get_label() == "prefix batch (exact)":
            line.set(linestyle=(0, (4, 3)), linewidth=2.2, zorder=5)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    ax.set_title(
        f"esde, range-bearing, 10 deg/step heading noise: average pose NEES over {runs} runs",
        fontsize="small",
    )
    out = Path(__file__).with_name("reference_at_10deg.png")
    fig.savefig(out, dpi=110)
    print(f"{len(CONFIGURATIONS)} Monte Carlo sets in {seconds:.0f} s; figure: {out}")


if __name__ == "__main__":
    main()
