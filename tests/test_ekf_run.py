"""Whole EKF runs: an independent dense EKF, noise-free runs, real data, association, NEES."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import stats
from textbook_ekf import run_textbook  # the independent dense implementation (tests/)

from dbnslam import datasets, ekf, models, spatial
from dbnslam.errors import EKFError


def _healthy(joint, what=""):
    P = joint.cov
    assert np.array_equal(P, P.T), f"{what}: not symmetric"
    w = np.linalg.eigvalsh(P)
    assert w[0] >= -1e-9 * np.trace(P), f"{what}: smallest eigenvalue {w[0]}"


@pytest.mark.parametrize("sensor", models.PLACING_SENSORS)
@pytest.mark.parametrize("world", ["dissertation", "loop", "esde"])
def test_agrees_with_an_independent_dense_textbook_ekf(world, sensor):
    data = datasets.simulate(world, sensor=sensor, seed=11)
    poses, x, P, ids = run_textbook(data)
    result = ekf.run(data)
    assert np.array_equal(result.landmark_ids, ids)
    assert np.allclose(result.pose_mean, poses, atol=1e-9)
    assert np.allclose(result.final.mean, x, atol=1e-9)
    assert np.linalg.norm(result.final.cov - P) <= 1e-9 * np.linalg.norm(P)


@pytest.mark.parametrize("sensor", models.PLACING_SENSORS)
def test_noise_free_at_truth_the_mean_never_moves(sensor):
    data = datasets.simulate("loop", sensor=sensor, noise=False)
    result = ekf.run(data, joint_every=10)
    assert np.allclose(result.pose_mean, data.truth.poses, atol=1e-9)
    truth = np.array([data.truth.landmark(j) for j in result.landmark_ids])
    assert np.allclose(result.landmark_mean, truth, atol=1e-9)
    assert np.allclose(result.nis[result.nis_dof > 0], 0.0, atol=1e-12)
    for step, joint in result.joints.items():
        _healthy(joint, f"step {step}")


def test_batch_and_sequential_updates_agree_on_noise_free_data():
    data = datasets.simulate("loop", noise=False)
    a, b = ekf.run(data), ekf.run(data, ekf.EKFOptions(batch=False))
    assert np.allclose(a.final.cov, b.final.cov, atol=1e-12)


def test_joseph_and_cholesky_forms_agree():
    data = datasets.simulate("esde", seed=2)
    a = ekf.run(data, ekf.EKFOptions(covariance_form="joseph"))
    b = ekf.run(data, ekf.EKFOptions(covariance_form="cholesky"))
    assert np.linalg.norm(a.final.cov - b.final.cov) <= 1e-9 * np.linalg.norm(a.final.cov)


@pytest.mark.slow
def test_full_victoria_park_run_stays_healthy():
    data = datasets.load("victoria-park")
    result = ekf.run(data, joint_every=250)
    assert len(result.joints) == 29 and len(result.landmark_ids) == 151
    for step, joint in result.joints.items():
        _healthy(joint, f"step {step}")
    assert np.all(np.isfinite(result.final.pose_mean))
    counts = result.association_frame()["decision"].value_counts()
    assert counts["new"] == 151 and counts["known"] == 3640 - 151


@pytest.mark.slow
def test_ten_thousand_steps_circling_with_heading_wrapping():
    data = datasets.simulate("loop", laps=100, seed=4)  # 10,000 steps, 100 turns through +-pi
    assert data.num_steps == 10_000
    wraps = np.sum(np.abs(np.diff(data.truth.poses[:, 2])) > np.pi)
    assert wraps >= 99
    result = ekf.run(data, joint_every=1000)
    for step, joint in result.joints.items():
        _healthy(joint, f"step {step}")
    err = data.truth.poses - result.pose_mean
    err[:, 2] = spatial.wrap_angle(err[:, 2])
    assert np.all(np.isfinite(result.pose_mean))
    # a consistent filter's pose NEES is chi-square(3) at every step: the largest of 10,001
    # stays below the Bonferroni quantile at family-wise level 0.001
    nees = np.einsum("ki,kij,kj->k", err, np.linalg.inv(result.pose_cov), err)
    assert nees.max() < stats.chi2.ppf(1 - 0.001 / len(nees), 3)


def _association_accuracy(result, data) -> float:
    """Share of measurements whose estimated landmark is the true one (rejections count wrong)."""
    truth = data.truth.association
    frame = result.association_frame()
    first = frame[frame["decision"] == "new"]
    true_of = dict(zip(first["landmark"], truth[first["measurement"]], strict=True))
    est = frame["landmark"].map(lambda j: true_of.get(j, -1) if j is not None else -1)
    ok = frame["decision"].ne("rejected") & (est.to_numpy() == truth[frame["measurement"]])
    return float(ok.mean())


def test_jcbb_recovers_the_true_association_on_a_well_separated_world(capsys):
    data = datasets.simulate(
        "loop",
        seed=5,
        known_association=False,
        measurement_sigma=(0.05, 0.05),
        odometry_sigma=(0.02, 0.01, 0.005),
    )
    # landmarks metres apart, measurement noise 5 cm: a wide gate loses only its 0.1 % tail
    jcbb = ekf.run(data, ekf.EKFOptions(association="jcbb", gate=0.999))
    nn = ekf.run(data, ekf.EKFOptions(association="nn", gate=0.999))
    acc_jcbb, acc_nn = _association_accuracy(jcbb, data), _association_accuracy(nn, data)
    with capsys.disabled():
        print(
            f"\nassociation accuracy on 'loop': JCBB {acc_jcbb:.4f}, nearest neighbour {acc_nn:.4f}"
        )
    assert acc_jcbb >= 0.99
    assert len(jcbb.landmark_ids) == 24


@pytest.mark.slow
def test_monte_carlo_pose_nees_inside_the_chi_square_band(capsys):
    # Short, low-noise runs: the regime where the EKF's linearization is accurate.
    runs, steps = 50, 50
    nees = np.zeros((runs, steps + 1))
    for r in range(runs):
        data = datasets.simulate(
            "loop",
            seed=100 + r,
            steps=steps * 2,
            laps=1,
            odometry_sigma=(0.01, 0.005, 0.002),
            measurement_sigma=(0.05, 0.05),
        ).prefix(steps)
        result = ekf.run(data)
        e = data.truth.poses - result.pose_mean
        e[:, 2] = spatial.wrap_angle(e[:, 2])
        nees[r] = np.einsum("ki,kij,kj->k", e, np.linalg.pinv(result.pose_cov), e)
    mean = nees[:, 1:].mean(axis=0)  # step 0 has a zero-variance-free prior; skip nothing else
    lo, hi = stats.chi2.ppf([0.025, 0.975], 3 * runs) / runs
    inside = float(np.mean((mean > lo) & (mean < hi)))
    with capsys.disabled():
        print(
            f"\nEKF pose NEES over {runs} runs: {inside:.0%} of {steps} steps inside "
            f"the 95% band [{lo:.2f}, {hi:.2f}]"
        )
    # each step's average lies inside its 95 % band with probability 0.95; with independent
    # steps the share inside falls below the 1 % quantile of Binomial(steps, 0.95) / steps
    # (0.86 for 50 steps) one time in a hundred
    assert inside >= stats.binom.ppf(0.01, steps, 0.95) / steps
    # and the grand mean is 3 within four Monte Carlo standard errors of the run averages
    per_run = nees[:, 1:].mean(axis=1)
    assert abs(per_run.mean() - 3.0) <= 4.0 * per_run.std(ddof=1) / np.sqrt(runs)


# ------------------------------------------------------------------------------- errors


def test_known_association_needs_ids():
    data = datasets.simulate("loop", known_association=False)
    with pytest.raises(EKFError, match=r"association 'known' needs landmark ids.*'loop' has none"):
        ekf.run(data, ekf.EKFOptions(association="known"))


def test_singular_innovation_names_step_and_landmark():
    data = datasets.simulate(
        "dissertation",
        noise=False,
        prior_sigma=(0, 0, 0),
        odometry_sigma=(0, 0, 0),
        measurement_sigma=(0, 0),
    )
    with pytest.raises(
        EKFError,
        match=r"step 1 \(pose id 1\): innovation covariance of "
        r"landmarks \[1, 2\] is not positive definite",
    ):
        ekf.run(data)


def test_range_bearing_at_zero_range_is_an_ekf_error():
    # both landmarks seen at zero range from x0, and the robot does not move: at step 1 the
    # predicted range is zero, where the bearing's Jacobian is undefined
    data = datasets.simulate("dissertation", sensor="range-bearing", noise=False)
    z = np.array(data.measurement_value)
    z[:2, 1] = 0.0
    bad = replace(data, measurement_value=z, odometry=np.zeros((2, 3)), truth=None)
    with pytest.raises(EKFError, match=r"step 1 \(pose id 1\): landmarks \[1, 2\]: range-bearing"):
        ekf.run(bad)


def test_bad_options_are_named():
    data = datasets.load("dissertation")
    with pytest.raises(EKFError, match="unknown propagation 'second-order'"):
        ekf.EKFOptions(propagation="second-order")
    with pytest.raises(EKFError, match="unknown association 'magic'"):
        ekf.EKFOptions(association="magic")
    with pytest.raises(EKFError, match="joint_every must be a positive"):
        ekf.run(data, joint_every=0)


# ----------------------------------------------------------------------------- results


def test_result_tables_and_progress_bar(capsys):
    data = datasets.load("loop")
    result = ekf.run(data, joint_steps=[3, 50], progress=True)
    assert "EKF loop" in capsys.readouterr().err
    frame = result.to_frame()
    assert len(frame) == data.num_poses and {"sd_x", "rho_xy", "nis", "update_s"} <= set(frame)
    assert np.allclose(frame["sd_theta"], np.sqrt(result.pose_cov[:, 2, 2]))
    assert len(result.association_frame()) == data.num_measurements
    assert len(result.landmarks_frame()) == 24
    assert sorted(result.joints) == [3, 50, 100]
    assert result.joints[3].cov.shape[0] == 3 + 2 * len(result.joints[3].landmark_ids)
