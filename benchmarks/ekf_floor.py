"""``dbnslam.ekf`` against the plain-numpy EKF of the same model (``benchmarks/numpy_ekf.py``),
in the same run: both give the same answers (checked), and the ratio of their times is the
toolkit's overhead over the floor (goal: at most 1.2x on Victoria Park; small maps, the loop
and esde, at most 5x).  Each side runs three times, interleaved; the best of each is used.
Single-threaded BLAS (threadpoolctl), since threaded OpenBLAS slows these mid-size calls
under load.

``python benchmarks/ekf_floor.py [DATASET ...]`` (default: victoria-park city-trees-10k
loop-10000 esde; ``loop-N`` is the loop world with ``N`` steps).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from dbnslam import datasets, ekf

sys.path.insert(0, str(Path(__file__).resolve().parent))
from numpy_ekf import run_numpy_ekf  # noqa: E402

DEFAULT = ("victoria-park", "city-trees-10k", "loop-10000", "esde")


def dataset(name: str):
    if name.startswith("loop-"):
        return datasets.simulate("loop", seed=1, steps=int(name[5:]))
    return datasets.load(name)


def best_of(fn, data, rounds: int = 3) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(rounds):
        t0 = time.perf_counter()
        out = fn(data)
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(names) -> None:
    print(f"load average {os.getloadavg()[0]:.2f}; single-threaded BLAS")
    for name in names:
        data = dataset(name)
        t_floor = t_ekf = np.inf
        for _ in range(3):  # interleaved, so that a load spike hits both sides alike
            a, (poses, _, P, order) = best_of(run_numpy_ekf, data, 1)
            b, result = best_of(lambda d: ekf.run(d, progress=False), data, 1)
            t_floor, t_ekf = min(t_floor, a), min(t_ekf, b)
        assert order == list(result.landmark_ids), name
        pose_err = float(np.abs(poses - result.pose_mean).max())
        cov_err = float(np.linalg.norm(P - result.final.cov) / np.linalg.norm(P))
        assert pose_err < 1e-8 and cov_err < 1e-10, (name, pose_err, cov_err)
        per_step = 1e6 * t_ekf / (data.num_steps + 1)
        print(
            f"{name:>15}: {data.num_steps:6d} steps, {len(order):4d} landmarks; numpy floor "
            f"{t_floor:6.3f} s, dbnslam.ekf {t_ekf:6.3f} s ({per_step:5.0f} us/step): "
            f"ratio {t_ekf / t_floor:4.2f}  (same answers: {pose_err:.0e} m, {cov_err:.0e})"
        )


if __name__ == "__main__":
    with threadpool_limits(1):
        main(sys.argv[1:] or DEFAULT)
