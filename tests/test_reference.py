"""The reference the verdicts rest on is itself checked: batch starts from the EKF everywhere,
every batch optimum is tested against its chi-square bound, and a failed one is reported."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from dbnslam import cli, compare, datasets, graph
from dbnslam.compare.builtins import run_builtins
from dbnslam.errors import ReferenceWarning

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
    blind = graph.smooth(data, "batch", pose_marginals=False)  # from dead reckoning
    check = blind.reference_check()
    assert not check["ok"] and "far above its" in check["reason"]
    assert 2 * blind.error > 50 * blind.dof  # the wrong minimum: ~606,000 against ~7,000
    runs = run_builtins(["batch"], data)
    assert runs.ran == ("ekf", "batch")
    result = runs.results["batch"]
    assert result.reference_check()["ok"] and result.optimum_test()["verdict"] == "consistent"
    assert runs.estimates["batch"].metadata["reference_check"]["ok"]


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
    from dbnslam.graph.result import OPTIMUM_FALSE_ALARM

    values = []
    for s in compare.run_seeds(5, 40):
        r = graph.smooth(datasets.simulate("loop", seed=s, steps=30), "batch", pose_marginals=False)
        check = r.reference_check()
        assert check["ok"], check["reason"]
        values.append(stats.chi2.sf(check["statistic"], check["dof"]))
    assert stats.kstest(values, "uniform").pvalue > 1e-3  # the statistic is chi-square(dof)
    bound = stats.chi2.isf(OPTIMUM_FALSE_ALARM, r.dof)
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
