"""A large EKF state's rank-k updates on one triangle (dsyrk / dsyr2k in place), the other
mirrored only when the whole matrix is read (dbnslam.ekf.state, .triangle_blas): the same
numbers as the full-matrix update to 1e-12, and no reader ever sees the stale half."""

from __future__ import annotations

import numpy as np
import pytest

from dbnslam import datasets, ekf, models
from dbnslam.ekf import compiled, invariant
from dbnslam.ekf import state as state_module
from dbnslam.ekf.triangle_blas import upper_rank_2k, upper_rank_k

SENSOR = models.RelativePositionSensor()
R = 0.01 * np.eye(2)


def _large_state(landmarks: int = 760) -> tuple[ekf.EKFState, np.ndarray]:
    """Every landmark of the grid world in the state, seen from an uncertain pose: n > 1500."""
    world = datasets.simulate("grid", landmarks=landmarks, noise=False)
    x0 = world.truth.poses[0]
    state = ekf.EKFState(x0, np.diag([0.04, 0.04, 0.01]), capacity=landmarks + 7)
    for j, m in zip(world.truth.landmark_ids, world.truth.landmarks, strict=True):
        ekf.initialize(state, SENSOR, SENSOR.predict(x0, m), R, int(j))
        ekf.predict(state, [0.1, 0.0, 0.01], np.diag([1e-4, 1e-4, 1e-5]))
    assert state.size >= state_module._IN_PLACE_FROM
    return state, world.truth.landmarks


def _steps(state, positions, engine_steps: int = 6) -> list:
    """A few predict-update steps of four sightings each; the state's joints after each."""
    rng = np.random.default_rng(3)
    out = []
    for k in range(engine_steps):
        ekf.predict(state, [0.2, 0.0, 0.02], np.diag([1e-3, 1e-3, 1e-4]))
        seen = rng.choice(len(positions), size=4, replace=False)
        z = SENSOR.predict(state.mean[:3], positions[seen]) + 0.01 * rng.normal(size=(4, 2))
        ekf.update(state, SENSOR, z, [R] * 4, seen.tolist())
        if k % 2:  # the invariant update's transport: a rank-2k change on the triangle too
            z1 = SENSOR.predict(state.mean[:3], positions[seen[:1]])
            invariant.update(state, SENSOR, z1, [R], seen[:1].tolist())
        out.append((state.mean.copy(), state.cov.copy()))
    return out


def test_the_triangle_update_is_the_full_update(monkeypatch):
    state, positions = _large_state()
    twin = state.copy()
    lazy = _steps(state, positions)
    monkeypatch.setattr(state_module, "_IN_PLACE_FROM", 10**9)  # numpy's full-matrix path
    full = _steps(twin, positions)
    # to 1e-12 of the numbers' scale (coordinates of 150 m, variances of 370 m^2): the two
    # sum V V^T in different orders, an ulp of its entries, amplified by the gain
    for (m1, P1), (m2, P2) in zip(lazy, full, strict=True):
        np.testing.assert_allclose(m1, m2, rtol=0, atol=1e-12 * np.abs(m2).max())
        np.testing.assert_allclose(P1, P2, rtol=0, atol=1e-12 * np.abs(P2).max())
        assert np.array_equal(P1, P1.T)


def test_the_step_pays_no_mirror_and_reads_the_current_half():
    state, positions = _large_state()
    ekf.update(state, SENSOR, SENSOR.predict(state.mean[:3], positions[:2]), [R, R], [0, 1])
    assert state._stale_lower  # the lower triangle was not mirrored by the update
    stored = state.storage.copy()
    cols = np.r_[0:3, state.landmark_slice(5), state.landmark_slice(400)]
    read = state.columns(cols)
    assert state._stale_lower  # reading the step's columns does not mirror either
    upper = np.triu(stored)
    whole = upper + np.triu(stored, 1).T
    np.testing.assert_array_equal(read, whole[:, cols])
    assert not np.array_equal(stored, stored.T)  # the stale half is really stale
    np.testing.assert_array_equal(state.cov, whole)  # the full read mirrors
    assert not state._stale_lower


def test_removing_landmarks_from_a_stale_state_keeps_the_marginal():
    state, positions = _large_state()
    ekf.update(state, SENSOR, SENSOR.predict(state.mean[:3], positions[:1]), [R], [0])
    assert state._stale_lower
    whole = np.triu(state.storage) + np.triu(state.storage, 1).T
    gone = list(range(0, 700))
    keep = np.r_[0:3, [state.landmark_start(j) + a for j in range(700, 760) for a in (0, 1)]]
    state.remove_landmarks(gone)
    np.testing.assert_array_equal(state.cov, whole[np.ix_(keep, keep)])


def test_the_compiled_engine_starts_from_a_whole_matrix(monkeypatch):
    # a readable step leaves the triangle stale; the compiled step mirrors before its kernels
    # (the triangle path from a smaller state, for a shorter run)
    monkeypatch.setattr(state_module, "_IN_PLACE_FROM", 60)
    data = datasets.simulate("grid", landmarks=760, seed=4).prefix(300)
    readable, fast = ekf.Filter(data), ekf.Filter(data)
    for k in range(data.num_steps + 1):
        for _ in readable.step(k):
            pass
        if k % 2 == 0:
            for _ in fast.step(k):
                pass
        else:
            assert compiled.CompiledSteps(fast).step(k)
    assert readable.state.size >= 60 and readable.state._stale_lower
    np.testing.assert_allclose(fast.state.cov, readable.state.cov, rtol=0, atol=1e-10)
    np.testing.assert_allclose(fast.state.mean, readable.state.mean, rtol=0, atol=1e-10)


@pytest.mark.parametrize("n", [1, 7, 40])
def test_the_blas_calls_touch_one_triangle_of_the_block(n):
    rng = np.random.default_rng(n)
    buffer = rng.normal(size=(n + 5, n + 5))
    before = buffer.copy()
    V, W = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    upper_rank_k(buffer, n, V, -1.0)
    upper = np.triu_indices(n)
    np.testing.assert_allclose(
        buffer[:n, :n][upper], (before[:n, :n] - V @ V.T)[upper], rtol=0, atol=1e-12
    )
    lower = np.tril_indices(n, -1)
    np.testing.assert_array_equal(buffer[:n, :n][lower], before[:n, :n][lower])
    np.testing.assert_array_equal(buffer[n:], before[n:])
    np.testing.assert_array_equal(buffer[:, n:], before[:, n:])
    buffer = before.copy()
    upper_rank_2k(buffer, n, V, W, 0.5)
    np.testing.assert_allclose(
        buffer[:n, :n][upper], (before[:n, :n] + 0.5 * (V @ W.T + W @ V.T))[upper], atol=1e-12
    )
    np.testing.assert_array_equal(buffer[:n, :n][lower], before[:n, :n][lower])
