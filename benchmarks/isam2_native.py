"""iSAM2 kept at native cost: the project's iSAM2 (``graph.smooth(data, "isam2")``, exact
relative-position factors) beside a native-factor GTSAM loop doing the same work per step in
the same process: ``update`` with the step's odometry (``BetweenFactorPose2``) and sightings
(``BearingRangeFactor2D`` on the same measurements re-expressed as bearing and range, as in
``graph_victoria_park.py``), then ``calculateEstimatePose2`` and ``marginalCovariance`` of the
newest pose.  Prints the ratio of whole loops (goal at most 1.2) and of each part: update,
estimate read, marginal read.

``python benchmarks/isam2_native.py [DATASET ...]`` (default victoria-park city-trees-10k).
"""

from __future__ import annotations

import os
import sys
import time

import gtsam
import numpy as np
from graph_victoria_park import as_range_bearing
from threadpoolctl import threadpool_limits

from dbnslam import datasets, graph, models
from dbnslam.graph.factors import L, X


def native_loop(data) -> dict:
    """Seconds of each part of a plain GTSAM iSAM2 loop over ``data`` (range-bearing)."""
    isam = gtsam.ISAM2(graph.ISAM2Params().gtsam())
    parts = {"update": 0.0, "estimate": 0.0, "marginal": 0.0}
    prior = models.prior_cov_to_tangent(data.prior_mean, data.prior_cov)
    pose, seen = gtsam.Pose2(*data.prior_mean), set()
    for k in range(data.num_steps + 1):
        g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
        if k == 0:
            noise = gtsam.noiseModel.Gaussian.Covariance(prior + 1e-12 * np.eye(3))
            g.add(gtsam.PriorFactorPose2(X(0), pose, noise))
        else:
            u = data.odometry[k - 1]
            Q = models.odometry_cov_to_tangent(u, data.odometry_cov[k - 1])
            g.add(
                gtsam.BetweenFactorPose2(
                    X(k - 1), X(k), gtsam.Pose2(*u), gtsam.noiseModel.Gaussian.Covariance(Q)
                )
            )
            pose = pose.compose(gtsam.Pose2(*u))
        v.insert(X(k), pose)
        rows = data.measurement_slice(k)
        for i in range(rows.start, rows.stop):
            j = int(data.measurement_landmark[i])
            b, r = data.measurement_value[i]
            noise = gtsam.noiseModel.Gaussian.Covariance(data.measurement_cov[i])
            g.add(gtsam.BearingRangeFactor2D(X(k), L(j), gtsam.Rot2(b), r, noise))
            if j not in seen:
                seen.add(j)
                v.insert(L(j), pose.transformFrom(gtsam.Point2(r * np.cos(b), r * np.sin(b))))
        t0 = time.perf_counter()
        isam.update(g, v)
        t1 = time.perf_counter()
        pose = isam.calculateEstimatePose2(X(k))
        t2 = time.perf_counter()
        isam.marginalCovariance(X(k))
        t3 = time.perf_counter()
        parts["update"] += t1 - t0
        parts["estimate"] += t2 - t1
        parts["marginal"] += t3 - t2
    return parts


def main(names) -> None:
    print(f"load average {os.getloadavg()[0]:.2f}; single-threaded BLAS")
    for name in names:
        data = datasets.load(name)
        result = graph.smooth(data, "isam2", pose_marginals=False, progress=False)
        ours = {
            "update": float(np.sum(result.step_seconds)),
            "estimate": float(np.sum(result.estimate_seconds)),
            "marginal": float(np.sum(result.filter_seconds - result.estimate_seconds)),
        }
        native = native_loop(as_range_bearing(data))
        whole = sum(ours.values()) / sum(native.values())
        print(
            f"{name}: project loop {sum(ours.values()):.2f} s, native {sum(native.values()):.2f}"
            f" s: ratio {whole:.2f} (goal <= 1.2); "
            + ", ".join(
                f"{p} {ours[p]:.2f} / {native[p]:.2f} s = {ours[p] / native[p]:.2f}" for p in ours
            )
        )


if __name__ == "__main__":
    with threadpool_limits(1):
        main(sys.argv[1:] or ("victoria-park", "city-trees-10k"))
