"""How one EKF update and one prediction scale with the number of landmarks.

For 50, 200, 1000 and 3000 landmarks of the grid world, builds a fully correlated EKF state (every
landmark initialized from an uncertain pose, so no covariance block is zero) and measures, in the
same run:

* the median time of one single-landmark :func:`dbnslam.ekf.update`;
* the median time of a bare numpy rank-2 update ``P -= U @ V.T`` of an ``n x n`` matrix, the
  memory-bound floor any O(n^2) update has to pay;
* for reference, the same rank-2 update done in place by BLAS ``dgemm`` (no temporary), the
  true memory-bound floor;
* the median time of one :func:`dbnslam.ekf.predict`, which should grow linearly in ``n``;
* the median time of one EKF *step* (a prediction and one update with four sightings, a
  rank-8 covariance change) against its floor, one in-place BLAS ``dsyrk`` of rank 8 on an
  ``n x n`` matrix (one triangle: the least any symmetric rank-8 update can do).  Goal: within
  2x of that floor at 2000 landmarks (n = 4003).

Prints the ratio update / floor (goal: at most 3 at 1000 landmarks and above).  With
``--variants`` it also times the update of each EKF variant at each size against the same
floor: the Jacobians at given points (ideal / FEJ), projected on the observability constraint
(OC), the iterated update (3 iterations) and the unscented update (UKF), each still one
rank-2 covariance update.  Run
with ``python benchmarks/ekf_scaling.py [--sizes 50 200 1000 3000] [--variants]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from scipy.linalg.blas import dgemm, dsyrk

from dbnslam import datasets, ekf, models


def build_state(landmarks: int) -> tuple[ekf.EKFState, np.ndarray]:
    """A state holding every landmark of the grid world, seen from an uncertain pose."""
    world = datasets.simulate("grid", landmarks=landmarks, noise=False)
    sensor = models.RelativePositionSensor()
    x0 = world.truth.poses[0]
    state = ekf.EKFState(x0, np.diag([0.04, 0.04, 0.01]), capacity=landmarks)
    R = 0.01 * np.eye(2)
    for j, m in zip(world.truth.landmark_ids, world.truth.landmarks, strict=True):
        ekf.initialize(state, sensor, sensor.predict(x0, m), R, int(j))
        ekf.predict(state, [0.0, 0.0, 0.0], np.diag([1e-4, 1e-4, 1e-5]))  # decorrelate a bit
    return state, world.truth.landmarks


def median_seconds(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def measure(landmarks: int, form: str, rng: np.random.Generator) -> dict[str, float]:
    """Median seconds of one update, the two rank-2 floors and one prediction at this size."""
    sensor = models.RelativePositionSensor()
    R = [0.01 * np.eye(2)]
    state, positions = build_state(landmarks)
    n = state.size
    repeats = 31 if n < 3000 else 9
    j = landmarks // 2
    z = [sensor.predict(state.mean[:3], positions[j])]
    A, B = np.array(state.cov), np.array(state.cov)
    U, V = rng.normal(size=(n, 2)), rng.normal(size=(n, 2)) * 1e-12

    def one_update():
        ekf.update(state, sensor, z, R, [j], form=form)

    def rank2():
        A.__isub__(U @ V.T)

    def rank2_in_place():
        dgemm(-1.0, U, V, beta=1.0, c=B.T, trans_b=True, overwrite_c=True)

    def one_predict():
        ekf.predict(state, [0.0, 0.0, 0.0], np.zeros((3, 3)))

    four = [landmarks // 5, 2 * landmarks // 5, 3 * landmarks // 5, 4 * landmarks // 5]
    z4 = sensor.predict(state.mean[:3], positions[four])

    def one_step():
        ekf.predict(state, [0.0, 0.0, 0.0], np.zeros((3, 3)))
        ekf.update(state, sensor, z4, R * 4, four, form=form)

    C = np.asfortranarray(np.array(state.cov))
    V8 = np.asfortranarray(rng.normal(size=(n, 8)) * 1e-12)

    def syrk_in_place():
        dsyrk(-1.0, V8, beta=1.0, c=C, lower=1, overwrite_c=1)

    one_update(), rank2(), rank2_in_place(), one_step(), syrk_in_place()  # warm up
    return {
        "step": median_seconds(one_step, repeats),
        "syrk": median_seconds(syrk_in_place, repeats),
        "n": n,
        "update": median_seconds(one_update, repeats),
        "floor": median_seconds(rank2, repeats),
        "blas": median_seconds(rank2_in_place, repeats),
        "predict": median_seconds(one_predict, 201),
    }


def measure_variants(landmarks: int, rng: np.random.Generator) -> dict[str, float]:
    """Median seconds of one single-landmark update of each variant, and the numpy floor."""
    from dbnslam.ekf import invariant
    from dbnslam.ekf.stages import _update
    from dbnslam.ekf.unscented import unscented_update

    sensor = models.RelativePositionSensor()
    R = np.array([0.01 * np.eye(2)])
    state, positions = build_state(landmarks)
    n = state.size
    repeats = 31 if n < 3000 else 9
    j = landmarks // 2
    x_r = state.mean[:3].copy()
    z = np.array([sensor.predict(x_r, positions[j])])
    at = (x_r + 0.01, positions[j][None] + 0.01)  # elsewhere than the estimate
    N = np.zeros((1, 5, 3))
    N[0, :2, :2], N[0, 2, 2], N[0, 3:, :2] = np.eye(2), 1.0, np.eye(2)
    A = np.array(state.cov)
    U, V = rng.normal(size=(n, 2)), rng.normal(size=(n, 2)) * 1e-12

    runs = {
        "standard": lambda: _update(state, sensor, z, R, [j], "cholesky"),
        "at points": lambda: _update(state, sensor, z, R, [j], "cholesky", at),
        "projected": lambda: _update(state, sensor, z, R, [j], "cholesky", nullspace=N),
        "iterated x3": lambda: _update(state, sensor, z, R, [j], "cholesky", None, 3, 0.0),
        "unscented": lambda: unscented_update(state, sensor, z, R, [j]),
        "invariant": lambda: invariant.update(state, sensor, z, R, [j], "cholesky"),
    }
    out = {"n": n, "floor": median_seconds(lambda: A.__isub__(U @ V.T), repeats)}
    for name, fn in runs.items():
        fn()
        out[name] = median_seconds(fn, repeats)
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[50, 200, 800, 2000])
    parser.add_argument("--form", choices=ekf.COVARIANCE_FORMS, default="cholesky")
    parser.add_argument("--variants", action="store_true", help="also time each EKF variant")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    print(f"covariance form: {args.form}; times are medians, all measured in this run")
    print(
        f"{'landmarks':>9} {'n':>6} {'update ms':>10} {'numpy rank-2 ms':>16} {'ratio':>6} "
        f"{'blas rank-2 ms':>15} {'ratio':>6} {'predict us':>11} {'predict ns/n':>13}"
    )
    steps = []
    for L in args.sizes:
        t = measure(L, args.form, rng)
        steps.append((L, t))
        print(
            f"{L:9d} {t['n']:6d} {1e3 * t['update']:10.3f} {1e3 * t['floor']:16.3f} "
            f"{t['update'] / t['floor']:6.2f} {1e3 * t['blas']:15.3f} "
            f"{t['update'] / t['blas']:6.2f} {1e6 * t['predict']:11.1f} "
            f"{1e9 * t['predict'] / t['n']:13.1f}"
        )
    print("goal: update / numpy rank-2 <= 3 at 1000 landmarks and above")
    print("one step (predict + 4 sightings) against one in-place rank-8 dsyrk (same run):")
    print(f"{'landmarks':>9} {'n':>6} {'step ms':>9} {'dsyrk ms':>9} {'ratio':>6}")
    for L, t in steps:
        print(f"{L:9d} {t['n']:6d} {1e3 * t['step']:9.3f} {1e3 * t['syrk']:9.3f} "
              f"{t['step'] / t['syrk']:6.2f}")  # fmt: skip
    print("goal: step / dsyrk <= 2 at 2000 landmarks")
    if args.variants:
        names = ("standard", "at points", "projected", "iterated x3", "unscented", "invariant")
        print("variants, one update / numpy rank-2 floor (same run):")
        print(f"{'landmarks':>9} {'n':>6} " + " ".join(f"{n:>12}" for n in names))
        for L in args.sizes:
            t = measure_variants(L, rng)
            row = " ".join(f"{t[n] / t['floor']:12.2f}" for n in names)
            print(f"{L:9d} {t['n']:6d} {row}")


if __name__ == "__main__":
    main()
