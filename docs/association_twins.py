"""Nearest neighbour against JCBB where association is hard: the ``twins`` world (each landmark
of the loop with a twin 0.6 m away, 0.2 clutter measurements per step, no landmark ids), 50
Monte Carlo runs on the same seeds for every row.

Rows: the EKF associating by nearest neighbour, by JCBB, and with the true ids (clutter marked
``-1`` and rejected: the association every other row is scored against), each with iSAM2
replaying that EKF's association.  Columns: ANEES with its band, the share of steps outside,
the association outcomes as shares of all measurements with the error rate's 95 % Wilson band,
and the map credibility (landmarks matched through the measurements they absorbed).  Draws
``docs/association_twins.png``: the average NEES per step of each row.

``python docs/association_twins.py [runs]`` (about five minutes on two cores).
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from dbnslam import compare, ekf  # noqa: E402
from dbnslam.compare.figures import plot_nees_on_axes  # noqa: E402
from dbnslam.compare.montecarlo import _run_mean  # noqa: E402

SEED = 2026
#: label -> (association of the EKF, whether the world gives the true ids)
ROWS = {"NN": ("nn", False), "JCBB": ("jcbb", False), "true ids": ("known", True)}


def main(runs: int = 50) -> None:
    frames, curves = [], {}
    for label, (method, ids) in ROWS.items():
        mc = compare.monte_carlo(
            "twins",
            runs=runs,
            seed=SEED,
            estimators=("ekf", "isam2"),
            options={"ekf": ekf.EKFOptions(association=method)},
            known_association=ids,
            description=f"twins, EKF {label}",
        )
        cred = mc.credibility()[["anees", "anees_lo", "anees_hi", "frac_outside"]]
        rates = mc.association_rates()[
            [
                "da_wrong",
                "da_spurious_new",
                "da_missed",
                "da_error_rate",
                "da_error_lo",
                "da_error_hi",
            ]
        ]
        maps = mc.map_credibility()[["landmark_anees", "map_anees", "map_lo", "map_hi"]]
        frame = cred.join(rates).join(maps)
        frame.index = [f"EKF {label}", f"iSAM2 replaying EKF {label}"]
        frames.append(frame)
        for name, values in mc.nees.items():
            curves[f"{'EKF' if name == 'ekf' else 'iSAM2'} {label}"] = _run_mean(values)
    table = pd.concat(frames)
    with pd.option_context("display.width", 250, "display.max_columns", 30):
        print(f"twins world, {runs} runs, seed {SEED}")
        print(table.to_string(float_format=lambda v: f"{v:.3g}"))
    fig, ax = plt.subplots(figsize=(9, 4), layout="constrained")
    steps = range(len(next(iter(curves.values()))))
    plot_nees_on_axes(ax, steps, curves, runs=runs)
    ax.set_title(f"twins: average pose NEES over {runs} runs, by the EKF's association")
    out = Path(__file__).with_name("association_twins.png")
    fig.savefig(out, dpi=110)
    print(f"figure written to {out}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 50)
