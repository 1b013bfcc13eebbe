"""Noise calibration from the smoother: planted sigmas recovered, intervals that cover a correct
model at their nominal rate, the stochastic leverage against the exact one."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

import dbnslam as ds
from dbnslam.compare import calibration


@pytest.mark.slow
@pytest.mark.parametrize(
    ("odometry", "sensor"), [(2.0, 1.0), (0.5, 1.0), (1.0, 2.0), (1.0, 0.5)],
    ids=["odometry-2x", "odometry-0.5x", "sensor-2x", "sensor-0.5x"],
)  # fmt: skip
def test_planted_sigmas_are_recovered_to_ten_percent(odometry, sensor):
    # the model claims `factor` times the simulator's sigma: the data say 1 / factor
    data = ds.datasets.simulate("loop", seed=1, steps=1000, odometry_sigma=(0.05, 0.05, 0.01))
    planted = replace(
        data,
        odometry_cov=data.odometry_cov * odometry**2,
        measurement_cov=data.measurement_cov * sensor**2,
    )
    table = ds.compare.calibrate(planted)
    want = np.r_[[1 / odometry] * 3, [1 / sensor] * 2]
    np.testing.assert_allclose(table["scale"].to_numpy(), want, rtol=0.10)
    assert table["leverage"].iloc[0] == "stochastic"  # a large problem
    assert (table["iterations"] <= calibration.MAX_ITERATIONS).all()


@pytest.mark.slow
def test_a_correct_model_is_covered_at_the_nominal_rate():
    # 200 worlds whose noise is what the model says: the 95 % intervals of the five components
    # cover 1 in 95 % of them (binomial bounds at 1e-3 on the 1000 intervals)
    covered = []
    for seed in range(200):
        table = ds.compare.calibrate(ds.datasets.simulate("loop", seed=seed, steps=40),
                                     iterations=1)  # fmt: skip
        assert table["leverage"].iloc[0] == "exact"
        covered += ((table["lo"] <= 1) & (table["hi"] >= 1)).tolist()
    n = len(covered)
    lo, hi = stats.binom.ppf([1e-3, 1 - 1e-3], n, 0.95) / n
    assert lo <= np.mean(covered) <= hi


def test_the_stochastic_leverage_is_the_exact_one_within_its_error():
    data = ds.datasets.simulate("loop", seed=3, steps=60)
    exact = calibration.calibrate(data, iterations=1)
    guess = calibration.calibrate(data, iterations=1, exact_limit=0, probes=128)
    assert (guess["leverage"] == "stochastic").all() and (exact["leverage"] == "exact").all()
    lev_exact = exact["count"] - exact["dof"]
    lev_guess = guess["count"] - guess["dof"]
    assert np.all(np.abs(lev_guess - lev_exact) <= 4 * guess["leverage_se"] + 1e-9)
    assert np.all(guess["leverage_se"] > 0)


def test_the_leverage_sums_to_the_number_of_variables():
    # at a least-squares optimum the hat matrix is a projection: its trace, every residual's
    # leverage summed (the prior's too), is the number of unknowns (to the first order by which
    # the DBN's residuals and GTSAM's errors differ away from zero: 6e-4 of one unknown here)
    data = ds.datasets.simulate("loop", seed=4, steps=30)
    table = calibration.calibrate(data, iterations=1)
    lev = (table["count"] - table["dof"]).sum()
    n = 3 * data.num_poses + 2 * len(set(data.measurement_landmark.tolist()))
    prior = 3.0  # the prior's rows: its leverage is at most 3
    assert n - prior - 1e-2 <= lev <= n + 1e-2


def test_calibrated_scales_the_covariances():
    data = ds.datasets.simulate("loop", seed=0, steps=20)
    table = calibration.calibrate(data, iterations=1)
    fixed = calibration.calibrated(data, table)
    s = table["scale"].to_numpy()
    np.testing.assert_allclose(fixed.odometry_cov[0], data.odometry_cov[0] * np.outer(s[:3], s[:3]))
    np.testing.assert_allclose(
        fixed.measurement_cov[0], data.measurement_cov[0] * np.outer(s[3:], s[3:])
    )
