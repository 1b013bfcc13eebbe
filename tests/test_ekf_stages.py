"""The EKF stages on the dissertation's example, against numbers worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import central_difference

from dbnslam import ekf, models, propagation
from dbnslam.errors import EKFError

# The duration-three example (Wang 2004, figs. 2.5-2.13): robot at the origin facing +x,
# P0 = diag(0.01, 0.01, 0.0025); m1 seen at z = (2, 1), m2 at z = (2, -1), R = 0.01 I.
P0 = np.diag([0.01, 0.01, 0.0025])
R = 0.01 * np.eye(2)
SENSOR = models.RelativePositionSensor()


def _initialized() -> ekf.EKFState:
    state = ekf.EKFState(np.zeros(3), P0)
    ekf.initialize(state, SENSOR, [2.0, 1.0], R, landmark=1)
    ekf.initialize(state, SENSOR, [2.0, -1.0], R, landmark=2)
    return state


def test_initialize_eq_2_18_means():
    state = _initialized()
    assert np.allclose(state.mean, [0, 0, 0, 2, 1, 2, -1])
    assert state.landmark_ids == [1, 2] and state.landmark_slice(2) == slice(5, 7)


def test_initialize_eq_2_19_blocks_by_hand():
    P = _initialized().cov
    # grad1(+) for m1 = [[1, 0, -1], [0, 1, 2]]; grad2(+) = I at heading 0
    assert np.allclose(P[3:5, 3:5], [[0.0225, -0.005], [-0.005, 0.03]])  # G P0 G^T + R
    assert np.allclose(P[0:3, 3:5], [[0.01, 0.0], [0.0, 0.01], [-0.0025, 0.005]])  # P0 G^T
    assert np.allclose(P[0:3, 5:7], [[0.01, 0.0], [0.0, 0.01], [0.0025, 0.005]])


def test_initialize_eq_2_19_correct_form_not_the_printed_zero():
    # (2.19) prints 0 for Sigma_m1m2; with Sigma_x0x0 != 0 it is grad1(+)_1 P0 grad1(+)_2^T
    P = _initialized().cov
    assert np.allclose(P[3:5, 5:7], [[0.0075, -0.005], [0.005, 0.02]])
    assert np.allclose(P, P.T)
    # and it is exactly zero when the robot is certain, as the printed form assumes
    certain = ekf.EKFState(np.zeros(3), np.zeros((3, 3)))
    ekf.initialize(certain, SENSOR, [2.0, 1.0], R, landmark=1)
    ekf.initialize(certain, SENSOR, [2.0, -1.0], R, landmark=2)
    assert np.all(certain.cov[3:5, 5:7] == 0.0)


def test_predict_eq_2_21_2_22_by_hand():
    state = _initialized()
    before = state.cov.copy()
    Q = np.diag([0.01, 0.0025, 0.0004])
    out = ekf.predict(state, [1.0, 0.0, 0.1], Q)
    assert np.allclose(state.mean[:3], [1.0, 0.0, 0.1])  # (2.21)
    assert np.allclose(out.F, [[1, 0, 0], [0, 1, 1], [0, 0, 1]])  # grad1(+) at (x0, u1)
    assert np.allclose(out.G, np.eye(3))  # grad2(+) at heading 0
    # (2.22): F P0 F^T + Q, F Sigma_x0m, landmarks untouched
    assert np.allclose(state.cov[:3, :3], [[0.02, 0, 0], [0, 0.015, 0.0025], [0, 0.0025, 0.0029]])
    assert np.allclose(state.cov[:3, 3:5], [[0.01, 0.0], [-0.0025, 0.015], [-0.0025, 0.005]])
    assert np.array_equal(state.cov[3:, 3:], before[3:, 3:])
    assert np.allclose(state.mean[3:], [2, 1, 2, -1])


def test_predicted_covariance_is_the_first_order_propagation_of_spatial():
    state = _initialized()
    x_r, P_rr = state.mean[:3].copy(), state.cov[:3, :3].copy()
    u, Q = np.array([1.0, 0.2, 0.3]), np.diag([0.01, 0.004, 0.001])
    ekf.predict(state, u, Q)
    joint = np.zeros((6, 6))
    joint[:3, :3], joint[3:, 3:] = P_rr, Q
    ref = propagation.propagate_first_order("compound", np.concatenate([x_r, u]), joint)
    assert np.allclose(state.cov[:3, :3], ref.cov) and np.allclose(state.mean[:3], ref.mean)


@pytest.mark.parametrize("form", ekf.COVARIANCE_FORMS)
def test_update_eq_2_23_to_2_29_against_the_dense_formulas(form):
    state = _initialized()
    ekf.predict(state, [1.0, 0.0, 0.1], np.diag([0.01, 0.0025, 0.0004]))
    x, P = state.mean.copy(), state.cov.copy()
    z = np.array([[0.95, 1.05], [1.1, -0.9]])

    # the dense textbook update, with grad h by central differences (not the toolkit's Jacobian)
    def h(v):
        return np.concatenate([SENSOR.predict(v[:3], v[3:5]), SENSOR.predict(v[:3], v[5:7])])

    H = central_difference(h, x)
    Rb = np.kron(np.eye(2), R)
    nu = z.ravel() - h(x)  # (2.23), measured - predicted
    S = H @ P @ H.T + Rb  # (2.24)
    K = P @ H.T @ np.linalg.inv(S)  # (2.29)
    out = ekf.update(state, SENSOR, z, [R, R], [1, 2], form=form)
    assert np.allclose(out.innovation, nu, atol=1e-8)
    assert np.allclose(out.S, S, atol=1e-8) and np.allclose(out.K, K, atol=1e-7)
    assert np.allclose(state.mean, x + K @ nu, atol=1e-8)  # (2.27)
    assert np.allclose(state.cov, (np.eye(7) - K @ H) @ P, atol=1e-8)  # (2.28)
    assert out.nis == pytest.approx(nu @ np.linalg.solve(S, nu), rel=1e-6) and out.dof == 4
    assert np.array_equal(state.cov, state.cov.T)  # kept exactly symmetric


def test_update_moves_the_estimate_towards_the_measurement():
    # Right after initialization h(x, g(x, z0)) = z0 whatever x is, so the predicted
    # measurement has covariance R, S = 2R, and a linear step moves it exactly halfway to z.
    # The printed (2.23) read literally (predicted - measured) would move it away.
    state = _initialized()
    before = SENSOR.predict(state.mean[:3], state.mean[3:5])
    z = before + np.array([0.3, 0.0])
    out = ekf.update(state, SENSOR, [z], [R], [1])
    assert np.allclose(out.S, 2 * R)
    after = SENSOR.predict(state.mean[:3], state.mean[3:5])
    assert np.allclose(after, before + 0.5 * (z - before), atol=1e-12)


def test_update_touches_only_the_observed_columns_in_the_gain():
    state = _initialized()
    ekf.initialize(state, SENSOR, [5.0, 0.0], R, landmark=3)
    out = ekf.update(state, SENSOR, [[2.0, 1.0]], [R], [1])
    assert list(out.columns) == [0, 1, 2, 3, 4]
    assert out.K.shape == (9, 2)


def test_unscented_prediction_agrees_with_first_order_for_small_noise():
    a, b = _initialized(), _initialized()
    u, Q = np.array([1.0, 0.0, 0.1]), np.diag([1e-6, 1e-6, 1e-7])
    for s in (a, b):
        s.cov[:] *= 1e-4
    ekf.predict(a, u, Q)
    ekf.predict(b, u, Q, propagation="unscented")
    assert np.allclose(a.mean, b.mean, atol=1e-9)
    assert np.allclose(a.cov, b.cov, atol=1e-10)


def test_unscented_initialization_agrees_with_first_order_for_small_noise():
    certain = np.diag([1e-6, 1e-6, 1e-7])
    a, b = ekf.EKFState(np.zeros(3), certain), ekf.EKFState(np.zeros(3), certain)
    ekf.initialize(a, SENSOR, [2.0, 1.0], 1e-6 * np.eye(2), landmark=1)
    ekf.initialize(b, SENSOR, [2.0, 1.0], 1e-6 * np.eye(2), landmark=1, propagation="unscented")
    assert np.allclose(a.mean, b.mean, atol=1e-9) and np.allclose(a.cov, b.cov, atol=1e-11)


def test_state_buffer_grows_without_losing_content():
    state = ekf.EKFState(np.zeros(3), P0, capacity=1)
    rng = np.random.default_rng(0)
    for j in range(40):
        ekf.initialize(state, SENSOR, rng.normal(size=2) * 5, R, landmark=j)
    assert state.size == 83 and state.num_landmarks == 40
    assert np.allclose(state.cov[:3, :3], P0)
    assert np.allclose(state.cov, state.cov.T)
    assert np.linalg.eigvalsh(state.cov)[0] > -1e-12


def test_singular_innovation_covariance_names_the_landmark():
    state = ekf.EKFState(np.zeros(3), np.zeros((3, 3)))
    ekf.initialize(state, SENSOR, [2.0, 1.0], np.zeros((2, 2)), landmark=7)
    with pytest.raises(EKFError, match=r"innovation covariance of landmarks \[7\] is not positive"):
        ekf.update(state, SENSOR, [[2.0, 1.0]], [np.zeros((2, 2))], [7])


def test_individual_d2_from_the_update_equals_the_direct_gating_distance():
    state = _initialized()
    ekf.predict(state, [1.0, 0.0, 0.1], np.diag([0.01, 0.0025, 0.0004]))
    z = np.array([[0.95, 1.05], [1.1, -0.9]])
    direct = ekf.association.pair_compatibility(state, SENSOR, z, [R, R], [1, 2])
    everything = ekf.individual_compatibility(state, SENSOR, z, [R, R])
    out = ekf.update(state.copy(), SENSOR, z, [R, R], [1, 2])
    assert np.allclose(ekf.stages.individual_d2(out), direct)
    assert np.allclose(np.diag(everything), direct)


@pytest.mark.parametrize("capacity", [2, 50])
def test_in_place_outer_update_with_a_padded_buffer(capacity):
    state = ekf.EKFState(np.zeros(3), P0, capacity=capacity)
    for j in range(2):
        ekf.initialize(state, SENSOR, [2.0 + j, 1.0], R, landmark=j)
    before = state.cov.copy()
    V = np.random.default_rng(0).normal(size=(state.size, 2)) * 0.01
    state.subtract_outer(V)
    assert np.allclose(state.cov, before - V @ V.T, atol=1e-15)
    assert np.array_equal(state.cov, state.cov.T)
    assert np.all(state._P[state.size :, :] == 0.0) and np.all(state._P[:, state.size :] == 0.0)
