"""Find the bug in your filter: ``dbnslam.compare.validate`` on a filter with a classic mistake.

The filter is the filterpy EKF-SLAM of ``filterpy_ekf_slam.py`` with one line changed, as it
happens in practice: the odometry noise ``Q`` (given in the robot's frame) is added to the
state covariance as it is, without rotating it into the world frame with the robot's heading.
A single run and a Monte Carlo of it look consistent; the probes of ``validate`` (small
noise-free worlds, one stage each, against the smoother's exact answer) name the stage and the
mistake::

    python examples/find_the_bug.py

The same from the command line, with this folder the current one::

    dbnslam validate --estimate mine=find_the_bug:buggy_estimate --dataset loop

Requires ``pip install filterpy``.
"""

from __future__ import annotations

import numpy as np
from filterpy_ekf_slam import SlamEKF, filterpy_estimate

import dbnslam as ds


class UnrotatedQ(SlamEKF):
    """The bug: ``Q`` added in the robot's frame (``G`` without the rotation ``R(theta)``)."""

    def predict_slam(self, u: np.ndarray, Q: np.ndarray) -> None:
        th = self.x[2, 0]
        c, s = np.cos(th), np.sin(th)
        F = np.eye(self.dim_x)
        F[0, 2] = -s * u[0] - c * u[1]
        F[1, 2] = c * u[0] - s * u[1]
        G = np.zeros((self.dim_x, 3))
        G[:3, :3] = np.eye(3)  # should be blkdiag(R(theta), 1)
        self.F, self.Q = F, G @ Q @ G.T
        self._u = u
        self.predict()
        self.x[2, 0] = (self.x[2, 0] + np.pi) % (2 * np.pi) - np.pi


def buggy_estimate(data: ds.datasets.Dataset) -> ds.Estimate:
    return filterpy_estimate(data, ekf_class=UnrotatedQ)


def main() -> int:
    data = ds.datasets.load("loop")
    result = ds.compare.validate(buggy_estimate, data, runs=10, name="mine", progress=False)
    print(f"verdict: {result.verdict}")
    for _, row in result.checks.iterrows():
        print(f"  {row['check']}: {row['outcome']}")
    for _, row in result.findings.iterrows():
        print(f"finding ({row['stage']}): {row['finding']}")
        print(f"  evidence: {row['evidence']}")
        print(f"  test: {row['test']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
