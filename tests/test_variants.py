"""The EKF variants that differ only in their linearization points (ideal, FEJ) or iterate the
update (IEKF): the smoother's marginal on noise-free data, their defining formulas, and the
published direction of their consistency."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import central_difference, esde_inconsistency_runs, mean_pose_nees
from scipy import optimize

from dbnslam import compare, datasets, ekf, graph, models
from dbnslam.ekf.linearization import _motion_from_positions
from dbnslam.errors import EKFOptionError

VARIANTS = {
    "ideal": ekf.EKFOptions(linearization="truth"),
    "fej": ekf.EKFOptions(linearization="first-estimates"),
    "oc": ekf.EKFOptions(linearization="observability-constrained"),
    "iekf": ekf.EKFOptions(update="iterated", iterations=5),
}


def _rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(a)


@pytest.mark.parametrize("sensor", models.PLACING_SENSORS)
@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.slow
def test_on_noise_free_data_every_variant_is_the_smoother(variant, sensor):
    # started at the truth, truth = estimate = first estimates: the linearization points of
    # every variant coincide with the smoother's, so the exactness of DESIGN.md extends
    data = datasets.simulate("loop", sensor=sensor, noise=False, prior_sigma=(0.05, 0.03, 0.02))
    filt = ekf.run(data, VARIANTS[variant], joint_every=25)
    batch = graph.smooth(data, "batch")
    assert _rel(filt.final.cov, batch.final.reordered(filt.landmark_ids).cov) <= 1e-8
    inc = graph.smooth(data, "isam2")
    for k in range(data.num_poses):
        assert _rel(filt.pose_cov[k], inc.filter_cov[k]) <= 1e-8, f"step {k}"


def test_the_fej_motion_jacobian_is_the_compounding_jacobian_written_with_positions():
    # Huang et al. (2010) eq. 42: grad1(+) = [[I, J (p_k - p_{k-1})], [0, 1]]
    rng = np.random.default_rng(1)
    for _ in range(20):
        x, u = rng.normal(size=3), rng.normal(size=3)
        F = _motion_from_positions(x, models.motion_mean(x, u))
        assert np.allclose(F, central_difference(lambda v, u=u: models.motion_mean(v, u), x, (2,)))


def test_the_oc_projection_makes_the_measurement_jacobian_blind_to_the_unobservable_motions():
    # H N = 0 after the projection: a global translation or rotation of robot and landmark
    # (the columns of N) changes no predicted measurement; and a Jacobian that already
    # satisfies it (evaluated where N is) is left alone
    state = ekf.EKFState(np.array([1.0, 2.0, 0.4]), np.eye(3) * 0.01)
    ekf.initialize(state, models.RelativePositionSensor(), [3.0, 1.0], np.eye(2) * 0.01, 7)
    lin_points = np.array([0.8, 2.3]), np.array([4.4, 3.9])  # elsewhere than the estimate
    J = np.array([[0.0, -1.0], [1.0, 0.0]])
    N = np.zeros((1, 5, 3))
    N[0, :2, :2], N[0, 2, 2], N[0, 3:, :2] = np.eye(2), 1.0, np.eye(2)
    N[0, :2, 2], N[0, 3:, 2] = J @ lin_points[0], J @ lin_points[1]
    for sensor in (models.RelativePositionSensor(), models.RangeBearingSensor()):
        _, _, H = ekf.stages.measurement_jacobian(state, sensor, [7], nullspace=N)
        assert np.abs(H @ N[0]).max() < 1e-12
        _, _, plain = ekf.stages.measurement_jacobian(state, sensor, [7])
        here = N.copy()
        here[0, :2, 2], here[0, 3:, 2] = J @ state.mean[:2], J @ state.mean[3:5]
        _, _, same = ekf.stages.measurement_jacobian(state, sensor, [7], nullspace=here)
        assert np.allclose(same, plain, atol=1e-12)


def test_the_iterated_update_is_the_map_of_one_measurement():
    # one update of a pose and a landmark: the IEKF's mean is the minimizer of
    # |x - x0|^2_P + |z - h(x)|^2_R (Bell & Cathey 1993), found here by scipy instead
    sensor = models.RangeBearingSensor()
    x0 = np.array([0.0, 0.0, 0.3, 4.0, 1.0])
    P = np.diag([0.3, 0.2, 0.15, 0.5, 0.4]) ** 2
    z, R = np.array([0.6, 3.2]), np.diag([0.01, 0.05]) ** 2

    def run(iterations):
        state = ekf.EKFState(x0[:3], P[:3, :3])
        ekf.initialize(state, models.RelativePositionSensor(), [4.0, 1.0], np.eye(2), 0)
        state.cov[:] = P
        state.mean[:] = x0
        ekf.stages._update(state, sensor, z[None], R[None], [0], "cholesky", None, iterations)
        return state.mean.copy()

    def cost(x):
        e = sensor.residual(z, sensor.predict(x[:3], x[3:]))
        d = x - x0
        return d @ np.linalg.solve(P, d) + e @ np.linalg.solve(R, e)

    best = optimize.minimize(cost, x0, method="BFGS", options={"gtol": 1e-12}).x
    assert np.allclose(run(30), best, atol=1e-6)
    assert not np.allclose(run(1), best, atol=1e-3)  # the single update stops short


@pytest.mark.slow
def test_published_direction_ideal_and_fej_are_less_over_confident():
    # Huang, Mourikis & Roumeliotis (IJRR 2010): on the same runs the ideal and FEJ EKFs'
    # average pose NEES is below the standard EKF's, which is over-confident
    data = esde_inconsistency_runs(12)

    def anees(**options):
        return float(mean_pose_nees(data, ekf.EKFOptions(**options)).mean())

    standard = anees()
    assert anees(linearization="truth") < standard
    assert anees(linearization="first-estimates") < standard
    assert anees(linearization="observability-constrained") < standard


def test_bad_variant_options_are_named():
    vp = datasets.load("victoria-park").prefix(20)
    with pytest.raises(
        EKFOptionError, match="'truth' .* needs ground truth; dataset 'victoria-park'"
    ):
        ekf.run(vp, ekf.VARIANTS["ideal-ekf"])
    loop = datasets.load("loop")
    with pytest.raises(EKFOptionError, match="unknown linearization 'best'"):
        ekf.EKFOptions(linearization="best")
    with pytest.raises(EKFOptionError, match="iterations must be a whole number >= 1, got 0"):
        ekf.EKFOptions(update="iterated", iterations=0)
    with pytest.raises(EKFOptionError, match="needs propagation='first-order'"):
        ekf.EKFOptions(linearization="first-estimates", propagation="unscented")
    # an option of one update form is refused with another, never ignored
    with pytest.raises(EKFOptionError, match="iterations applies to update='iterated' only"):
        ekf.EKFOptions(iterations=3)
    with pytest.raises(EKFOptionError, match="needs propagation='first-order' and update="):
        ekf.EKFOptions(linearization="first-estimates", update="iterated")
    with pytest.raises(EKFOptionError, match="covariance_form='joseph' does not apply"):
        ekf.EKFOptions(propagation="unscented", update="unscented", covariance_form="joseph")
    with pytest.raises(EKFOptionError, match="filter options go in an EKFOptions"):
        ekf.run(loop, linearization="truth")
    with pytest.raises(EKFOptionError, match="must be an ekf.EKFOptions, not dict"):
        ekf.run(loop, {"linearization": "truth"})


@pytest.mark.slow
def test_variants_by_name_in_compare_monte_carlo_and_the_command_line(tmp_path, capsys):
    from dbnslam import cli

    data = datasets.simulate("loop", seed=2)
    names = ("ekf", "ideal-ekf", "fej-ekf", "oc-ekf", "iekf", "isam2")
    cmp = compare.compare(data, names)
    # batch joins the comparison as the verdicts' reference (every final joint is judged by it)
    assert list(cmp.summary.index) == [*names, "batch"]
    for name, options in (("ideal-ekf", "truth"), ("fej-ekf", "first-estimates")):
        direct = ekf.run(data, ekf.EKFOptions(linearization=options))
        np.testing.assert_array_equal(cmp.estimates[name].pose_mean, direct.pose_mean)
    np.testing.assert_array_equal(
        cmp.estimates["iekf"].pose_mean,
        ekf.run(data, ekf.EKFOptions(update="iterated", iterations=10)).pose_mean,
    )
    mc = compare.monte_carlo("loop", runs=2, seed=0, estimators=("fej-ekf", "ideal-ekf"))
    assert set(mc.nees) == {"fej-ekf", "ideal-ekf"}
    out = tmp_path / "r"
    assert cli.main(["compare", "--estimators", "ekf", "fej-ekf", "--out", str(out)]) == 0
    assert "fej-ekf" in (out / "summary.csv").read_text()
    assert cli.main(["compare", "--dataset", "victoria-park-1k", "--estimators", "ideal-ekf"]) == 1
    assert "needs ground truth" in capsys.readouterr().err


@pytest.mark.slow
def test_monte_carlo_credibility_ranks_the_standard_ekf_over_confident():
    # Li & Zhao's inclination: positive = over-confident; the ideal EKF is less so (Huang et
    # al. 2010), on the README's esde range-bearing preset
    preset = {
        "sensor": "range-bearing",
        "measurement_sigma": (0.087, 0.05),
        "odometry_sigma": (0.025, 0.01, 0.087),
    }
    mc = compare.monte_carlo("esde", runs=8, seed=3, estimators=("ekf", "ideal-ekf"), **preset)
    table = mc.credibility()
    assert list(table.columns) == [
        "runs",
        "runs_used",
        "anees",
        "anees_lo",
        "anees_hi",
        "frac_outside",
        "nci",
        "inclination",
        "pos_rmse",
        "heading_rmse",
        "runtime_s",
        "failed_runs",
    ]
    assert table.loc["ekf", "inclination"] > table.loc["ideal-ekf", "inclination"]
    assert table.loc["ekf", "anees"] == pytest.approx(np.nanmean(mc.nees["ekf"][:, 1:]))


def test_the_unscented_update_is_the_ekfs_on_a_measurement_linear_in_the_state():
    # the UKF cannot equal the smoother on noise-free data (a sigma-point mean of a nonlinear h
    # is not h of the mean); what it guarantees: with the heading known exactly, the
    # relative-position measurement is linear in (robot position, landmarks), and the
    # unscented update is then exactly the EKF's, O(n^2) cross-covariances included
    rng = np.random.default_rng(2)
    sensor = models.RelativePositionSensor()

    def state():
        s = ekf.EKFState(np.array([0.5, -0.2, 0.7]), np.diag([0.04, 0.03, 0.0]))
        for j, m in enumerate(([3.0, 1.0], [2.0, -2.0], [-1.0, 4.0])):
            ekf.initialize(s, sensor, sensor.predict(s.mean[:3], m), 0.05 * np.eye(2), j)
        return s

    a, b = state(), state()
    assert np.allclose(a.cov[2], 0.0)  # heading exactly known, uncorrelated
    z = sensor.predict(a.mean[:3], a.mean[3:5]) + rng.normal(scale=0.1, size=2)
    R = np.array([0.01 * np.eye(2)])
    ekf.stages._update(a, sensor, z[None], R, [0], "cholesky")
    ekf.unscented.unscented_update(b, sensor, z[None], R, [0])
    assert np.allclose(a.mean, b.mean, atol=1e-12)
    assert np.allclose(a.cov, b.cov, atol=1e-12)


def test_ukf_options_are_checked():
    loop = datasets.load("loop")
    with pytest.raises(EKFOptionError, match="update='unscented' needs propagation='unscented'"):
        ekf.EKFOptions(update="unscented")
    ukf = compare.compare(loop, ("ukf",)).estimates["ukf"]
    direct = ekf.run(loop, ekf.EKFOptions(propagation="unscented", update="unscented"))
    np.testing.assert_array_equal(ukf.pose_mean, direct.pose_mean)
