"""The GTSAM side: frames, factors, graph structure, solvers, errors."""

from __future__ import annotations

import math
from dataclasses import replace

import gtsam
import numpy as np
import pytest
from helpers import central_difference
from scipy import stats

from dbnslam import datasets, ekf, graph, models, spatial
from dbnslam.errors import GraphError, InvalidArgument
from dbnslam.graph import L, X

# ------------------------------------------------------------------------------ frames


def test_tangent_to_global_at_a_quarter_turn_by_hand():
    # body-frame forward variance 0.04, left variance 0.01, heading pi/2: the world sees
    # the forward uncertainty along y and the left uncertainty along -x
    cov_t = np.diag([0.04, 0.01, 0.002])
    assert np.allclose(graph.tangent_to_global(cov_t, [math.pi / 2]), np.diag([0.01, 0.04, 0.002]))
    joint_t = np.zeros((5, 5))
    joint_t[:3, :3], joint_t[3:, 3:] = cov_t, np.diag([0.5, 0.7])
    joint_t[0, 3] = joint_t[3, 0] = 0.003  # forward error correlated with the point's x
    joint = graph.tangent_to_global(joint_t, [math.pi / 2, None])
    assert joint[1, 3] == pytest.approx(0.003) and joint[0, 3] == pytest.approx(0.0)
    assert np.allclose(joint[3:, 3:], np.diag([0.5, 0.7]))  # Point2 blocks unchanged
    assert np.allclose(graph.global_to_tangent(joint, [math.pi / 2, None]), joint_t)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tangent_to_global_against_monte_carlo_of_retract(seed):
    rng = np.random.default_rng(seed)
    x = gtsam.Pose2(*rng.uniform(-5, 5, 2), rng.uniform(-math.pi, math.pi))
    A = rng.normal(size=(3, 3)) * 0.01
    cov_t = A @ A.T + np.diag([1e-4, 2e-4, 5e-5])
    xs = models.sample_gaussian(cov_t, rng, size=40_000)
    samples = np.array([[p.x(), p.y(), p.theta()] for p in (x.retract(xi) for xi in xs)])
    d = samples - [x.x(), x.y(), x.theta()]
    d[:, 2] = spatial.wrap_angle(d[:, 2])
    expected = graph.tangent_to_global(cov_t, [x.theta()])
    assert np.allclose(np.cov(d.T), expected, atol=4e-6, rtol=0.03)


@pytest.mark.parametrize("heading", [0.0, 0.3, -2.9, math.pi])
def test_one_pose_converts_as_the_pose_block_of_a_joint(heading):
    # the one-pose path (each step's filtering marginal) against the general block path
    rng = np.random.default_rng(5)
    A = rng.normal(size=(5, 5))
    joint_t = A @ A.T
    one = graph.tangent_to_global(joint_t[:3, :3], [heading])
    np.testing.assert_allclose(
        one, graph.tangent_to_global(joint_t, [heading, None])[:3, :3], rtol=0, atol=1e-15
    )
    assert np.array_equal(one, one.T) or np.allclose(one, one.T, rtol=0, atol=1e-15)


def test_frame_conversion_checks_shapes():
    with pytest.raises(GraphError, match="does not match the variables"):
        graph.tangent_to_global(np.eye(4), [0.0, None])


# ----------------------------------------------------------------------------- factors


@pytest.mark.parametrize("seed", range(5))
def test_relative_position_factor_is_transform_to_with_its_jacobians(seed):
    rng = np.random.default_rng(seed)
    pose = gtsam.Pose2(*rng.normal(size=2) * 3, rng.uniform(-math.pi, math.pi))
    m, z = rng.normal(size=2) * 5, rng.normal(size=2)
    f = graph.relative_position_factor(0, 1, z, np.diag([0.04, 0.09]))
    v = gtsam.Values()
    v.insert(X(0), pose)
    v.insert(L(1), m)
    assert np.allclose(f.unwhitenedError(v), pose.transformTo(m) - z)
    lin = f.linearize(v)  # whitened Jacobians: undo the whitening with the sqrt information
    A, b = lin.jacobian()
    W = np.diag([1 / 0.2, 1 / 0.3])
    H_x = np.linalg.solve(W, A[:, :3])
    H_m = np.linalg.solve(W, A[:, 3:])

    def err_pose(xi):
        return pose.retract(xi).transformTo(m) - z

    assert np.allclose(H_x, central_difference(err_pose, np.zeros(3)), atol=1e-6)
    assert np.allclose(H_m, central_difference(lambda q: pose.transformTo(q) - z, m), atol=1e-6)


def test_graph_structure_counts_factors_by_kind():
    for sensor, kind in (
        ("relative-position", gtsam.CustomFactor),
        ("range-bearing", gtsam.BearingRangeFactor2D),
    ):
        data = datasets.simulate("loop", sensor=sensor)
        g, v = graph.build(data)
        kinds = [type(g.at(i)) for i in range(g.size())]
        assert kinds.count(gtsam.PriorFactorPose2) == 1
        assert kinds.count(gtsam.BetweenFactorPose2) == data.num_steps
        assert kinds.count(kind) == data.num_measurements
        assert v.size() == data.num_poses + data.num_landmarks
    vp = datasets.load("victoria-park")
    g, v = graph.build(vp, steps=500)
    assert g.size() == 1 + 500 + int(np.sum(vp.measurement_step <= 500))


def test_replayed_association_drops_unused_measurements():
    data = datasets.simulate("loop", known_association=False)
    with pytest.raises(GraphError, match="pass association="):
        graph.build(data)
    ids = np.array(data.truth.association)
    ids[::7] = -1  # as if the EKF had rejected every seventh sighting
    g, _ = graph.build(data, association=ids)
    assert g.size() == 1 + data.num_steps + int(np.sum(ids >= 0))


# ------------------------------------------------------------------------- exactness


def _rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(a)


@pytest.mark.parametrize("sensor", models.PLACING_SENSORS)  # range-only: see test_range_only
def test_exactness_ekf_equals_the_smoothers_on_noise_free_data(sensor):
    # Started at the truth on noise-free data, every linearization point coincides: the EKF's
    # joint over (last pose, landmarks) is the smoother's marginal, and the EKF's pose
    # covariance at every step is iSAM2's filtering marginal (DESIGN.md).
    from dbnslam import ekf  # the test, not the graph package, sees both estimators

    data = datasets.simulate("loop", sensor=sensor, noise=False, prior_sigma=(0.05, 0.03, 0.02))
    assert np.all(np.diag(data.prior_cov) > 0)
    filt = ekf.run(data, joint_every=25)
    batch = graph.smooth(data, "batch")
    assert _rel(filt.final.cov, batch.final.reordered(filt.landmark_ids).cov) <= 1e-8
    inc = graph.smooth(data, "isam2", joint_every=25)
    for k in range(data.num_poses):
        assert _rel(filt.pose_cov[k], inc.filter_cov[k]) <= 1e-8, f"step {k}"
    for k, joint in filt.joints.items():
        assert _rel(joint.cov, inc.joints[k].reordered(joint.landmark_ids).cov) <= 1e-8
    lag = graph.smooth(data, "fixed-lag", params=graph.FixedLagParams(lag=10))
    assert max(_rel(filt.pose_cov[k], lag.filter_cov[k]) for k in range(data.num_poses)) <= 1e-8


def test_zero_prior_covariance_is_a_hard_anchor():
    data = datasets.load("victoria-park").prefix(300)
    result = graph.smooth(data, "batch")
    assert np.allclose(result.pose_cov[0], 0.0, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(result.final.cov) > -1e-9)


# ------------------------------------------------------------------------------ solvers


@pytest.mark.slow
def test_batch_errors_are_consistent_with_its_marginals():
    # average NEES of the final pose and landmarks over seeds inside the chi-square band
    nees = []
    for seed in range(30):
        data = datasets.simulate("loop", seed=seed, odometry_sigma=(0.02, 0.01, 0.005))
        result = graph.smooth(data, "batch", pose_marginals=False)
        truth = np.concatenate(
            [data.truth.poses[-1]] + [data.truth.landmark(j) for j in result.landmark_ids]
        )
        e = truth - result.final.mean
        e[2] = spatial.wrap_angle(e[2])
        nees.append(e @ np.linalg.solve(result.final.cov, e))
    dof = len(e)
    lo, hi = stats.chi2.ppf([0.005, 0.995], dof * len(nees)) / len(nees)
    assert lo < np.mean(nees) < hi
    assert result.iterations >= 1 and result.error > 0


def test_isam2_and_batch_agree_on_noisy_data_and_report_gtsam_objects():
    data = datasets.simulate("loop", seed=3)
    batch = graph.smooth(data, "batch")
    inc = graph.smooth(data, "isam2")
    assert np.allclose(batch.final.mean, inc.final.mean, atol=5e-3)
    assert {"graph", "values", "marginals"} <= set(batch.gtsam)
    assert isinstance(inc.gtsam["isam2"], gtsam.ISAM2)
    assert len(inc.to_frame(filtered=True)) == data.num_poses
    assert len(batch.landmarks_frame()) == 24
    with pytest.raises(ValueError, match="no per-step filtering"):
        batch.to_frame(filtered=True)


def test_fixed_lag_keeps_every_landmark():
    data = datasets.simulate("loop", seed=1)
    result = graph.smooth(data, "fixed-lag", params=graph.FixedLagParams(lag=5))
    assert len(result.landmark_ids) == 24
    assert np.isnan(result.pose_cov[0]).all() and np.isfinite(result.pose_cov[-1]).all()
    assert np.all(np.isfinite(result.pose_mean))  # each pose recorded as it left the window


# ------------------------------------------------------------------------------- errors


def test_a_variable_no_factor_constrains_is_named():
    data = datasets.load("dissertation")
    g, v = graph.build(data)
    v.insert(L(99), np.zeros(2))
    with pytest.raises(GraphError, match=r"variable L\(99\) is constrained by no factor"):
        graph.check_determined(g, v)


def test_an_unresolvable_landmark_is_named():
    # landmarks seen once, by range alone (an uninformative bearing): a 2-D point cannot be
    # resolved from one range, GTSAM's elimination fails near it, and the error names it
    data = datasets.simulate("dissertation", sensor="range-bearing", noise=False)
    R = np.array(data.measurement_cov[:2])
    R[:, 0, 0] = 1e12  # bearing variance, rad^2
    bad = replace(
        data,
        measurement_step=data.measurement_step[:2],
        measurement_value=data.measurement_value[:2],
        measurement_cov=R,
        measurement_landmark=data.measurement_landmark[:2],
        truth=None,
    )
    with pytest.raises(GraphError, match=r"under-determined near L\(1\)"):
        graph.smooth(bad, "batch")


def test_bad_method_is_named():
    with pytest.raises(GraphError, match="unknown method 'ukf'"):
        graph.smooth(datasets.load("dissertation"), "ukf")


# ------------------------------------------------- Levenberg-Marquardt driven from Python


def _gtsam_lm(factor_graph, values, max_iterations=100):
    # GTSAM's own optimizer with the toolkit's stopping rule (graph.BatchParams)
    params = graph.BatchParams(max_iterations=max_iterations).gtsam()
    optimizer = gtsam.LevenbergMarquardtOptimizer(factor_graph, values, params)
    return optimizer.optimize(), optimizer.iterations()


def _max_difference(a: gtsam.Values, b: gtsam.Values) -> float:
    worst = 0.0
    for key in b.keys():
        if gtsam.Symbol(key).chr() == ord("x"):
            pa, pb = a.atPose2(key), b.atPose2(key)
            d = np.abs(np.r_[pa.translation() - pb.translation(), pa.theta() - pb.theta()])
        else:
            d = np.abs(a.atPoint2(key) - b.atPoint2(key))
        worst = max(worst, float(d.max()))
    return worst


@pytest.mark.parametrize(
    ("name", "start"),
    [
        ("dissertation", "dead reckoning"),
        ("loop", "dead reckoning"),
        ("loop", "ekf"),
        ("esde-range-bearing", "dead reckoning"),
        ("victoria-park-1k", "ekf"),
    ],
)
@pytest.mark.slow
def test_python_driven_levenberg_marquardt_reaches_gtsams_optimum(name, start):
    if name == "esde-range-bearing":
        data = datasets.simulate("esde", sensor="range-bearing", seed=3)
    else:
        data = datasets.load(name)
    initial = None
    if start == "ekf":
        r = ekf.run(data)
        initial = (r.pose_mean, dict(zip(r.landmark_ids.tolist(), r.landmark_mean, strict=True)))
    graph_, values = graph.build(data, initial=initial)
    ours = graph.levenberg_marquardt(graph_, values, graph.BatchParams().gtsam())
    theirs, iterations = _gtsam_lm(graph_, values)
    assert ours.error == pytest.approx(graph_.error(theirs), rel=1e-9)
    assert ours.iterations == iterations
    assert _max_difference(ours.values, theirs) < 1e-9


def test_python_driven_levenberg_marquardt_respects_max_iterations_and_params():
    data = datasets.load("loop")
    graph_, values = graph.build(data)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(1)
    ours = graph.levenberg_marquardt(graph_, values, params)
    theirs, iterations = _gtsam_lm(graph_, values, max_iterations=1)
    assert ours.iterations == iterations == 1
    assert ours.error == pytest.approx(graph_.error(theirs), rel=1e-12)
    params.setDiagonalDamping(True)
    with pytest.raises(ValueError, match="only GTSAM's default damping"):
        graph.levenberg_marquardt(graph_, values, params)


def test_batch_smoother_result_is_gtsams_optimum_with_the_same_marginal():
    data = datasets.load("victoria-park-1k")
    r = ekf.run(data)
    initial = (r.pose_mean, dict(zip(r.landmark_ids.tolist(), r.landmark_mean, strict=True)))
    batch = graph.smooth(data, "batch", initial=initial, pose_marginals=False)
    graph_, values = graph.build(data, initial=initial)
    theirs, _ = _gtsam_lm(graph_, values)
    assert batch.error == pytest.approx(graph_.error(theirs), rel=1e-9)
    marginals = gtsam.Marginals(graph_, theirs)
    keys = gtsam.KeyVector([graph.X(data.num_steps)] + [graph.L(j) for j in batch.landmark_ids])
    pose = theirs.atPose2(graph.X(data.num_steps))
    cov = graph.tangent_to_global(
        marginals.jointMarginalCovariance(keys).fullMatrix(),
        [pose.theta()] + [None] * len(batch.landmark_ids),
    )
    # the two optima agree to about 1e-7 m (both stop where the error changes by less than a
    # relative 1e-9, along slightly different round-off paths), and a marginal is smooth in its
    # linearization point: changes of the same relative order, far below 1e-6 of its norm
    assert _max_difference(batch.gtsam["values"], theirs) < 1e-6
    assert np.linalg.norm(batch.final.cov - cov) <= 1e-6 * np.linalg.norm(cov)


def test_batched_sightings_linearize_as_gtsam_linearizes_the_custom_factors():
    from dbnslam.graph.sightings import RelativePositionSightings

    data = datasets.load("loop")
    graph_, values = graph.build(data)  # dead reckoning: far from the optimum, large residuals
    custom = gtsam.NonlinearFactorGraph()
    for i in range(graph_.size()):
        if isinstance(graph_.at(i), gtsam.CustomFactor):
            custom.add(graph_.at(i))
    sightings = RelativePositionSightings(
        data.measurement_step,
        data.measurement_landmark,
        data.measurement_value,
        data.measurement_cov,
    )
    assert len(sightings) == custom.size() == data.num_measurements
    assert sightings.error(values) == pytest.approx(custom.error(values), rel=1e-12)
    ordering = gtsam.Ordering.ColamdNonlinearFactorGraph(graph_)
    ours = sightings.linearize(values).augmentedHessian(ordering)
    theirs = custom.linearize(values).augmentedHessian(ordering)
    assert np.allclose(ours, theirs, rtol=1e-12, atol=1e-9 * np.abs(theirs).max())


def test_batch_with_batched_sightings_reaches_gtsams_optimum_on_victoria_park_1k():
    data = datasets.load("victoria-park-1k")
    r = ekf.run(data)
    initial = (r.pose_mean, dict(zip(r.landmark_ids.tolist(), r.landmark_mean, strict=True)))
    batch = graph.smooth(data, "batch", initial=initial, pose_marginals=False)
    graph_, values = graph.build(data, initial=initial)
    theirs, iterations = _gtsam_lm(graph_, values)
    assert batch.iterations == iterations
    assert batch.error == pytest.approx(graph_.error(theirs), rel=1e-9)
    assert _max_difference(batch.gtsam["values"], theirs) < 1e-6


def test_smoother_options_are_typed_and_checked_once():
    import importlib

    from dbnslam.errors import InvalidArgument

    data = datasets.load("dissertation")
    a = graph.smooth(data, "fixed-lag", params=graph.FixedLagParams(lag=1))
    b = graph.smooth(data, "fixed-lag")  # the default lag (50) holds this whole run
    assert not np.allclose(a.pose_cov, b.pose_cov)  # the lag is used, not ignored
    for bad, message in (
        (lambda: graph.FixedLagParams(lag=-1), "lag must be a positive number"),
        (lambda: graph.ISAM2Params(relinearize_skip=0), "relinearize_skip must be a positive"),
        (lambda: graph.BatchParams(max_iterations=2.5), "max_iterations must be a positive int"),
        (lambda: graph.smooth(data, "batch", params=graph.ISAM2Params()), "must be BatchParams"),
        # a FixedLagParams is an ISAM2Params, but its lag would not apply to iSAM2
        (lambda: graph.smooth(data, "isam2", params=graph.FixedLagParams()), "must be ISAM2Par"),
        # options are never keywords of smooth, and one that does not apply is named
        (lambda: graph.smooth(data, "batch", lag=5), r"\['lag'\] do not apply to 'batch'"),
        (lambda: graph.smooth(data, "isam2", relinearize_skip=3), r"params=ISAM2Params\(relin"),
    ):
        with pytest.raises(InvalidArgument, match=message):
            bad()
    module = importlib.import_module("dbnslam.graph.smooth")
    calls = []
    original = module.measurement_landmarks

    def counted(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    module.measurement_landmarks = counted
    try:
        for method in ("batch", "isam2", "fixed-lag"):
            calls.clear()
            graph.smooth(data, method, steps=2)
            assert len(calls) == 1, method
    finally:
        module.measurement_landmarks = original


@pytest.mark.slow
def test_the_batch_optimum_test_counts_residuals_minus_variables_and_holds_in_monte_carlo():
    # by hand: 3 per odometry step + 2 per sighting + 3 for the prior, minus 3 per pose and 2
    # per landmark
    data = datasets.simulate("loop", seed=0)
    result = graph.smooth(data, "batch", pose_marginals=False)
    dof = 3 * data.num_steps + 2 * data.num_measurements + 3
    dof -= 3 * data.num_poses + 2 * data.num_landmarks
    assert result.dof == dof
    # with the simulator's own noise model, 2 x error is chi-square(dof): the mean over 20
    # seeds stays in the band of the mean of 20 such draws
    values = [
        2 * graph.smooth(datasets.simulate("loop", seed=s), "batch", pose_marginals=False).error
        for s in range(20)
    ]
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], 20 * dof) / 20
    assert lo < np.mean(values) < hi
    # a noise model claimed twice too large halves the statistic: "too large"
    loose = replace(
        data, measurement_cov=4 * data.measurement_cov, odometry_cov=4 * data.odometry_cov
    )
    assert graph.smooth(loose, "batch", pose_marginals=False).optimum_test()["verdict"] == (
        "noise model too large"
    )
    with pytest.raises(GraphError, match="optimum_test needs a batch result"):
        graph.smooth(data, "isam2", pose_marginals=False).optimum_test()


def test_sightings_with_one_covariance_share_one_noise_model_of_that_covariance():
    from dbnslam.graph.factors import noise_model

    R = np.array([[0.04, 0.01], [0.01, 0.09]])
    first = noise_model(R, "a", validated=True)
    assert noise_model(R.copy(), "b") is first  # the same bytes: GTSAM's model, once
    np.testing.assert_allclose(first.covariance(), R, rtol=1e-12)
    other = noise_model(R * 2.0, "c")
    assert other is not first
    np.testing.assert_allclose(other.covariance(), 2.0 * R, rtol=1e-12)
    with pytest.raises(InvalidArgument):  # a matrix never seen is still checked
        noise_model(np.array([[0.04, 0.05], [0.05, 0.04]]), "d")
