"""The right-invariant EKF-SLAM (``invariant-ekf``): the same filter as Barrau & Bonnabel's,
written literally in their error coordinates here as an oracle; the smoother on noise-free
data; the published consistency; the in-place rank-2 covariance change it uses."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import esde_inconsistency_runs, mean_pose_nees
from scipy.linalg import expm

from dbnslam import compare, datasets, ekf, graph, models, spatial
from dbnslam.ekf.state import _IN_PLACE_FROM, EKFState
from dbnslam.errors import EKFOptionError

J = np.array([[0.0, -1.0], [1.0, 0.0]])


def _dh_dq(kind, q):
    """d z / d (landmark in the robot frame), by hand."""
    if kind == "relative-position":
        return np.eye(2)
    r2 = q @ q
    return np.array([[-q[1] / r2, q[0] / r2], [q[0], q[1]] / np.sqrt(r2)])


def _exp(omega, v):
    """SE(2)'s exponential of the twist (v, omega) as a 3x3 matrix (scipy's expm)."""
    return expm(np.array([[0.0, -omega, v[0]], [omega, 0.0, v[1]], [0.0, 0.0, 0.0]]))


class _Oracle:
    """Barrau & Bonnabel's filter (arXiv:1510.06263): mean on SE_{1+L}(2), covariance of the
    right-invariant error e (X = exp(e) X_hat) in the order (robot position, heading,
    landmarks); prediction P + Ad D Q D^T Ad^T (the error Jacobian is I), update with
    H_e = dh/dq R^T [-I, 0, I], the correction on the group, new landmarks e_p = e_x + R G_z dz.
    Written from the paper's equations, not from dbnslam.ekf.invariant."""

    def __init__(self, data):
        self.sensor = models.sensor_model(data.sensor)
        self.theta, self.pos = data.prior_mean[2], [data.prior_mean[:2].copy()]
        x0 = data.prior_mean
        T = np.eye(3)
        T[:2, 2] = -J @ x0[:2]  # e = T (true - estimate), global first-order error
        self.P = T @ data.prior_cov @ T.T
        self.ids = []

    def pose(self):
        return np.array([*self.pos[0], self.theta])

    def T(self):
        T = np.eye(1 + 2 * len(self.pos))
        for i, p in enumerate(self.pos):
            rows = slice(0, 2) if i == 0 else slice(1 + 2 * i, 3 + 2 * i)
            T[rows, 2] = -J @ p
        return T

    def global_cov(self):
        Ti = np.linalg.inv(self.T())
        return Ti @ self.P @ Ti.T

    def predict(self, u, Q):
        x = self.pose()
        new = spatial.compound(x, u)
        D = spatial.compound_jacobians(spatial.inverse(u), u)[1]  # U^-1 U(u + w) ~ exp(D w)
        # the adjoint of SE_{1+L}(2) at the new mean carries a robot twist (v, omega) into the
        # error of every component: a turn of the robot turns the frame of the landmarks too
        Ad = np.zeros((len(self.P), 3))
        Ad[:2, :2], Ad[2, 2] = spatial.rotation(new[2]), 1.0
        for i, p in enumerate([new[:2], *self.pos[1:]]):
            rows = slice(0, 2) if i == 0 else slice(1 + 2 * i, 3 + 2 * i)
            Ad[rows, 2] = -J @ p
        self.P += Ad @ D @ Q @ D.T @ Ad.T
        self.pos[0], self.theta = new[:2], new[2]

    def update(self, z, R, landmarks):
        kind, x = self.sensor.kind, self.pose()
        Rot = spatial.rotation(self.theta)
        n = self.P.shape[0]
        H, nu = np.zeros((2 * len(z), n)), []
        for i, (zi, j) in enumerate(zip(z, landmarks, strict=True)):
            a = self.ids.index(j)
            q = Rot.T @ (self.pos[1 + a] - self.pos[0])
            block = _dh_dq(kind, q) @ Rot.T
            H[2 * i : 2 * i + 2, 0:2] = -block
            H[2 * i : 2 * i + 2, 3 + 2 * a : 5 + 2 * a] = block
            nu.append(self.sensor.residual(zi, self.sensor.predict(x, self.pos[1 + a][None])[0]))
        S = H @ self.P @ H.T
        for i, Ri in enumerate(R):
            S[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] += Ri
        K = self.P @ H.T @ np.linalg.inv(S)
        e = K @ np.concatenate(nu)
        IKH = np.eye(n) - K @ H
        self.P = IKH @ self.P @ IKH.T + K @ (S - H @ self.P @ H.T) @ K.T
        omega = e[2]
        for i in range(len(self.pos)):
            v = e[0:2] if i == 0 else e[1 + 2 * i : 3 + 2 * i]
            self.pos[i] = (_exp(omega, v) @ np.array([*self.pos[i], 1.0]))[:2]
        self.theta = spatial.wrap_angle(self.theta + omega)

    def initialize(self, z, R, j):
        Rot = spatial.rotation(self.theta)
        q = spatial.relative_point(np.zeros(3), self.sensor.inverse(np.zeros(3), z))
        G = Rot @ np.linalg.inv(_dh_dq(self.sensor.kind, q))
        n = self.P.shape[0]
        P = np.zeros((n + 2, n + 2))
        P[:n, :n] = self.P
        P[n:, :n] = self.P[0:2]
        P[:n, n:] = self.P[:, 0:2]
        P[n:, n:] = self.P[0:2, 0:2] + G @ R @ G.T
        self.P = P
        self.pos.append(self.sensor.inverse(self.pose(), z))
        self.ids.append(j)


@pytest.mark.parametrize("form", ekf.COVARIANCE_FORMS)
@pytest.mark.parametrize("sensor", models.PLACING_SENSORS)
def test_the_invariant_ekf_is_barrau_and_bonnabels_filter_in_global_coordinates(sensor, form):
    # the Cholesky form updates and transports the covariance in one pass, the Joseph form
    # runs the standard update and then the retraction: both are the paper's filter
    data = datasets.simulate("loop", sensor=sensor, seed=4, odometry_sigma=(0.05, 0.02, 0.05))
    data = data.prefix(40)
    run = ekf.run(data, ekf.EKFOptions(update="invariant", covariance_form=form), joint_every=10)
    oracle = _Oracle(data)
    for k in range(data.num_steps + 1):
        if k:
            oracle.predict(data.odometry[k - 1], data.odometry_cov[k - 1])
        rows = data.measurement_slice(k)
        z, R = data.measurement_value[rows], data.measurement_cov[rows]
        lm = data.measurement_landmark[rows].tolist()
        seen = [i for i, j in enumerate(lm) if j in oracle.ids]
        if seen:
            oracle.update(z[seen], R[seen], [lm[i] for i in seen])
        for i, j in enumerate(lm):
            if j not in oracle.ids:
                oracle.initialize(z[i], R[i], j)
        cov = oracle.global_cov()
        assert np.allclose(run.pose_mean[k], oracle.pose(), atol=1e-10, rtol=0), f"step {k}"
        assert np.allclose(run.pose_cov[k], cov[:3, :3], atol=1e-12, rtol=1e-9), f"step {k}"
        if k in run.joints:
            joint = run.joints[k]
            assert list(joint.landmark_ids) == oracle.ids
            means = np.concatenate([oracle.pose(), *oracle.pos[1:]])
            assert np.allclose(joint.mean, means, atol=1e-10, rtol=0)
            assert np.allclose(joint.cov, cov, atol=1e-12, rtol=1e-9)
    # and it is not the standard EKF: the correction on the group moves the result
    plain = ekf.run(data)
    assert np.abs(plain.final.mean - run.final.mean).max() > 1e-4


@pytest.mark.parametrize("sensor", models.PLACING_SENSORS)
def test_on_noise_free_data_the_invariant_ekf_is_the_smoother(sensor):
    data = datasets.simulate("loop", sensor=sensor, noise=False, prior_sigma=(0.05, 0.03, 0.02))
    filt = ekf.run(data, ekf.VARIANTS["invariant-ekf"], joint_every=25)
    batch = graph.smooth(data, "batch")
    final = batch.final.reordered(filt.landmark_ids)
    assert np.linalg.norm(filt.final.cov - final.cov) <= 1e-8 * np.linalg.norm(final.cov)
    inc = graph.smooth(data, "isam2")
    for k in range(data.num_poses):
        gap = np.linalg.norm(filt.pose_cov[k] - inc.filter_cov[k])
        assert gap <= 1e-8 * np.linalg.norm(inc.filter_cov[k]), f"step {k}"


@pytest.mark.slow
def test_published_direction_the_invariant_ekf_is_consistent_where_the_ekf_is_not():
    # Barrau & Bonnabel (2015): on the same runs the invariant EKF's average NEES is
    # near the state dimension (3) while the standard EKF's is not; here against the 99.9 %
    # chi-square band of the 12-run, per-step average
    from scipy import stats

    runs = 12
    data = esde_inconsistency_runs(runs)

    def nees(options=None):
        return mean_pose_nees(data, options)  # (steps,): the Monte Carlo average per step

    lo, hi = stats.chi2.ppf([0.0005, 0.9995], 3 * runs) / runs
    standard, invariant = nees(), nees(ekf.VARIANTS["invariant-ekf"])
    assert invariant.mean() < standard.mean()
    assert lo < invariant.mean() < hi < standard.mean()


@pytest.mark.parametrize("n", [11, _IN_PLACE_FROM + 1])
def test_the_rank_two_change_is_exact_and_symmetric(n):
    rng = np.random.default_rng(n)
    state = EKFState(np.zeros(3), np.eye(3), capacity=(n - 3) // 2 + 3)
    for j in range((n - 3) // 2):
        state.append_landmark(j)
    A = rng.normal(size=(n, n))
    state.cov[:] = A @ A.T
    before = state.cov.copy()
    a, b = rng.normal(size=n), rng.normal(size=n)
    state.add_symmetric(a, b)
    assert np.allclose(state.cov, before + np.outer(a, b) + np.outer(b, a), atol=1e-10)
    assert np.array_equal(state.cov, state.cov.T)


def _options(changes: dict) -> ekf.EKFOptions | None:
    """Options that are valid on their own (the invariant update left out)."""
    if "iterations" in changes:
        return ekf.EKFOptions(update="iterated", **changes)
    return ekf.EKFOptions(**changes)


def test_invariant_options_are_checked_and_named():
    loop = datasets.load("loop")
    with pytest.raises(EKFOptionError, match="unknown update 'left-invariant'"):
        ekf.EKFOptions(update="left-invariant")
    for bad, message in (
        ({"propagation": "unscented"}, "update='invariant' needs propagation='first-order'"),
        ({"linearization": "first-estimates"}, "needs propagation='first-order' and update="),
        ({"iterations": 3}, "iterations applies to update='iterated' only"),
    ):
        with pytest.raises(EKFOptionError, match=message):
            ekf.EKFOptions(update="invariant", **bad)
        with pytest.raises(compare.CompareError, match="is not this variant|applies to|needs prop"):
            compare.compare(loop, ("invariant-ekf",), options={"invariant-ekf": _options(bad)})
    cmp = compare.compare(loop, ("invariant-ekf",))
    direct = ekf.run(loop, ekf.VARIANTS["invariant-ekf"])
    np.testing.assert_array_equal(cmp.estimates["invariant-ekf"].pose_mean, direct.pose_mean)
