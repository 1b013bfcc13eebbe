"""The smoothers over Victoria Park: exact relative-position factors against native stand-ins,
and where the time of ``dbnslam compare --dataset victoria-park`` goes.

Runs, in one process and one after the other:

1. iSAM2: ``dbnslam.graph.smooth(data, "isam2")`` with the exact perception factor of the
   dissertation's sensor (``x.transformTo(m) - z``, a Python ``CustomFactor``), then the same
   call on the same data re-expressed as range-bearing sightings (``atan2``/``hypot`` of each
   measurement, covariance by first-order propagation), so that GTSAM's native
   ``BearingRangeFactor2D`` stands in: same sparsity, same settings and step loop, C++
   evaluation.  Ratio exact / native (goal: at most 2).
2. Batch Levenberg-Marquardt from the EKF's estimate: the toolkit's (what
   ``smooth(method="batch")`` runs: ``graph.levenberg_marquardt`` with the sightings evaluated
   all at once) on the exact graph against ``gtsam.LevenbergMarquardtOptimizer`` on the
   native stand-in graph, same start, same default parameters.  Ratio (goal: at most 2), and
   GTSAM's own optimizer on the exact graph with the final errors of all three.
3. Fixed-lag smoothing (lag 50) over the whole run.
4. ``compare`` end to end as the command runs it (load, EKF, iSAM2, batch with marginals,
   tables, figures and report files), with the split (goal: at most 25 s).

``--steps N`` runs a prefix; ``--skip-gtsam-lm`` skips GTSAM's optimizer on the exact graph
(about 50 s on the full set).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace

import gtsam
import matplotlib
import numpy as np

matplotlib.use("Agg")

from dbnslam import compare, datasets, ekf, graph  # noqa: E402
from dbnslam.graph.batch import solve_batch  # noqa: E402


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


def isam2(data) -> None:
    exact, t_exact = timed(
        lambda: graph.smooth(data, "isam2", pose_marginals=False, progress=False)
    )
    native, t_native = timed(
        lambda: graph.smooth(as_range_bearing(data), "isam2", pose_marginals=False, progress=False)
    )
    K = data.num_poses
    print(
        f"iSAM2, exact relative-position factor  {t_exact:8.2f} s  "
        f"({1e3 * t_exact / K:.2f} ms/step)"
    )
    print(f"iSAM2, native BearingRangeFactor2D      {t_native:8.2f} s")
    print(f"ratio exact / native                    {t_exact / t_native:8.2f}   (goal <= 2)")


def batch(data, skip_gtsam: bool) -> None:
    filt, t_ekf = timed(lambda: ekf.run(data))
    init = (filt.pose_mean, dict(zip(filt.landmark_ids.tolist(), filt.landmark_mean, strict=True)))
    exact_graph, start = graph.build(data, initial=init)
    native_graph, native_start = graph.build(as_range_bearing(data), initial=init)
    landmarks = graph.measurement_landmarks(data)
    ours, t_ours = timed(
        lambda: solve_batch(data, landmarks, exact_graph, start, graph.BatchParams())
    )
    params = gtsam.LevenbergMarquardtParams()

    def native_lm():
        optimizer = gtsam.LevenbergMarquardtOptimizer(native_graph, native_start, params)
        return optimizer.optimize(), optimizer.iterations()

    (native, native_iterations), t_native = timed(native_lm)
    print(
        f"batch LM, dbnslam on the exact graph     {t_ours:8.2f} s, {ours.iterations} iterations,"
        f" final error {ours.error:.6f}  (start: the EKF, {t_ekf:.2f} s)"
    )
    print(
        f"batch LM, GTSAM on the native stand-in   {t_native:8.2f} s, {native_iterations} "
        f"iterations, final error {native_graph.error(native):.6f}"
    )
    print(f"ratio dbnslam exact / GTSAM native       {t_ours / t_native:8.2f}   (goal <= 2)")
    if not skip_gtsam:

        def gtsam_exact():
            optimizer = gtsam.LevenbergMarquardtOptimizer(exact_graph, start, params)
            return optimizer.optimize()

        theirs, t_theirs = timed(gtsam_exact)
        print(
            f"batch LM, GTSAM on the exact graph       {t_theirs:8.2f} s, final error "
            f"{exact_graph.error(theirs):.6f} (relative difference to dbnslam's "
            f"{abs(exact_graph.error(theirs) - ours.error) / ours.error:.1e})"
        )
    full, t_full = timed(lambda: graph.smooth(data, "batch", initial=init))
    print(
        f"smooth(method='batch') with marginals     {t_full:8.2f} s (marginals of every pose and "
        f"landmark and the joint: {full.marginal_seconds:.2f} s)"
    )


def fixed_lag(data) -> None:
    params = graph.FixedLagParams(lag=50.0)
    r, t = timed(lambda: graph.smooth(data, "fixed-lag", params=params, progress=False))
    print(
        f"fixed-lag (lag 50)                      {t:8.2f} s  "
        f"({1e3 * t / data.num_poses:.2f} ms/step)"
    )


def end_to_end(name: str, steps, goal: str = "(goal <= 25 s)") -> None:
    t0 = time.perf_counter()
    data, t_load = timed(lambda: datasets.load(name))
    if steps is not None:
        data = data.prefix(steps)
    cmp, t_cmp = timed(lambda: compare.compare(data, progress=False))
    with tempfile.TemporaryDirectory() as tmp:
        _, t_report = timed(lambda: compare.write_report(cmp, f"{tmp}/report"))
    total = time.perf_counter() - t0
    s = cmp.seconds
    marginals = sum(getattr(r, "marginal_seconds", 0.0) for r in cmp.results.values())
    tables = t_cmp - sum(s[n] for n in ("ekf", "isam2", "batch") if n in s)
    parts = {
        "load": t_load,
        "ekf": s.get("ekf", 0.0),
        "isam2": s.get("isam2", 0.0),
        "batch": s.get("batch", 0.0),
        "tables": tables,
        "figures and files": t_report,
    }
    print(f"compare end to end (in process)          {total:8.2f} s   {goal}")
    for part, t in parts.items():
        print(f"  {part:<20} {t:7.2f} s  {t / total:6.1%}")
    print(f"  (of which smoother marginals {marginals:.2f} s)")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=None, help="run only a prefix")
    parser.add_argument("--skip-gtsam-lm", action="store_true", help="skip GTSAM's LM (slow)")
    args = parser.parse_args(argv)
    data = datasets.load("victoria-park")
    if args.steps is not None:
        data = data.prefix(args.steps)
    print(
        f"Victoria Park: {data.num_steps} steps, {data.num_measurements} sightings, "
        f"{data.num_landmarks} landmarks"
    )
    isam2(data)
    batch(data, args.skip_gtsam_lm)
    fixed_lag(data)
    end_to_end("victoria-park", args.steps)


if __name__ == "__main__":
    main()
