"""The information bound (dbnslam.bound): a Kalman filter's covariance on a linear-Gaussian
world, GTSAM's marginals of the batch information at the truth on nonlinear ones, and the
efficiency table's columns on errors drawn from a known covariance."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from dbnslam import bound, compare, datasets, graph
from dbnslam.compare.efficiency import efficiency_table
from dbnslam.compare.montecarlo import MonteCarloResult
from dbnslam.datasets import Dataset, GroundTruth
from dbnslam.errors import DbnslamError
from dbnslam.graph.frames import tangent_to_global
from dbnslam.graph.marginal_tables import joint

LANDMARKS = np.array([[2.0, 3.0], [5.5, -2.0], [9.0, 1.5], [14.0, -3.5]])


def _linear_world(K: int = 25) -> Dataset:
    """Heading known to be 0 at every step (zero prior and odometry variance in theta, no
    turning): the poses move by u + v and the relative-position sensor sees m - p, a linear-
    Gaussian system."""
    poses = np.column_stack([np.arange(K + 1) * 0.7, np.zeros(K + 1), np.zeros(K + 1)])
    steps, values, ids = [], [], []
    for k in range(K + 1):
        for j, m in enumerate(LANDMARKS):
            if abs(m[0] - poses[k, 0]) < 4.0:
                steps.append(k)
                values.append(m - poses[k, :2])
                ids.append(j)
    R = np.array([[0.04, 0.01], [0.01, 0.02]])
    Q = np.array([[0.01, 0.002, 0.0], [0.002, 0.005, 0.0], [0.0, 0.0, 0.0]])
    return Dataset(
        name="linear",
        sensor="relative-position",
        prior_mean=poses[0],
        prior_cov=np.diag([0.02, 0.03, 0.0]),
        odometry=np.tile([0.7, 0.0, 0.0], (K, 1)),
        odometry_cov=np.broadcast_to(Q, (K, 3, 3)),
        measurement_step=np.array(steps),
        measurement_value=np.array(values),
        measurement_cov=np.broadcast_to(R, (len(steps), 2, 2)),
        measurement_landmark=np.array(ids),
        truth=GroundTruth(poses, np.arange(len(LANDMARKS)), LANDMARKS, np.array(ids)),
        metadata={"source": "simulated"},
    )


def _kalman_filter(data: Dataset):
    """A Kalman filter of the linear system, written out: state [p, m_j ...] (positions)."""
    P = data.prior_cov[:2, :2].copy()
    order, covs = [], []
    for k in range(data.num_poses):
        if k:
            P[:2, :2] += data.odometry_cov[k - 1][:2, :2]  # p_k = p_k-1 + u + v
        for i in range(*data.measurement_slice(k).indices(data.num_measurements)[:2]):
            j, R = int(data.measurement_landmark[i]), data.measurement_cov[i]
            if j not in order:  # m = p + z: its covariance and cross-covariance
                n = len(P)
                A = np.zeros((n + 2, n))
                A[:n] = np.eye(n)
                A[n:, :2] = np.eye(2)
                P = A @ P @ A.T
                P[n:, n:] += R
                order.append(j)
                continue
            H = np.zeros((2, len(P)))
            H[:, :2] = -np.eye(2)
            c = 2 + 2 * order.index(j)
            H[:, c : c + 2] = np.eye(2)
            S = H @ P @ H.T + R
            G = P @ H.T @ np.linalg.inv(S)
            P = (np.eye(len(P)) - G @ H) @ P
        covs.append(P.copy())
    return covs, order


def test_on_a_linear_gaussian_world_the_bound_is_the_kalman_filters_covariance():
    data = _linear_world()
    b = bound.filtering_bound(data)
    covs, order = _kalman_filter(data)
    assert b.landmark_ids.tolist() == order
    for k, P in enumerate(covs):
        np.testing.assert_allclose(b.pose_cov[k][:2, :2], P[:2, :2], rtol=0, atol=1e-10)
        assert np.all(b.pose_cov[k][2] == 0)  # the heading is known exactly
    n = len(covs[-1])
    np.testing.assert_allclose(b.final.cov[3:, 3:], covs[-1][2:n, 2:n], rtol=0, atol=1e-10)


def _gtsam_bound(data: Dataset, k: int, ids):
    """The (x_k, map) marginal of the batch information of steps 0..k at the truth (GTSAM)."""
    truth = data.truth.poses
    lms = {int(j): m for j, m in zip(data.truth.landmark_ids, data.truth.landmarks, strict=True)}
    g, values = graph.build(data, steps=k, initial=(truth[: k + 1], lms))
    marginals = gtsam.Marginals(g, values)
    seen = [j for j in ids if values.exists(graph.L(j))]
    return joint(marginals, k, truth[k], seen, values.atPoint2, values), marginals


@pytest.mark.parametrize("sensor", ["relative-position", "range-bearing"])
def test_the_bound_is_the_batch_information_at_the_truth_marginalized(sensor):
    # noise-free: the factors' linearization at the truth is the DBN's (DESIGN.md exactness)
    data = datasets.simulate("loop", seed=4, sensor=sensor, noise=False).prefix(60)
    b = bound.filtering_bound(data)
    ids = b.landmark_ids.tolist()
    for k in (3, 17, 41, 60):
        want, marginals = _gtsam_bound(data, k, ids)
        cov = tangent_to_global(marginals.marginalCovariance(graph.X(k)), [data.truth.poses[k, 2]])
        np.testing.assert_allclose(b.pose_cov[k], cov, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(b.final.cov, want.cov, rtol=1e-9, atol=1e-12)


def test_where_the_bound_does_not_exist_it_says_why():
    cases = {
        "has no ground truth": datasets.load("victoria-park-1k"),
        "is not simulated": datasets.load("city-trees-1k"),
        "range-only landmarks": datasets.simulate("loop", sensor="range", steps=20),
        "is clutter": datasets.simulate("loop", seed=1, clutter_rate=0.5),
    }
    for message, data in cases.items():
        with pytest.raises(DbnslamError, match=message):
            bound.filtering_bound(data)


def _mc(errors, covs, bounds) -> MonteCarloResult:
    runs, steps = errors.shape[:2]
    nees = np.zeros((runs, steps))
    info = np.linalg.inv(bounds)  # every run the same information: the bound is B itself
    return MonteCarloResult(
        "w",
        runs,
        0,
        0.95,
        {"a": nees},
        (0, 1),
        {"a": errors},
        {"a": covs},
        bound_information=info,
    )


def test_errors_drawn_from_the_bound_are_efficient_and_a_halved_claim_is_flagged():
    rng = np.random.default_rng(7)
    runs, steps = 400, 6
    A = rng.normal(size=(steps, 3, 3))
    B = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(3)  # a bound per step, the same every run
    bounds = np.broadcast_to(B, (runs, steps, 3, 3)).copy()
    errors = np.stack(
        [rng.multivariate_normal(np.zeros(3), B[k], size=runs) for k in range(steps)], 1
    )
    per_step, overall = efficiency_table(_mc(errors, 0.5 * bounds, bounds))
    eff = per_step["efficiency"].to_numpy()
    se = per_step["efficiency_se"].to_numpy()
    assert np.all(np.abs(eff - 1) < 4 * se)  # an efficient estimator, within Monte Carlo error
    assert per_step["flagged"].all()
    np.testing.assert_allclose(per_step["claimed_ratio"], 0.5, rtol=1e-9)  # half, everywhere
    np.testing.assert_allclose(per_step["bound_xy"], B[:, 0, 0] + B[:, 1, 1], rtol=1e-9)
    assert abs(overall.loc["a", "efficiency"] - 1) < 4 * overall.loc["a", "efficiency_se"]
    per_step, overall = efficiency_table(_mc(2 * errors, 2.0 * bounds, bounds))
    assert not per_step["flagged"].any()  # an honest claim above the bound
    np.testing.assert_allclose(per_step["claimed_ratio"], 2.0, rtol=1e-9)
    assert np.all(np.abs(per_step["efficiency"] - 4) < 4 * 4 * se)  # twice the error: 4x MSE


def test_the_smoothing_bound_ends_where_the_filtering_bound_ends_and_is_below_it():
    data = datasets.simulate("loop", seed=5, noise=False).prefix(50)
    filtering = bound.filtering_bound(data)
    smoothing = graph.smoothing_bound(data)
    assert smoothing.landmark_ids.tolist() == filtering.landmark_ids.tolist()
    np.testing.assert_allclose(smoothing.final.cov, filtering.final.cov, rtol=1e-9, atol=1e-12)
    for k in range(1, data.num_poses):  # all the data tells at least what the past told
        gap = np.linalg.eigvalsh(filtering.pose_cov[k] - smoothing.pose_cov[k])
        assert gap.min() > -1e-9 * np.abs(filtering.pose_cov[k]).max()  # rounding only
    with pytest.raises(DbnslamError, match="has no ground truth"):
        graph.smoothing_bound(datasets.load("victoria-park-1k"))


def test_the_monte_carlo_bound_averages_information_not_bounds():
    # two runs whose information differs: the unconditional PCRB inverts the average
    J1, J2 = np.diag([4.0, 1.0, 2.0]), np.diag([1.0, 4.0, 2.0])
    info = np.stack([J1, J2])[:, None]  # (runs, 1 step, 3, 3)
    from dbnslam.compare.efficiency import pcrb

    np.testing.assert_allclose(pcrb(info)[0], np.diag([0.4, 0.4, 0.5]), rtol=1e-12)
    # the average of the runs' bounds, (1/4 + 1) / 2 = 0.625 per axis, is larger (Jensen)


@pytest.mark.slow
def test_a_monte_carlo_run_carries_its_bound_and_says_when_there_is_none():
    from dbnslam import compare

    mc = compare.monte_carlo(
        "loop", runs=3, seed=1, estimators=("ekf",), executor="serial", keep_runs=True
    )
    per_step, overall = mc.efficiency()
    assert mc.bound_information.shape[:2] == (3, 101)
    assert np.isfinite(overall.loc["ekf", "efficiency"]) and overall.loc["ekf", "efficiency"] > 0
    # each run's bound is that of the world its seed simulates (the plumbing, not the math)
    seeds = compare.run_seeds(1, 3)
    info = np.stack(
        [
            bound.filtering_bound(datasets.simulate("loop", seed=s), information=True).information
            for s in seeds
        ]
    )
    np.testing.assert_array_equal(mc.bound_information, info)
    from dbnslam.compare.efficiency import pcrb

    B = pcrb(info)
    ekf_rows = per_step[per_step.estimator == "ekf"]
    np.testing.assert_allclose(ekf_rows["bound_xy"][1:], (B[:, 0, 0] + B[:, 1, 1])[1:], rtol=1e-12)
    cluttered = compare.monte_carlo(
        "loop", runs=2, seed=1, estimators=("ekf",), executor="serial", clutter_rate=0.5
    )
    with pytest.raises(DbnslamError, match="no information bound for these runs"):
        cluttered.efficiency()
    skipped = compare.monte_carlo(
        "loop", runs=2, seed=1, estimators=("ekf",), executor="serial", bound=False
    )
    with pytest.raises(DbnslamError, match=r"run monte_carlo\(\.\.\., bound=True\)"):
        skipped.efficiency()


@pytest.mark.parametrize("sensor", ["relative-position", "range-bearing"])
def test_the_smoothing_bound_of_noisy_data_is_the_information_at_the_truth(sensor):
    # the filtering bound (numpy, every Jacobian at the truth, the noise drawn never read) is at
    # each step k the smoothing bound of the data up to k at x_k: on noisy data too; built from
    # the measured odometry the two differed by 0.07-0.37 %
    noisy = datasets.simulate("loop", seed=7, sensor=sensor).prefix(60)
    filtering = bound.filtering_bound(noisy)
    scale = np.abs(filtering.final.cov).max()
    whole = graph.smoothing_bound(noisy)
    np.testing.assert_allclose(whole.final.cov, filtering.final.cov, rtol=0, atol=1e-10 * scale)
    for k in (5, 23, 41):
        prefix = graph.smoothing_bound(noisy.prefix(k))
        np.testing.assert_allclose(
            prefix.final.cov[:3, :3], filtering.pose_cov[k], rtol=0, atol=1e-10 * scale
        )


@pytest.mark.slow
def test_a_smoothed_estimate_is_judged_against_the_smoothing_bound():
    # the issue: a correct batch smoother judged against the filtering bound looked "below the
    # bound" at most steps; each run's information given all its data is at least that given
    # the data so far, so the smoothing bound is below the filtering one at every step
    from dataclasses import replace as replaced

    mc = compare.monte_carlo(
        "loop", runs=12, seed=4, estimators=("ekf", "batch"), executor="serial", steps=60,
        odometry_sigma=(0.05, 0.05, np.radians(5.0)),
    )  # fmt: skip
    per_step, overall = mc.efficiency()
    assert (
        overall.loc["ekf", "bound"] == "filtering" and overall.loc["batch", "bound"] == "smoothed"
    )
    smoothing = per_step[per_step.estimator == "batch"]["bound_xy"].to_numpy()[1:]
    filtering = per_step[per_step.estimator == "ekf"]["bound_xy"].to_numpy()[1:]
    assert np.all(smoothing <= filtering * (1 + 1e-12))
    assert np.mean(smoothing) < 0.9 * np.mean(filtering)
    wrong = replaced(mc, distributions={**mc.distributions, "batch": "filtering"})
    _, as_if_filtering = wrong.efficiency()
    assert as_if_filtering.loc["batch", "steps_flagged"] > 3 * max(
        overall.loc["batch", "steps_flagged"], 1
    )
