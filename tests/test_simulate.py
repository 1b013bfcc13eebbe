"""Simulated worlds: determinism, the noise-free switch, the world specifications, statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from dbnslam import datasets, models, spatial
from dbnslam.errors import DatasetError


def test_same_seed_same_data_and_different_seed_different_data():
    a, b, c = (datasets.simulate("loop", seed=s) for s in (5, 5, 6))
    assert np.array_equal(a.measurement_value, b.measurement_value)
    assert np.array_equal(a.truth.poses, b.truth.poses)
    assert not np.allclose(a.truth.poses, c.truth.poses)


@pytest.mark.parametrize("world", sorted(datasets.WORLDS))
@pytest.mark.parametrize("sensor", models.SENSOR_KINDS)
def test_noise_free_data_equal_the_model_means(world, sensor):
    opts = {"landmarks": 60} if world == "grid" else {}
    data = datasets.simulate(world, noise=False, sensor=sensor, **opts)
    t = data.truth
    assert np.allclose(t.poses, data.dead_reckoning(), atol=1e-9)
    assert np.allclose(t.poses[0], data.prior_mean)
    h = models.sensor_model(sensor)
    for i in range(data.num_measurements):
        if t.association[i] == -1:  # clutter: no landmark to predict
            continue
        m = t.landmark(t.association[i])
        pred = h.predict(t.poses[data.measurement_step[i]], m)
        assert np.allclose(h.residual(data.measurement_value[i], pred), 0.0, atol=1e-9)
    # the nominal covariances are kept, so the estimators still have something to propagate
    assert np.all(np.diagonal(data.odometry_cov, axis1=1, axis2=2) > 0)


def test_noisy_odometry_follows_the_motion_model():
    # v_k = the noise that took truth k-1 to truth k: x_k = x_{k-1} (+) (u_k + v_k)
    data = datasets.simulate("loop", seed=3, laps=3)
    t = data.truth.poses
    v = spatial.tail_to_tail(t[:-1], t[1:]) - data.odometry
    v[:, 2] = spatial.wrap_angle(v[:, 2])
    Q = data.odometry_cov[0]
    nees = np.einsum("ki,ij,kj->k", v, np.linalg.inv(Q), v)
    n = len(nees)
    lo, hi = stats.chi2.ppf([0.005, 0.995], 3 * n) / n
    assert lo < nees.mean() < hi


def test_noisy_measurements_follow_the_perception_model():
    data = datasets.simulate("esde", seed=4, sensor="range-bearing")
    h = models.RangeBearingSensor()
    t = data.truth
    lms = np.array([t.landmark(j) for j in data.measurement_landmark])
    r = h.residual(data.measurement_value, h.predict(t.poses[data.measurement_step], lms))
    nis = np.einsum("ni,nij,nj->n", r, np.linalg.inv(data.measurement_cov), r)
    n = len(nis)
    lo, hi = stats.chi2.ppf([0.005, 0.995], 2 * n) / n
    assert lo < nis.mean() < hi


def test_esde_world_matches_its_specification():
    data = datasets.simulate("esde", noise=False)
    assert data.num_steps == 400 and len(data.truth.landmark_ids) == 15
    assert data.sensor == "relative-position"
    assert np.allclose(data.odometry, [0.25, 0.0, 0.075])
    ranges = np.hypot(*data.measurement_value.T)
    assert ranges.min() >= 0.5 and ranges.max() <= 5.0
    # a circle: every pose at the same distance from the centre, r = 0.25 / (2 sin(0.0375))
    radius = 0.25 / (2 * math.sin(0.075 / 2))
    assert np.allclose(np.hypot(*data.truth.poses[:, :2].T), radius)


def test_dissertation_world_is_duration_three_with_two_landmarks():
    data = datasets.load("dissertation")
    assert data.num_poses == 3 and list(data.landmark_ids) == [1, 2]
    for k in range(3):  # both landmarks seen from every pose
        assert sorted(m.landmark for m in data.measurements_at(k)) == [1, 2]
    assert np.all(np.diag(data.prior_cov) > 0)  # so that (2.19)'s cross terms are non-zero


@pytest.mark.slow
def test_loop_closes_and_grid_scales():
    loop = datasets.simulate("loop", noise=False)
    assert np.allclose(loop.truth.poses[-1][:2], loop.truth.poses[0][:2], atol=1e-9)
    grid = datasets.simulate("grid", landmarks=2500, seed=1)
    assert grid.num_landmarks == 2500  # the lawnmower path sees every landmark


def test_field_of_view_and_range_limits():
    data = datasets.simulate(
        "loop", noise=False, sensor="range-bearing", fov=math.pi / 2, max_range=6.0
    )
    bearing, rng = data.measurement_value.T
    assert np.all(np.abs(bearing) <= math.pi / 4 + 1e-12) and np.all(rng <= 6.0)


def test_unknown_association_keeps_the_truth():
    data = datasets.simulate("loop", known_association=False)
    assert not data.known_association
    assert np.all(data.measurement_landmark == datasets.UNKNOWN)
    assert data.num_landmarks == 24
    known = datasets.simulate("loop")
    assert np.array_equal(data.truth.association, known.measurement_landmark)


def test_bad_options_are_named():
    with pytest.raises(DatasetError, match=r"unknown options \['radus'\]"):
        datasets.simulate("loop", radus=3)
    with pytest.raises(DatasetError, match="unknown world 'moon'"):
        datasets.simulate("moon")
    with pytest.raises(DatasetError, match="measurement_sigma needs 2 entries"):
        datasets.simulate("loop", measurement_sigma=(0.1, 0.1, 0.1))
