"""The batch fixed-lag smoother (gtsam.BatchFixedLagSmoother): with a window at least the run's
length nothing is marginalized, so on noise-free data it is the full smoother: its per-step
filtering marginals equal iSAM2's and its final estimates equal batch's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbnslam import compare, datasets, graph
from dbnslam.errors import DbnslamError


@pytest.mark.parametrize("sensor", ["relative-position", "range-bearing"])
def test_a_window_as_long_as_the_run_is_the_full_smoother(sensor):
    data = datasets.simulate("loop", seed=2, sensor=sensor, noise=False).prefix(40)
    lagged = graph.smooth(data, "batch-fixed-lag", params=graph.BatchFixedLagParams(lag=1000))
    isam2 = graph.smooth(data, "isam2")
    batch = graph.smooth(data, "batch")
    np.testing.assert_allclose(lagged.filter_mean, isam2.filter_mean, rtol=0, atol=1e-8)
    np.testing.assert_allclose(lagged.filter_cov, isam2.filter_cov, rtol=0, atol=1e-8)
    np.testing.assert_allclose(lagged.pose_mean, batch.pose_mean, rtol=0, atol=1e-8)
    np.testing.assert_allclose(lagged.pose_cov, batch.pose_cov, rtol=0, atol=1e-8)
    np.testing.assert_allclose(lagged.landmark_cov, batch.landmark_cov, rtol=0, atol=1e-8)
    np.testing.assert_allclose(lagged.final.cov, batch.final.cov, rtol=0, atol=1e-8)


def test_a_short_window_keeps_the_map_and_lets_old_poses_go():
    data = datasets.simulate("loop", seed=0)
    lag = 10
    lagged = graph.smooth(data, "batch-fixed-lag", params=graph.BatchFixedLagParams(lag=lag))
    assert len(lagged.landmark_ids) == data.num_landmarks  # the map is never marginalized
    inside = ~np.isnan(lagged.pose_cov[:, 0, 0])
    assert inside.sum() == lag + 1  # the poses still in the window at the end
    assert np.all(np.isfinite(lagged.pose_mean))  # the others as they left it
    # the last pose's filtering marginal at the end is the final joint's pose block
    np.testing.assert_allclose(lagged.final.cov[:3, :3], lagged.filter_cov[-1], atol=1e-9)


def test_it_runs_as_a_builtin_estimator_with_its_options():
    data = datasets.simulate("loop", seed=1).prefix(30)
    options = {"batch-fixed-lag": graph.BatchFixedLagParams(lag=5)}
    cmp = compare.compare(data, ("isam2", "batch-fixed-lag"), options=options, progress=False)
    row = cmp.summary.loc["batch-fixed-lag"]
    assert row["distribution"] == "filtering" and math.isfinite(row["pose_nees"])


@pytest.mark.parametrize("lag", [0, -1, math.nan, math.inf, True, "5"])
def test_a_lag_that_is_not_a_positive_finite_number_is_refused(lag):
    with pytest.raises(DbnslamError, match=r"BatchFixedLagParams: lag must be a positive number"):
        graph.BatchFixedLagParams(lag=lag)
