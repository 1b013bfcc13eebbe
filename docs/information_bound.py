"""The information bound on the esde preset: efficiency of each estimator (tr MSE / tr bound of
the position), where its claimed covariance lies below the bound, and the figure
``information_bound.png`` (position RMSE of each estimator against the square root of the
bound, per step).  ``python docs/information_bound.py [--runs 50]``; about a minute on 2 cores."""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import dbnslam as ds  # noqa: E402

PRESET = {
    "sensor": "range-bearing",
    "measurement_sigma": (0.0872665, 0.05),
    "odometry_sigma": (0.025, 0.01, 0.0872665),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--out", default="docs/information_bound.png")
    args = parser.parse_args()
    estimators = ("ekf", "ideal-ekf", "fej-ekf", "isam2")
    mc = ds.compare.monte_carlo("esde", args.runs, 2026, estimators, **PRESET)
    per_step, overall = mc.efficiency()
    outside = mc.outside()
    overall["anees_steps_outside"] = [outside[n] for n in overall.index]
    print(overall.to_string(float_format=lambda v: f"{v:.3g}"))
    avg = mc.average
    for name in estimators:
        steps = per_step[per_step.estimator == name]
        nees = avg[avg.estimator == name]["nees"].to_numpy()
        out = (nees > mc.band[1]) | (nees < mc.band[0])
        flagged = steps["flagged"].to_numpy()
        both = np.sum(out[1:] & flagged[1:])
        ratio = steps["claimed_ratio"].to_numpy()[1:]
        eff = steps["efficiency"].to_numpy()[1:]
        print(
            f"{name}: NEES outside the band at {out[1:].sum()} steps, flagged (claim below the "
            f"bound by more than the margin) at {flagged[1:].sum()}, both at {both}; "
            f"claimed_ratio per step {np.nanmin(ratio):.3f} .. {np.nanmax(ratio):.3f}; "
            f"efficiency per step {np.nanmin(eff):.2f} .. {np.nanmax(eff):.2f}"
        )
    fig, ax = plt.subplots(figsize=(9, 4.5), layout="constrained")
    colors = ds.compare.figures.estimate_colors(estimators)
    for name in estimators:
        s = per_step[per_step.estimator == name]
        ax.plot(s["step"], np.sqrt(s["mse_xy"]), lw=1, color=colors[name], label=f"{name} RMSE")
    s = per_step[per_step.estimator == estimators[0]]
    ax.plot(s["step"], np.sqrt(s["bound_xy"]), "k--", lw=1.5, label="sqrt of the bound")
    ax.set_xlabel("step")
    ax.set_ylabel("position error [m]")
    ax.set_title(f"esde preset, {args.runs} runs: position RMSE against the information bound")
    ax.legend(ncols=3, fontsize="small")
    fig.savefig(args.out, dpi=110)
    print(args.out)


if __name__ == "__main__":
    main()
