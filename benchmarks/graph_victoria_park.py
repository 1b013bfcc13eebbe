"""iSAM2 over Victoria Park: the exact relative-position factor against a native stand-in.

Runs, in one process and one after the other:

1. ``dbnslam.graph.smooth(data, "isam2")`` with the exact perception factor of the
   dissertation's sensor (``x.transformTo(m) - z``, a Python ``CustomFactor``);
2. the same call on the same data re-expressed as range-bearing sightings (``atan2``/``hypot`` of
   each measurement, covariance by first-order propagation), so GTSAM's native
   ``BearingRangeFactor2D`` stands in: same sparsity, same iSAM2 settings and step loop, C++
   evaluation;
3. batch Levenberg-Marquardt initialized from the EKF: time, iterations, final error, and the
   time to recover the joint marginal over the last pose and all landmarks.

Prints the ratio of 1 to 2 (goal: at most 2).  ``--steps N`` runs a prefix.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from dbnslam import datasets, ekf, graph


def as_range_bearing(data: datasets.Dataset) -> datasets.Dataset:
    """The same sightings as ``[bearing, range]`` with first-order covariances."""
    z = data.measurement_value
    b, r = np.arctan2(z[:, 1], z[:, 0]), np.hypot(z[:, 0], z[:, 1])
    D = np.zeros((len(z), 2, 2))  # d[bearing, range] / d[x, y]
    D[:, 0, 0], D[:, 0, 1] = -z[:, 1] / r**2, z[:, 0] / r**2
    D[:, 1, 0], D[:, 1, 1] = z[:, 0] / r, z[:, 1] / r
    cov = D @ data.measurement_cov @ np.swapaxes(D, 1, 2)
    return replace(
        data,
        sensor="range-bearing",
        measurement_value=np.column_stack([b, r]),
        measurement_cov=0.5 * (cov + np.swapaxes(cov, 1, 2)),
    )


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=None, help="run only a prefix")
    args = parser.parse_args(argv)
    data = datasets.load("victoria-park")
    if args.steps is not None:
        data = data.prefix(args.steps)
    print(
        f"Victoria Park: {data.num_steps} steps, {data.num_measurements} sightings, "
        f"{data.num_landmarks} landmarks"
    )
    exact, t_exact = timed(lambda: graph.smooth(data, "isam2", pose_marginals=False))
    native, t_native = timed(
        lambda: graph.smooth(as_range_bearing(data), "isam2", pose_marginals=False)
    )
    print(
        f"iSAM2, exact relative-position factor  {t_exact:8.2f} s "
        f"(joint marginal over last pose + {len(exact.landmark_ids)} landmarks: "
        f"{exact.marginal_seconds:.2f} s)"
    )
    print(f"iSAM2, native BearingRangeFactor2D      {t_native:8.2f} s")
    print(f"ratio exact / native                    {t_exact / t_native:8.2f}   (goal <= 2)")
    print(f"final pose, exact  {np.array2string(exact.final.pose_mean, precision=4)}")
    print(f"final pose, native {np.array2string(native.final.pose_mean, precision=4)}")

    filt, t_ekf = timed(lambda: ekf.run(data))
    init = (filt.pose_mean, dict(zip(filt.landmark_ids.tolist(), filt.landmark_mean, strict=True)))
    batch, t_batch = timed(lambda: graph.smooth(data, "batch", initial=init, pose_marginals=False))
    print(
        f"batch LM from the EKF ({t_ekf:.2f} s)       {t_batch:8.2f} s, "
        f"{batch.iterations} iterations, final error {batch.error:.3f}, "
        f"joint marginal {batch.marginal_seconds:.2f} s"
    )
    print(f"final pose, batch  {np.array2string(batch.final.pose_mean, precision=4)}")


if __name__ == "__main__":
    main()
