"""Validate a filter built on another library against the smoother of the same DBN.

The filter here is filterpy's ``ExtendedKalmanFilter`` set up for EKF-SLAM the way a user of
that library would: the state holds the robot pose and every landmark from the start
(pre-allocated, each with a diffuse prior of 1 km standard deviation), a landmark's mean is set
from its first sighting, and filterpy's own ``predict``/``update`` (Joseph-form covariance) do
the rest.  Its models are written here with numpy: nothing from dbnslam runs inside the filter.

dbnslam only sees the result, as an :class:`dbnslam.Estimate`, and compares it with its own
EKF, iSAM2 and batch smoothing of the same dataset::

    python examples/filterpy_ekf_slam.py            # the loop world, one comparison
    python examples/filterpy_ekf_slam.py --runs 20  # and the Monte Carlo NEES band

Requires ``pip install filterpy``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

import dbnslam as ds

DIFFUSE_SD = 1000.0  # m: prior standard deviation of a landmark not seen yet


def _rot(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


class SlamEKF(ExtendedKalmanFilter):
    """filterpy's EKF with the SLAM motion model: ``x_k = x_{k-1} (+) (u_k + v_k)``."""

    def predict_slam(self, u: np.ndarray, Q: np.ndarray) -> None:
        x, y, th = self.x[:3, 0]
        dx, dy, _ = u
        c, s = np.cos(th), np.sin(th)
        F = np.eye(self.dim_x)
        F[0, 2] = -s * dx - c * dy
        F[1, 2] = c * dx - s * dy
        G = np.zeros((self.dim_x, 3))
        G[:2, :2], G[2, 2] = _rot(th), 1.0
        self.F, self.Q = F, G @ Q @ G.T
        self._u = u
        self.predict()
        self.x[2, 0] = (self.x[2, 0] + np.pi) % (2 * np.pi) - np.pi

    def predict_x(self, u=0) -> None:  # filterpy calls this from predict()
        x, y, th = self.x[:3, 0]
        dx, dy, dth = self._u
        self.x[0, 0] = x + np.cos(th) * dx - np.sin(th) * dy
        self.x[1, 0] = y + np.sin(th) * dx + np.cos(th) * dy
        self.x[2, 0] = th + dth


def _h(x: np.ndarray, col: int) -> np.ndarray:
    """Relative position of the landmark in state rows ``col, col + 1``: ``R(theta)^T (m - p)``."""
    d = x[col : col + 2, 0] - x[:2, 0]
    return (_rot(x[2, 0]).T @ d).reshape(2, 1)


def _H(x: np.ndarray, col: int) -> np.ndarray:
    th = x[2, 0]
    d = x[col : col + 2, 0] - x[:2, 0]
    Rt = _rot(th).T
    dRt = np.array([[-np.sin(th), np.cos(th)], [-np.cos(th), -np.sin(th)]])
    H = np.zeros((2, len(x)))
    H[:, :2], H[:, 2], H[:, col : col + 2] = -Rt, dRt @ d, Rt
    return H


def filterpy_estimate(data: ds.datasets.Dataset, ekf_class=SlamEKF) -> ds.Estimate:
    """Run the filterpy EKF over ``data`` (relative-position sensor, known association) and
    return what it claims, step by step, as a dbnslam Estimate (``ekf_class``: the filter, a
    subclass of :class:`SlamEKF` for a variant of it)."""
    started = time.perf_counter()
    ids = [int(j) for j in data.landmark_ids]
    column = {j: 3 + 2 * i for i, j in enumerate(ids)}
    n = 3 + 2 * len(ids)
    kf = ekf_class(dim_x=n, dim_z=2)
    kf.x = np.zeros((n, 1))
    kf.x[:3, 0] = data.prior_mean
    kf.P = np.eye(n) * DIFFUSE_SD**2
    kf.P[:3, :3] = data.prior_cov
    seen: list[int] = []
    K = data.num_steps
    pose_mean, pose_cov = np.empty((K + 1, 3)), np.empty((K + 1, 3, 3))
    nis, dof = np.full(K + 1, np.nan), np.zeros(K + 1, dtype=int)
    for k, step in enumerate(data.steps):
        if k:
            kf.predict_slam(step.odometry, step.odometry_cov)
        total = 0.0
        for m in step.measurements:
            col = column[m.landmark]
            if m.landmark not in seen:  # first sighting: put the mean where the robot sees it
                seen.append(m.landmark)
                kf.x[col : col + 2, 0] = kf.x[:2, 0] + _rot(kf.x[2, 0]) @ m.value
            kf.update(m.value.reshape(2, 1), _H, _h, R=m.cov, args=(col,), hx_args=(col,))
            total += float((kf.y.T @ np.linalg.solve(kf.S, kf.y)).item())
            kf.x[2, 0] = (kf.x[2, 0] + np.pi) % (2 * np.pi) - np.pi
        if step.measurements:
            nis[k], dof[k] = total, 2 * len(step.measurements)
        pose_mean[k], pose_cov[k] = kf.x[:3, 0], kf.P[:3, :3]
    rows = np.concatenate([np.arange(3)] + [np.arange(column[j], column[j] + 2) for j in seen])
    final_cov = kf.P[np.ix_(rows, rows)]
    final_cov = 0.5 * (final_cov + final_cov.T)  # filterpy's Joseph form rounds asymmetrically
    lm_mean = np.array([kf.x[column[j] : column[j] + 2, 0] for j in seen]).reshape(-1, 2)
    lm_cov = np.array(
        [final_cov[3 + 2 * i : 5 + 2 * i, 3 + 2 * i : 5 + 2 * i] for i in range(len(seen))]
    )
    return ds.Estimate(
        name="filterpy",
        distribution="filtering",
        pose_ids=data.pose_ids,
        pose_mean=pose_mean,
        pose_cov=0.5 * (pose_cov + np.swapaxes(pose_cov, 1, 2)),
        landmark_ids=np.array(seen),
        landmark_mean=lm_mean,
        landmark_cov=lm_cov.reshape(-1, 2, 2),
        final_cov=final_cov,
        nis=nis,
        nis_dof=dof,
        runtime_s=time.perf_counter() - started,
        metadata={"library": "filterpy", "diffuse_sd_m": DIFFUSE_SD},
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default="loop")
    parser.add_argument("--runs", type=int, default=0, help="Monte Carlo runs (0: none)")
    args = parser.parse_args(argv)
    data = ds.datasets.load(args.dataset)
    cmp = ds.compare.compare(data, external={"filterpy": filterpy_estimate}, progress=False)
    columns = [
        "distribution",
        "ate_rmse",
        "pose_nees",
        "nis_mean",
        "per_step_reference",
        "mahalanobis_mean",
        "mahalanobis_max",
        "joint_kl",
        "cov_ratio_min",
        "cov_ratio_max",
    ]
    print(cmp.summary[[c for c in columns if c in cmp.summary]].T.to_string())
    if args.runs:
        mc = ds.compare.monte_carlo(
            args.dataset,
            runs=args.runs,
            estimators=("ekf", "isam2"),
            external={"filterpy": filterpy_estimate},
        )
        avg = mc.average.groupby("estimator", sort=False)["nees"].mean()
        print(f"Monte Carlo, {args.runs} runs, band [{mc.band[0]:.2f}, {mc.band[1]:.2f}]")
        for name, share in mc.outside().items():
            print(f"  {name}: mean NEES {avg[name]:.2f}, steps outside the band {share:.0%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
