"""Every estimator on a run without sightings (an odometry chain): is its time linear in the
steps?  Runs each at N and 2N steps and prints the time ratio T(2N) / T(N) (2 = linear,
4 = quadratic), and iSAM2's per-step update beside a native-factor GTSAM iSAM2 loop of the
same chain in the same run (the same ``update`` call on ``BetweenFactorPose2`` factors).

Measured (2026-12-18, 2-core machine): the EKF, batch and the fixed-lag smoother are linear;
iSAM2's update is not, and neither is GTSAM's own: ``gtsam.ISAM2.update`` costs O(k) at step
k on a chain, because ``BayesTree::~BayesTree`` (GTSAM PR #1441, the non-recursive
destructor) walks every clique below the roots of the temporary Bayes tree each update builds,
and on a chain the whole older tree hangs below the new root (``perf``: 53 % of the native
loop in that destructor at 10^4 steps; the same in ``gtsam-develop`` 4.3.2.dev of 2026-10).
The project's iSAM2 stays at a constant ratio to that native loop, so 10^5 steps take minutes
in iSAM2 whoever drives it; the fixed-lag smoother (``method="fixed-lag"``) bounds the tree
and is linear.

``python benchmarks/long_chain.py [--steps N]`` (default 5000).
"""

from __future__ import annotations

import argparse
import os
import time

import gtsam
import numpy as np
from threadpoolctl import threadpool_limits

from dbnslam import datasets, ekf, graph


def chain(steps: int):
    """A loop-world run whose sensor sees nothing: odometry only."""
    return datasets.simulate(
        "loop", seed=1, steps=steps, max_range=1e-6, odometry_sigma=(0.01, 0.01, 0.001)
    )


def native_isam2(data) -> float:
    """Seconds of ``ISAM2.update`` over the chain, driven with GTSAM's own factors."""
    isam = gtsam.ISAM2(graph.ISAM2Params().gtsam())
    prior = gtsam.noiseModel.Gaussian.Covariance(np.asarray(data.prior_cov) + 1e-12 * np.eye(3))
    pose = gtsam.Pose2(*data.prior_mean)
    spent = 0.0
    for k in range(data.num_steps + 1):
        g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
        if k == 0:
            g.add(gtsam.PriorFactorPose2(0, pose, prior))
        else:
            u = gtsam.Pose2(*data.odometry[k - 1])
            noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(data.odometry_cov[k - 1]))
            g.add(gtsam.BetweenFactorPose2(k - 1, k, u, noise))
            pose = pose.compose(u)
        v.insert(k, pose)
        t0 = time.perf_counter()
        isam.update(g, v)
        spent += time.perf_counter() - t0
    return spent


def timed(data, method: str) -> tuple[float, float | None]:
    """Whole run seconds, and the summed update seconds (incremental smoothers)."""
    t0 = time.perf_counter()
    if method == "ekf":
        ekf.run(data, progress=False)
        return time.perf_counter() - t0, None
    result = graph.smooth(data, method, progress=False)
    updates = None if result.step_seconds is None else float(np.sum(result.step_seconds))
    return time.perf_counter() - t0, updates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    n = parser.parse_args().steps
    print(f"load average {os.getloadavg()[0]:.2f}; chains of {n} and {2 * n} steps")
    small, large = chain(n), chain(2 * n)
    for method in ("ekf", "batch", "fixed-lag", "isam2"):
        (a, ua), (b, ub) = timed(small, method), timed(large, method)
        line = f"{method:>9}: {a:6.2f} s -> {b:6.2f} s, T(2N)/T(N) {b / a:4.2f}"
        if ua is not None:
            line += f"; updates {ua:5.2f} s -> {ub:5.2f} s, ratio {ub / ua:4.2f}"
        print(line)
        if method == "isam2":
            na, nb = native_isam2(small), native_isam2(large)
            print(
                f"   native iSAM2 updates: {na:5.2f} s -> {nb:5.2f} s, ratio {nb / na:4.2f}; "
                f"project / native {ua / na:4.2f} at N, {ub / nb:4.2f} at 2N"
            )


if __name__ == "__main__":
    with threadpool_limits(1):
        main()
