"""The range-only comparison of docs/datasets.md: the EKF (fit-and-insert and stochastic-cloning
initializations; the cloning EKF also with first-estimates Jacobians and with the right-invariant
update), iSAM2 and batch on Plaza1 and Plaza2 against the RTK truth, with the ATE also
after the best rigid alignment (a rotation of the whole map about the
anchored first pose is not observable from ranges), and the Plaza2 trajectory figure.

    python docs/plaza_comparison.py            # writes docs/plaza2_trajectories.png
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

from dbnslam import compare, datasets, ekf  # noqa: E402
from dbnslam.compare import metrics  # noqa: E402

HERE = Path(__file__).resolve().parent


def main() -> None:
    for name in ("plaza1", "plaza2"):
        data = datasets.load(name)
        m = data.metadata
        print(
            f"{name}: noise from the truth: odometry sigma "
            f"{[round(s, 4) for s in m['odometry_sigma']]} per step, range sigma "
            f"{m['range_sigma']:.3f} m, range scale {m['range_scale']:.4f}"
        )
        variants = {
            "ekf-cloning": ekf.EKFOptions(range_initialization="cloning"),
            "fej-ekf-cloning": ekf.EKFOptions(
                range_initialization="cloning", linearization="first-estimates"
            ),
            "invariant-ekf-cloning": ekf.EKFOptions(
                range_initialization="cloning", update="invariant"
            ),
        }
        external = {name: ekf.run(data, o).estimate(name) for name, o in variants.items()}
        cmp = compare.compare(data, external=external, progress=False)
        s = cmp.summary
        print(
            "| estimator | ATE RMSE | ATE RMSE aligned | landmark RMSE | pose NEES "
            "| steps outside the one-step band | landmark NEES | runtime |"
        )
        for est, e in cmp.estimates.items():
            aligned = metrics.ate(data.truth.poses, e.pose_mean, align=True)["rmse"]
            r = s.loc[est]
            print(
                f"| {est} ({r['distribution']}) | {r['ate_rmse']:.2f} m | {aligned:.2f} m | "
                f"{r['landmark_rmse']:.2f} m | {r['pose_nees']:.1f} | "
                f"{r['pose_nees_outside']:.0%} | {r['landmark_nees']:.1f} | "
                f"{r['runtime_s']:.1f} s |"
            )
        if name == "plaza2":
            fig = cmp.figures(["trajectories"])["trajectories"]
            fig.savefig(HERE / "plaza2_trajectories.png", dpi=100)


if __name__ == "__main__":
    main()
