"""The whole-trajectory NEES of the batch smoother (``graph.trajectory_nees``: from the whitened
Jacobian, no covariance recovery) against the batch solve it checks, on city-trees-10k (30,200
variables).  Prints both times measured in one run and their ratio (the target is under 0.10).

``python benchmarks/trajectory_nees.py``.
"""

from __future__ import annotations

import time

from threadpoolctl import threadpool_limits

from dbnslam import datasets, ekf, graph


def main() -> None:
    data = datasets.load("city-trees-10k")
    start = ekf.run(data, progress=False).estimate()
    initial = (
        start.pose_mean,
        dict(zip(start.landmark_ids.tolist(), start.landmark_mean, strict=True)),
    )
    t0 = time.perf_counter()
    result = graph.smooth(data, "batch", initial=initial, pose_marginals=False, progress=False)
    solve = time.perf_counter() - t0 - result.marginal_seconds  # the optimization alone
    truth = dict(zip(data.truth.landmark_ids.tolist(), data.truth.landmarks, strict=True))
    t0 = time.perf_counter()
    nees, dof = graph.trajectory_nees(result, data.truth.poses, truth)
    check = time.perf_counter() - t0
    print(
        f"city-trees-10k: batch solve {solve:.2f} s, trajectory NEES {check:.3f} s "
        f"({nees:.1f} for {dof} dof): ratio {check / solve:.3f} (target < 0.10)"
    )


if __name__ == "__main__":
    with threadpool_limits(1):
        main()
