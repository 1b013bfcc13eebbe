"""The reference the verdicts rest on is itself checked: batch starts from the EKF everywhere,
every batch optimum is tested against its chi-square bound, and a failed one is reported."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from dbnslam import cli, compare, datasets, ekf, graph
from dbnslam.compare.builtins import run_builtins
from dbnslam.errors import DbnslamError, ReferenceWarning

#: The esde range-bearing preset at 10 deg/step of heading noise, and the run (seed 2026's
#: 21st) on which batch Levenberg-Marquardt from dead reckoning lands in a wrong minimum.
PRESET = {
    "sensor": "range-bearing",
    "measurement_sigma": (math.radians(5.0), 0.05),
    "odometry_sigma": (0.025, 0.01, math.radians(10.0)),
}
WRONG_MINIMUM_SEED = compare.run_seeds(2026, 50)[20]


@pytest.mark.slow
def test_the_run_that_found_a_wrong_minimum_now_starts_from_the_ekf_and_passes():
    data = datasets.simulate("esde", seed=WRONG_MINIMUM_SEED, **PRESET)
    with pytest.warns(ReferenceWarning, match="started from dead reckoning"):  # said at once
        blind = graph.smooth(data, "batch", pose_marginals=False)  # from dead reckoning
    check = blind.reference_check()
    assert not check["ok"] and "times its" in check["reason"]
    assert 2 * blind.error > 50 * blind.dof  # the wrong minimum: ~606,000 against ~7,000
    runs = run_builtins(["batch"], data)
    assert runs.ran == ("ekf", "batch")
    result = runs.results["batch"]
    assert result.reference_check()["ok"] and result.optimum_test()["verdict"] == "consistent"
    assert runs.estimates["batch"].metadata["reference_check"]["ok"]


def test_a_noise_model_too_small_is_not_taken_for_a_wrong_minimum():
    # Victoria Park's first 1000 steps (a file nobody here wrote): the same optimum from dead
    # reckoning and from the EKF, 2 x error 1.6 times its dof - the noise model is too small
    # (optimum_test says so), the optimum itself is fine
    data = datasets.load("victoria-park-1k")
    blind = graph.smooth(data, "batch", pose_marginals=False)
    runs = run_builtins(["batch"], data)
    assert abs(runs.results["batch"].error - blind.error) < 1e-6 * blind.error
    assert blind.optimum_test()["verdict"] == "noise model too small"
    assert blind.reference_check()["ok"] and runs.results["batch"].reference_check()["ok"]


def test_a_failed_optimum_is_reported_in_the_summary_the_report_and_a_warning(tmp_path):
    data = datasets.simulate("loop", seed=3, steps=40)
    stopped = {"batch": graph.BatchParams(max_iterations=1)}
    with pytest.warns(ReferenceWarning, match="stopped on its iteration limit"):
        cmp = compare.compare(data, ("ekf", "batch"), options=stopped, progress=False)
    assert cmp.summary.loc["batch", "reference_ok"] == False  # noqa: E712 - a numpy bool
    out = compare.write_report(cmp, tmp_path / "report")
    assert (
        "**Warning**: batch: the batch optimum failed its check" in (out / "report.md").read_text()
    )
    fine = compare.compare(data, ("ekf", "batch"), progress=False)
    assert fine.summary.loc["batch", "reference_ok"] == True  # noqa: E712
    assert fine.reference_problems == {}
    # kept by a saved comparison
    back = compare.Comparison.load(cmp.save(tmp_path / "saved"))
    assert back.reference_problems == cmp.reference_problems


def test_the_reference_check_fails_at_its_stated_rate_on_a_correct_optimum():
    # 2 x error of a batch optimum of a correct model is chi-square(dof): the check's bound is
    # its 1 - 1e-6 quantile, so the dof-free statistic of 40 runs stays far below it; and an
    # error just above the bound is refused
    from dbnslam.graph.result import OPTIMUM_FALSE_ALARM, WRONG_MINIMUM_RATIO

    values = []
    for s in compare.run_seeds(5, 40):
        r = graph.smooth(datasets.simulate("loop", seed=s, steps=30), "batch", pose_marginals=False)
        check = r.reference_check()
        assert check["ok"], check["reason"]
        values.append(stats.chi2.sf(check["statistic"], check["dof"]))
    assert stats.kstest(values, "uniform").pvalue > 1e-3  # the statistic is chi-square(dof)
    bound = max(stats.chi2.isf(OPTIMUM_FALSE_ALARM, r.dof), WRONG_MINIMUM_RATIO * r.dof)
    from dataclasses import replace

    assert not replace(r, error=0.5 * bound * 1.001).reference_check()["ok"]


def test_monte_carlo_counts_and_names_the_runs_whose_reference_failed():
    stopped = {"batch": graph.BatchParams(max_iterations=1)}
    with pytest.warns(ReferenceWarning, match=r"failed its check in 4 of 4 runs"):
        mc = compare.monte_carlo(
            "loop", runs=4, seed=1, estimators=("ekf", "batch"), executor="serial", options=stopped
        )
    table = mc.credibility()
    assert table.loc["batch", "failed_runs"] == 4 and table.loc["ekf", "failed_runs"] == 0
    failed = mc.failed_runs()
    assert list(failed["seed"]) == compare.run_seeds(1, 4)
    quantiles = mc.run_quantiles()
    assert (
        quantiles.loc["ekf", "runs"] == 4 and len(quantiles.loc["ekf", "worst_seeds"].split()) == 3
    )
    per_run = mc.per_run()
    assert np.allclose(
        per_run[per_run.estimator == "ekf"]["anees"], np.nanmean(mc.nees["ekf"][:, 1:], axis=1)
    )


def test_the_command_line_prints_the_reference_warning_as_one_line(tmp_path, capsys):
    args = ["compare", "--dataset", "dissertation", "--estimators", "ekf", "batch"]
    code = cli.main([*args, "--option", "batch.max_iterations=1", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 0
    assert err.count("dbnslam: warning: compare: batch: the batch optimum failed its check") == 1


def test_prefix_batch_is_the_batch_optimum_of_each_prefix():
    # the exact MAP filtering estimate, checked against batch run on each prefix by hand
    data = datasets.simulate("loop", seed=2, steps=40)
    prefix = graph.smooth(data, "prefix-batch", params=graph.PrefixBatchParams(every=10))
    covered = np.flatnonzero(np.isfinite(prefix.step_error))
    assert list(covered) == [0, 10, 20, 30, 40]
    for k in (10, 30, 40):
        by_hand = graph.smooth(data, "batch", steps=k)
        assert abs(prefix.step_error[k] - by_hand.error) <= 1e-6 * by_hand.error
        assert np.abs(prefix.filter_mean[k] - by_hand.pose_mean[k]).max() <= 1e-6
        assert np.abs(prefix.filter_cov[k] - by_hand.pose_cov[k]).max() <= 1e-8
    est = prefix.estimate()
    assert est.distribution == "filtering" and list(est.pose_ids) == list(data.pose_ids[covered])


def test_on_noise_free_data_prefix_batch_is_the_ekf_and_isam2():
    data = datasets.simulate("loop", noise=False, steps=30, prior_sigma=(0.05, 0.03, 0.02))
    prefix = graph.smooth(data, "prefix-batch")
    inc = graph.smooth(data, "isam2")
    from dbnslam import ekf

    filt = ekf.run(data)
    assert np.abs(prefix.filter_cov - inc.filter_cov).max() <= 1e-10
    assert np.abs(prefix.filter_cov - filt.pose_cov).max() <= 1e-10


@pytest.mark.slow
def test_converged_isam2_reaches_the_optimum_of_the_data_so_far():
    # iSAM2's one update per step leaves it above the prefix optimum at 10 deg/step; updates
    # that relinearize until the error settles bring it there (to the tolerance)
    data = datasets.simulate("esde", seed=WRONG_MINIMUM_SEED, **PRESET).prefix(150)
    every = graph.PrefixBatchParams(every=25)
    prefix = graph.smooth(data, "prefix-batch", params=every, pose_marginals=False)
    plain = graph.smooth(data, "isam2", params=graph.ISAM2Params(error_every=25))
    converged = graph.smooth(
        data,
        "isam2",
        params=graph.ISAM2Params(converge=True, relinearize_threshold=1e-3, relinearize_skip=1),
    )
    steps = np.flatnonzero(np.isfinite(prefix.step_error))
    gap_plain = plain.step_error[steps] - prefix.step_error[steps]
    gap_converged = converged.step_error[steps] - prefix.step_error[steps]
    assert np.all(gap_plain > -1e-6) and gap_plain.max() > 0.05  # above the optimum
    assert np.all(np.abs(gap_converged) < 1e-2)
    assert converged.extra_updates.max() <= 10 and converged.extra_updates.min() >= 1


def test_the_gap_of_the_per_step_reference_is_in_the_summary():
    data = datasets.simulate("loop", seed=1, steps=40)
    options = {
        "isam2": graph.ISAM2Params(error_every=10),
        "prefix-batch": graph.PrefixBatchParams(every=10),
    }
    cmp = compare.compare(data, ("ekf", "isam2", "prefix-batch"), options=options, progress=False)
    row = cmp.summary.loc["isam2"]
    assert row["per_step_reference"] == "prefix-batch"  # the exact one, when it runs
    prefix = cmp.results["prefix-batch"].step_error
    mine = cmp.results["isam2"].step_error
    gap = (mine - prefix)[np.isfinite(prefix) & np.isfinite(mine)]
    assert row["error_gap_max"] == pytest.approx(gap.max(), rel=1e-12)
    assert row["error_gap_max"] >= -1e-9  # never below the optimum


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: graph.ISAM2Params(converge=True, converge_tolerance=0.0), "converge_tolerance"),
        (lambda: graph.ISAM2Params(converge=True, max_updates=0), "max_updates must be a pos"),
        (lambda: graph.ISAM2Params(max_updates=3), "max_updates applies to converge=True only"),
        (lambda: graph.ISAM2Params(converge="yes"), "converge must be True or False"),
        (lambda: graph.FixedLagParams(converge=True), "apply to iSAM2"),
        (lambda: graph.PrefixBatchParams(every=0), "every must be a positive integer"),
        (
            lambda: compare.consistency("loop", 4, estimators=("ekf",), sweep="isam2.converge=0,1"),
            "converge must be true or false",
        ),
        (
            lambda: compare.consistency("loop", 4, estimators=("ekf",), sweep="iekf.iterations=2"),
            "'iekf' is not among the estimators",
        ),
        (
            lambda: compare.consistency(
                "loop", 4, estimators=("iekf",), sweep="iekf.iterations=2,2"
            ),
            "a value is given twice",
        ),
        (  # the same number written twice kept one grid point silently
            lambda: compare.consistency(
                "loop", 4, estimators=("ekf",), sweep="heading-sigma=1,1.0"
            ),
            "a value is given twice",
        ),
        (
            lambda: compare.consistency(
                "loop", 4, estimators=("iekf",), sweep="iekf.iterations=2,02"
            ),
            "a value is given twice",
        ),
    ],
)
def test_bad_reference_options_are_named(make, message):
    from dbnslam.errors import DbnslamError

    with pytest.raises(DbnslamError, match=message):
        make()


@pytest.mark.slow
def test_the_lab_sweeps_an_estimators_option_with_an_outside_factory(tmp_path, monkeypatch):
    # the command line: a sweep over iSAM2's relinearization threshold, the user's own filter
    # imported as module:function, and a runtime per grid point
    (tmp_path / "myfilter.py").write_text(
        "import dbnslam as ds\n\n\ndef overconfident(data):\n"
        "    return ds.ekf.run(data).estimate('mine').scaled(0.3)\n",
        encoding="utf-8",
    )
    monkeypatch.chdir(tmp_path)
    args = ["consistency", "--world", "loop", "--runs", "4", "--estimators", "ekf", "isam2"]
    args += ["--estimate", "mine=myfilter:overconfident", "--out", "lab"]
    args += ["--sweep", "isam2.relinearize_threshold=0.1,0.001"]
    assert cli.main(args) == 0
    table = __import__("pandas").read_csv(tmp_path / "lab" / "consistency.csv")
    assert set(table["isam2.relinearize_threshold"]) == {0.1, 0.001}
    assert set(table["estimator"]) == {"ekf", "isam2", "mine"}
    assert table["runtime_s"].notna().all()
    mine = table[table.estimator == "mine"]["anees"]
    assert (mine > 3 * table[table.estimator == "ekf"]["anees"].max()).all()  # 1/0.3 x
    assert (tmp_path / "lab" / "runs.csv").is_file()
    assert cli.main(["consistency", "--world", "loop", "--runs", "4", "--estimate",
                     "bad=nomodule:f", "--out", "x"]) == 1  # fmt: skip


def test_compare_reports_how_far_isam2_is_from_the_optimum_by_default():
    data = datasets.simulate("loop", seed=6, steps=48)
    cmp = compare.compare(data, ("ekf", "isam2", "batch"), progress=False)
    row = cmp.summary.loc["isam2"]
    assert row["error_gap_max"] >= row["error_gap_mean"] >= -1e-9
    sampled = cmp.estimates["isam2"].metadata["reference_gap"]
    # about 4 evenly spaced steps and the last, and the 2 steps of iSAM2's largest updates
    update = cmp.results["isam2"].step_update
    largest = set(np.argsort(np.nan_to_num(update))[-2:].tolist())
    assert set(map(int, sampled)) == {0, 12, 24, 36, 48} | largest
    # at the last step the exact filtering marginal is the batch smoother's of all the data
    K = data.num_steps
    batch = cmp.results["batch"]
    e = cmp.results["isam2"].filter_mean[K] - batch.pose_mean[K]
    e[2] = (e[2] + np.pi) % (2 * np.pi) - np.pi
    d = float(np.sqrt(e @ np.linalg.solve(batch.pose_cov[K], e)))
    # both are optima to LM's tolerance (relative error 1e-5): means within ~1e-7 m
    assert sampled[str(K)]["mahalanobis"] == pytest.approx(d, abs=1e-3)
    full_error = cmp.results["isam2"].step_error[K]
    assert sampled[str(K)]["error_gap"] == pytest.approx(full_error - batch.error, abs=1e-6)
    off = compare.compare(data, ("ekf", "isam2"), progress=False, reference_gap_steps=0)
    assert "error_gap_max" not in off.summary
    np.testing.assert_array_equal(off.estimates["isam2"].pose_cov, cmp.estimates["isam2"].pose_cov)


def test_the_runs_share_outside_counts_only_the_steps_an_estimate_covers():
    # an estimate covering every other step (prefix-batch every 2): the share is over its
    # covered steps, not diluted by those it does not cover (step 0 is skipped)
    from dbnslam.compare.montecarlo import MonteCarloResult

    nees = {"sparse": np.array([[0.5, np.nan, 20.0, np.nan, 1.0], [3.0, 2.0, 2.0, 2.0, 2.0]])}
    mc = MonteCarloResult("loop", 2, 0, 0.95, nees, (0.0, 1.0))
    shares = mc.per_run()["share_outside"].to_numpy()
    assert shares[0] == pytest.approx(0.5)  # 20 outside, 1 inside the 1-step band [0.22, 9.35]
    assert shares[1] == pytest.approx(0.0)


def test_a_smoother_called_directly_warns_when_its_optimum_fails_its_check():
    data = datasets.simulate("loop", seed=1, steps=30)
    with pytest.warns(ReferenceWarning, match=r"graph.smooth\('batch'\).*iteration limit"):
        graph.smooth(data, "batch", params=graph.BatchParams(max_iterations=1))
    with pytest.warns(ReferenceWarning, match="optimum failed its check"):
        graph.smooth(data, "prefix-batch", params=graph.PrefixBatchParams(max_iterations=1))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", ReferenceWarning)
        graph.smooth(data, "batch", params=graph.BatchParams(max_iterations=1), check=False)
        fine = graph.smooth(data, "batch")
    assert fine.reference_check()["ok"]


def test_a_smoother_starts_from_an_estimate_as_compare_does():
    data = datasets.simulate("loop", seed=2, steps=30)
    ekf_estimate = ekf.run(data).estimate()
    mine = graph.smooth(data, "batch", initial=ekf_estimate)
    theirs = run_builtins(["batch"], data).results["batch"]
    np.testing.assert_array_equal(mine.pose_mean, theirs.pose_mean)
    assert mine.iterations == theirs.iterations
    with pytest.raises(DbnslamError, match="covers 11 poses, not the 31"):
        graph.smooth(data, "batch", initial=ekf.run(data.prefix(10)).estimate())


@pytest.mark.parametrize("seed", [0, 1])
def test_levenberg_marquardt_reaches_the_optimums_nees_from_a_perturbed_start(seed):
    # GTSAM's default tolerance (1e-5 relative) stopped up to 4e-5 short in this NEES; the
    # reference's stopping rule (BatchParams: 1e-9) reaches it to well under 5e-6
    data = datasets.simulate(
        "loop", seed=seed, steps=60, odometry_sigma=(0.05, 0.05, np.radians(5.0))
    )
    start = ekf.run(data).estimate()
    tight = graph.BatchParams(relative_error_tol=1e-13, absolute_error_tol=1e-13)
    optimum = graph.smooth(data, "batch", initial=start, params=tight)

    def nees(r):
        return float(np.mean(compare.metrics.nees(data.truth.poses[1:], r.pose_mean[1:],
                                                  r.pose_cov[1:])))  # fmt: skip

    rng = np.random.default_rng(seed)
    for _ in range(3):
        poses = start.pose_mean + rng.normal(0, [0.3, 0.3, 0.1], start.pose_mean.shape)
        pairs = zip(start.landmark_ids, start.landmark_mean, strict=True)
        lms = {int(j): m + rng.normal(0, 0.3, 2) for j, m in pairs}
        r = graph.smooth(data, "batch", initial=(poses, lms))
        assert abs(nees(r) / nees(optimum) - 1) < 5e-6


def test_the_checks_exact_solves_at_chosen_steps_are_batch_on_those_prefixes():
    # reference_gap.exact_at solves only the steps asked for, on the data up to the last of
    # them; each is the batch optimum and marginal of its own prefix (an independent solve)
    from dbnslam.compare.reference_gap import exact_at

    data = datasets.simulate("loop", seed=4, steps=60)
    start = ekf.run(data, progress=False).estimate()
    steps = [17, 42]
    exact = exact_at(data, steps, None, start)
    assert len(exact.filter_mean) == 43  # steps 0..42: no solve of the whole run added
    assert np.isnan(exact.filter_mean[[0, 16, 18, 41]]).all()
    for k in steps:
        alone = graph.smooth(data.prefix(k), "batch", initial=None, progress=False)
        np.testing.assert_allclose(exact.filter_mean[k], alone.pose_mean[k], atol=1e-6)
        np.testing.assert_allclose(exact.filter_cov[k], alone.pose_cov[k], rtol=1e-5, atol=1e-10)
