"""Verdicts a user can act on: per-step covariance against the smoother without truth, the
aligned ATE, the single-run joint NEES, and the verdict column with its false-alarm rate."""

from __future__ import annotations

import numpy as np
import pytest

from dbnslam import compare, datasets, ekf


@pytest.fixture(scope="module")
def vp1k_files(tmp_path_factory):
    """victoria-park-1k (no truth): the EKF's estimate and the same with every covariance
    scaled by 0.3, as CSV files (no joint, no NIS: the pose rows only)."""
    data = datasets.load("victoria-park-1k")
    folder = tmp_path_factory.mktemp("vp1k")
    honest = ekf.run(data, progress=False).estimate()
    honest.save(folder / "honest.csv")
    honest.scaled(0.3).save(folder / "scaled.csv")
    return data, folder


def test_an_over_confident_csv_estimate_stands_out_without_truth(vp1k_files):
    data, folder = vp1k_files
    cmp = compare.compare(
        data,
        ("isam2",),
        external={"honest": str(folder / "honest.csv"), "scaled": str(folder / "scaled.csv")},
        reference_gap_steps=0,
    )
    s = cmp.summary
    # every per-step eigenvalue of P_ref^-1 P scales by exactly 0.3 (theory)
    for column in (
        "step_cov_ratio_min",
        "step_cov_ratio_max",
        "step_cov_ratio_median_lo",
        "step_cov_ratio_median_hi",
    ):
        assert s.loc["scaled", column] == pytest.approx(0.3 * s.loc["honest", column], rel=1e-9)
    assert s.loc["scaled", "step_cov_ratio_median_hi"] < 0.5  # over-confident in every direction
    assert s.loc["honest", "step_cov_ratio_median_hi"] > 0.8
    # the per-step KL, by the textbook formula at one step (independent of the toolkit's)
    ps = cmp.per_step
    k = 500
    mine = ps[(ps.estimator == "scaled") & (ps.step == k)].iloc[0]
    ref = cmp.estimates["isam2"]
    P = cmp.estimates["scaled"].pose_cov[k]
    P_ref, d = ref.pose_cov[k], ref.pose_mean[k] - cmp.estimates["scaled"].pose_mean[k]
    d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
    Pi = np.linalg.inv(P_ref)
    kl = 0.5 * (np.trace(Pi @ P) + d @ Pi @ d - 3 + np.log(np.linalg.det(P_ref) / np.linalg.det(P)))
    assert mine["ref_kl"] == pytest.approx(kl, rel=1e-9)
    assert s.loc["scaled", "step_kl_median"] > 2 * s.loc["honest", "step_kl_median"]


def kabsch_2d(ref_xy, est_xy):
    """The rotation and translation that best map est onto ref (least squares), by SVD."""
    a, b = ref_xy - ref_xy.mean(0), est_xy - est_xy.mean(0)
    U, _, Vt = np.linalg.svd(b.T @ a)
    R = (U @ Vt).T
    if np.linalg.det(R) < 0:
        Vt[-1] *= -1
        R = (U @ Vt).T
    return R, ref_xy.mean(0) - est_xy.mean(0) @ R.T


def test_aligned_ate_and_heading_rmse():
    data = datasets.load("loop")
    cmp = compare.compare(data, ("ekf",), progress=False)
    est, truth = cmp.estimates["ekf"], data.truth.poses
    R, t = kabsch_2d(truth[:, :2], est.pose_mean[:, :2])
    aligned = est.pose_mean[:, :2] @ R.T + t
    rmse = np.sqrt(np.mean(np.sum((truth[:, :2] - aligned) ** 2, axis=1)))
    assert cmp.summary.loc["ekf", "ate_rmse_aligned"] == pytest.approx(rmse, rel=1e-9)
    assert cmp.summary.loc["ekf", "ate_rmse_aligned"] <= cmp.summary.loc["ekf", "ate_rmse"]
    dth = (truth[:, 2] - est.pose_mean[:, 2] + np.pi) % (2 * np.pi) - np.pi
    assert cmp.summary.loc["ekf", "heading_rmse"] == pytest.approx(np.sqrt(np.mean(dth**2)))


QUIET = {"odometry_sigma": (0.01, 0.005, 0.002), "measurement_sigma": (0.05, 0.05)}


def test_the_single_run_verdict_keeps_its_false_alarm_rate_on_consistent_runs():
    """200 runs of a short low-noise loop, where the EKF is consistent (its linearization
    errors are negligible): the verdict calls at most SINGLE_RUN_RATE of them inconsistent
    (binomial bound at 0.1 %); the same estimate claiming 0.3 x its covariance is caught."""
    from scipy import stats

    from dbnslam.compare.verdict import SINGLE_RUN_RATE

    alarms, caught, runs = 0, 0, 200
    for seed in range(runs):
        data = datasets.simulate("loop", seed=seed, steps=40, **QUIET)
        est = ekf.run(data, progress=False).estimate()
        cmp = compare.compare(
            data,
            ("isam2",),  # the per-step reference: its threshold's false alarms are counted too
            external={"ekf": est, "x0.3": est.scaled(0.3)},
            reference_gap_steps=0,
        )
        alarms += cmp.summary.loc["ekf", "verdict"] != "consistent"
        caught += cmp.summary.loc["x0.3", "verdict"] == "over-confident"
    assert alarms <= stats.binom.isf(1e-3, runs, SINGLE_RUN_RATE)
    assert caught >= 0.95 * runs


def test_monte_carlo_verdict_and_the_nci_a_credible_estimator_scores():
    from dbnslam.compare.verdict import nci_under_consistency

    mc = compare.monte_carlo("loop", runs=10, estimators=("ekf",), executor="serial", **QUIET)
    v = mc.verdicts()
    assert v.loc["ekf", "verdict"] == "consistent"
    # NCI of a consistent estimator over N runs, by its definition on N(0, I) draws: positive
    mean, high = nci_under_consistency(10)
    assert 1.0 < mean < high
    assert v.loc["ekf", "nci_consistent"] == mean


@pytest.mark.parametrize("world", ["loop", pytest.param("esde", marks=pytest.mark.slow)])
def test_a_correct_filter_passes_and_its_wrong_copies_fail(world):
    """A user's dense EKF (tests/dense_filters.py) passes the single-run verdict, the Monte
    Carlo verdict and the same-DBN check; the copy without the robot-landmark cross-covariance
    fails all three; the copy adding the odometry noise unrotated fails the same-DBN check."""
    from dense_filters import correct, no_cross, unrotated_q

    filters = {"correct": correct, "no-cross": no_cross, "unrotated-q": unrotated_q}
    data = datasets.simulate(world, seed=0)
    cmp = compare.compare(data, ("isam2",), external=filters, reference_gap_steps=0)
    mc = compare.monte_carlo(world, runs=10, estimators=(), external=filters, executor="serial")
    checks = {name: compare.model_check(f, world, name=name) for name, f in filters.items()}
    single, monte = cmp.summary["verdict"], mc.verdicts()["verdict"]
    assert single["correct"] == monte["correct"] == "consistent"
    assert checks["correct"].verdict == "same model"
    assert single["no-cross"] == monte["no-cross"] == "over-confident"
    assert checks["no-cross"].verdict == "model differs"
    assert checks["unrotated-q"].verdict == "model differs"


@pytest.mark.parametrize(
    "variant", ["ekf", "ideal-ekf", "fej-ekf", "oc-ekf", "iekf", "invariant-ekf"]
)
def test_the_variants_that_claim_exactness_pass_the_same_dbn_check(variant):
    check = compare.model_check(
        lambda d: ekf.run(d, ekf.VARIANTS[variant], progress=False).estimate(), "loop"
    )
    assert check.verdict == "same model", check.reason
    assert check.table["kl"].abs().max() < 1e-9  # exact arithmetic, measured about 1e-14


def test_the_check_command_exits_1_when_the_model_differs(capsys):
    from dbnslam import cli

    assert cli.main(["check", "--estimate", "mine=dense_filters:correct"]) == 0
    assert "mine on the noise-free loop: same model" in capsys.readouterr().out
    assert cli.main(["check", "--estimate", "mine=dense_filters:no_cross"]) == 1
    assert "model differs (per step at step" in capsys.readouterr().out
    assert cli.main(["check", "--estimate", "mine=dense_filters:correct", "--world", "x"]) == 1
    assert "--world 'x' is not a simulated world" in capsys.readouterr().err


def test_the_whole_trajectory_nees_equals_the_dense_computation():
    """||A delta||^2 from the whitened Jacobian equals delta^T Sigma^-1 delta with Sigma
    GTSAM's dense joint marginal of every pose and landmark (covariance form), to 1e-9."""
    import gtsam

    from dbnslam import graph

    data = datasets.simulate("loop", seed=5)
    cmp = compare.compare(data, ("ekf", "batch"), progress=False, reference_gap_steps=0)
    result = cmp.results["batch"]
    values, marginals = result.gtsam["values"], result.gtsam["marginals"]
    keys = gtsam.KeyVector(list(values.keys()))
    sigma = marginals.jointMarginalCovariance(keys).fullMatrix()
    truth = gtsam.Values()
    for k, pose in enumerate(data.truth.poses):
        truth.insert(gtsam.symbol("x", k), gtsam.Pose2(*pose))
    for j, xy in zip(data.truth.landmark_ids, data.truth.landmarks, strict=True):
        truth.insert(gtsam.symbol("l", int(j)), gtsam.Point2(*xy))
    local = values.localCoordinates(truth)
    delta = np.concatenate([local.at(key) for key in keys])
    dense = float(delta @ np.linalg.solve(sigma, delta))
    row = cmp.summary.loc["batch"]
    assert row["trajectory_nees"] == pytest.approx(dense, rel=1e-9)
    assert row["trajectory_nees_dof"] == len(delta) == 3 * data.num_poses + 2 * 24
    nees, dof = graph.trajectory_nees(
        result,
        data.truth.poses,
        dict(zip(data.truth.landmark_ids.tolist(), data.truth.landmarks, strict=True)),
    )
    assert (nees, dof) == (row["trajectory_nees"], row["trajectory_nees_dof"])


def test_a_joint_of_the_right_shape_whose_mean_moved_is_not_a_different_model():
    """The same-DBN threshold judges the joint's shape (the covariances' KL, means set equal):
    a filter's final mean differs from the smoother's by linearization, not by model.  Batch's
    own final joint with its landmarks moved by a Mahalanobis distance of 3 has a whole KL of
    4.5 (half of 3^2, by its definition) and a shape KL of 0."""
    from dataclasses import replace

    data = datasets.load("loop")
    batch = compare.compare(data, ("batch",), progress=False).estimates["batch"]
    joint = batch.final
    lm = slice(3, None)
    rng = np.random.default_rng(7)
    step = np.linalg.cholesky(joint.cov[lm, lm]) @ rng.standard_normal(joint.cov.shape[0] - 3)
    full = np.r_[np.zeros(3), step]  # the pose stays: the distance in the whole joint's metric
    step *= 3.0 / np.sqrt(full @ np.linalg.solve(joint.cov, full))
    moved = replace(
        batch,
        name="moved",
        landmark_mean=batch.landmark_mean + step.reshape(-1, 2),
        source=None,
        lines={},
    )
    cmp = compare.compare(data, ("batch",), external={"moved": moved}, progress=False)
    row = cmp.summary.loc["moved"]
    assert row["joint_kl"] == pytest.approx(4.5, rel=1e-6)
    assert abs(row["joint_shape_kl"]) < 1e-9
    assert row["verdict"] != "model differs"
    assert "covariance KL" in row["verdict_reason"]


def test_a_handful_of_poses_is_never_called_consistent_and_coverage_is_said():
    """Issue 38: an estimate of 4 poses of a 41-pose run was 'consistent' on 4 NEES draws, and
    one of every other pose did not say it was judged on half of them."""
    from dataclasses import replace

    data = datasets.simulate("loop", seed=1, steps=40, **QUIET)
    est = ekf.run(data, progress=False).estimate()

    def first(n: int):
        return replace(
            est, pose_ids=est.pose_ids[:n], pose_mean=est.pose_mean[:n],
            pose_cov=est.pose_cov[:n], nis=None, nis_dof=None, final_cov=None, joints={},
            association=None,  # the landmarks (known ids) stay: the landmark NEES test runs
        )  # fmt: skip

    cmp = compare.compare(
        data, ("ekf",), external={"four": first(4), "half": first(21)}, reference_gap_steps=0
    )
    four, half = cmp.summary.loc["four"], cmp.summary.loc["half"]
    assert four["verdict"] == "insufficient data", four["verdict_reason"]
    assert "only 4 poses" in four["verdict_reason"]
    assert "judged on 4 of 41 poses" in four["verdict_reason"]
    assert "judged on 21 of 41 poses" in half["verdict_reason"]
    assert "judged on" not in cmp.summary.loc["ekf", "verdict_reason"]


def test_a_singular_final_joint_is_over_confident_and_its_figure_says_why(tmp_path):
    """Issue 38: a zero final covariance crashed the report's information figure (LinAlgError)
    and the verdict, its joint NEES undefined, said "consistent"."""
    from dataclasses import replace

    data = datasets.simulate("loop", seed=1, steps=40, **QUIET)
    est = ekf.run(data, progress=False).estimate("zero")
    zero = replace(est, final_cov=np.zeros_like(est.final_cov), joints={})
    cmp = compare.compare(data, ("ekf",), external={"zero": zero}, reference_gap_steps=0)
    row = cmp.summary.loc["zero"]
    assert row["verdict"] == "over-confident" and "singular" in row["verdict_reason"]
    assert cmp.summary.loc["ekf", "verdict"] == "consistent"
    figs = cmp.figures()
    try:
        texts = [t.get_text() for ax in figs["information"].axes for t in ax.texts]
        assert any("zero: no information to draw" in t and "singular" in t for t in texts)
    finally:
        import matplotlib.pyplot as plt

        for f in figs.values():
            plt.close(f)
