"""The full Victoria Park run: ``dbnslam.ekf`` against a textbook dense EKF, same run.

6968 predictions, 3640 sightings of 151 landmarks.  The textbook EKF (``tests/textbook_ekf.py``
beside this file) forms the dense ``n x n`` motion Jacobian and ``F P F^T``, a dense ``grad h``
over the whole state and ``P = (I - K H) P``.  Both must give the same answers (checked), and
the script prints both times and their ratio (goal: ``dbnslam.ekf`` at least 5x faster, the
whole run around a second on a 2-core machine).  Run with
``python benchmarks/ekf_victoria_park.py``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from dbnslam import datasets, ekf

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the test oracle
from textbook_ekf import run_textbook  # noqa: E402


def main() -> None:
    data = datasets.load("victoria-park")
    t0 = time.perf_counter()
    result = ekf.run(data, progress=False)
    t_toolkit = time.perf_counter() - t0
    t0 = time.perf_counter()
    poses, x, P, ids = run_textbook(data)
    t_textbook = time.perf_counter() - t0
    assert np.array_equal(ids, result.landmark_ids)
    pose_err = np.abs(poses - result.pose_mean).max()
    cov_err = np.linalg.norm(P - result.final.cov) / np.linalg.norm(P)
    assert pose_err < 1e-6 and cov_err < 1e-8, (pose_err, cov_err)
    stages = dict(
        zip(
            ("predict", "associate", "update", "initialize"),
            result.stage_seconds.sum(axis=0),
            strict=True,
        )
    )
    print(
        f"Victoria Park: {data.num_steps} predictions, {data.num_measurements} sightings, "
        f"{len(ids)} landmarks"
    )
    print(
        f"same answers: max pose difference {pose_err:.1e} m, "
        f"relative covariance difference {cov_err:.1e}"
    )
    print(
        f"dbnslam.ekf   {t_toolkit:7.3f} s   ("
        + ", ".join(f"{k} {v:.3f} s" for k, v in stages.items())
        + ")"
    )
    print(f"textbook EKF  {t_textbook:7.3f} s")
    print(f"speed-up      {t_textbook / t_toolkit:7.1f} x   (goal >= 5)")
    print(f"final pose    {np.array2string(result.final.pose_mean, precision=4)}")


if __name__ == "__main__":
    main()
