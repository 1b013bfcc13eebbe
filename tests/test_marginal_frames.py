"""Every marginal read from GTSAM is converted at the point GTSAM linearized it.

GTSAM's Pose2 marginal lives in the tangent space of the linearization point, which for a pose
iSAM2 has not relinearized since it was added is its initial guess, not its estimate.  The
world below makes the exact answer known: a pose whose odometry says nothing (huge noise) is
placed by relative-position sightings of isotropic noise of landmarks at the truth; their
information in global coordinates depends on the pose's position and not its heading, so the
linearized problem at a point whose heading is wrong by 0.7 rad (but whose position is right)
has, in global coordinates, exactly the information at the truth.  iSAM2 started there, one
update, no relinearization, must give prefix batch's marginal at the truth (the exact filtering
marginal) to round-off, while its estimate's heading has moved back by about 0.7 rad.
"""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

import dbnslam as ds
from dbnslam.graph.factors import X

STEP, OFFSET = 12, 0.7


@pytest.fixture(scope="module")
def world():
    data = ds.datasets.simulate(
        "loop", seed=3, noise=False, sensor="relative-position", measurement_sigma=(0.2, 0.2)
    )
    data = data.prefix(STEP)
    assert data.measurement_slice(STEP).stop - data.measurement_slice(STEP).start >= 2
    Q = data.odometry_cov.copy()
    Q[STEP - 1] = np.diag([1e8, 1e8, 1e6])  # the last odometry places nothing
    data = replace(data, odometry_cov=Q)
    poses = data.truth.poses.copy()
    poses[STEP, 2] += OFFSET  # iSAM2's linearization point of the newest pose
    landmarks = dict(zip(data.truth.landmark_ids.tolist(), data.truth.landmarks, strict=True))
    return data, (poses, landmarks)


def test_isam2s_marginal_is_converted_at_its_linearization_point(world):
    data, start = world
    params = ds.graph.ISAM2Params(relinearize_threshold=1e6)  # nothing relinearized
    isam2 = ds.graph.smooth(data, "isam2", params=params, initial=start, progress=False)
    exact = ds.graph.smooth(data, "prefix-batch", progress=False, pose_marginals=False)
    solver = isam2.gtsam["isam2"]
    linearized = solver.getLinearizationPoint().atPose2(X(STEP)).theta()
    moved = linearized - isam2.filter_mean[STEP, 2]
    assert abs(moved) > 0.5  # the estimate and the linearization point differ by a large angle
    np.testing.assert_allclose(exact.filter_mean[STEP], data.truth.poses[STEP], atol=1e-9)
    scale = np.abs(exact.filter_cov[STEP]).max()
    np.testing.assert_allclose(isam2.filter_cov[STEP], exact.filter_cov[STEP], atol=1e-9 * scale)


def test_the_conversion_is_the_retractions_jacobian_at_the_linearization_point(world):
    """Independent of the toolkit's formula: GTSAM's own retraction at the linearization point,
    differentiated centrally, maps GTSAM's tangent covariance to the global one."""
    data, start = world
    params = ds.graph.ISAM2Params(relinearize_threshold=1e6)
    isam2 = ds.graph.smooth(data, "isam2", params=params, initial=start, progress=False)
    solver = isam2.gtsam["isam2"]
    at = solver.getLinearizationPoint().atPose2(X(STEP))
    cov_tangent = solver.marginalCovariance(X(STEP))

    def global_of(d):
        p = at.retract(d)
        return np.array([p.x(), p.y(), p.theta()])

    h = 1e-6
    J = np.column_stack([(global_of(h * e) - global_of(-h * e)) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(isam2.filter_cov[STEP], J @ cov_tangent @ J.T, rtol=1e-7, atol=0)


def test_every_smoother_reads_its_pose_marginal_through_the_one_conversion(world):
    """Fixed-lag (incremental and batch) and iSAM2's joints: the same exact answer."""
    data, start = world
    exact = ds.graph.smooth(data, "prefix-batch", progress=False, pose_marginals=False)
    scale = np.abs(exact.filter_cov[STEP]).max()
    fixed = ds.graph.smooth(
        data,
        "fixed-lag",
        params=ds.graph.FixedLagParams(lag=100, relinearize_threshold=1e6),
        initial=start,
        progress=False,
    )
    np.testing.assert_allclose(fixed.filter_cov[STEP], exact.filter_cov[STEP], atol=1e-9 * scale)
    isam2 = ds.graph.smooth(
        data,
        "isam2",
        params=ds.graph.ISAM2Params(relinearize_threshold=1e6),
        initial=start,
        joint_steps=[STEP],
        progress=False,
    )
    np.testing.assert_allclose(
        isam2.joints[STEP].cov[:3, :3], exact.filter_cov[STEP], atol=1e-9 * scale
    )
    batch_lag = ds.graph.smooth(data, "batch-fixed-lag", initial=start, progress=False)
    np.testing.assert_allclose(
        batch_lag.filter_cov[STEP], exact.filter_cov[STEP], atol=1e-9 * scale
    )
    assert isinstance(isam2.gtsam["isam2"], gtsam.ISAM2)
