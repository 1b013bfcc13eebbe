"""One options object per estimator, and one runner of the built-in estimators
(``compare.builtins.run_builtins``) behind compare, monte_carlo and ``dbnslam estimate``."""

from __future__ import annotations

import matplotlib
import matplotlib.pyplot
import numpy as np
import pytest

from dbnslam import cli, compare, datasets, ekf, graph, load_estimate
from dbnslam.compare.builtins import ESTIMATORS, options_from_text, plan, run_builtins
from dbnslam.compare.montecarlo import run_seeds


def _assert_same_run(mc, i, data, estimates):
    """Run ``i`` of a Monte Carlo result holds exactly what ``estimates`` (of ``data``) claim."""
    for name, est in estimates.items():
        err = np.asarray(data.truth.poses) - est.pose_mean
        err[:, 2] = (err[:, 2] + np.pi) % (2 * np.pi) - np.pi
        assert np.abs(mc.covs[name][i] - est.pose_cov).max() <= 1e-12, name
        assert np.abs(mc.errors[name][i] - err).max() <= 1e-12, name


@pytest.mark.parametrize("known", [True, False], ids=["known-ids", "unknown-association"])
def test_a_monte_carlo_run_is_the_comparison_of_the_same_world(known):
    # every built-in estimator runs the same way in monte_carlo and in compare: batch from the
    # EKF's estimate, the smoothers replaying the EKF's association when there are no ids (on
    # the readable engine, compare's: Monte Carlo's compiled one is held to it in
    # test_compiled_ekf.py)
    names = ESTIMATORS if known else ("ekf", "fej-ekf", "isam2", "fixed-lag", "batch")
    world = {"steps": 40, "known_association": known}
    # an EKF option of each kind of data (the gate applies where the association is by distance)
    ekf_options = ekf.EKFOptions(batch=False) if known else ekf.EKFOptions(gate=0.995)
    options = {"isam2": graph.ISAM2Params(relinearize_skip=1), "ekf": ekf_options}
    mc = compare.monte_carlo(
        "loop",
        runs=2,
        seed=7,
        estimators=names,
        executor="serial",
        options=options,
        keep_runs=True,
        engine="readable",
        **world,
    )
    for i, seed in enumerate(run_seeds(7, 2)):
        data = datasets.simulate("loop", seed=seed, **world)
        cmp = compare.compare(data, names, options=options, progress=False)
        _assert_same_run(mc, i, data, cmp.estimates)
    # and the options were used: the default iSAM2 differs on the same world
    default = compare.compare(data, ("isam2",), progress=False).estimates["isam2"]
    assert np.abs(default.pose_cov - cmp.estimates["isam2"].pose_cov).max() > 1e-9


def test_batch_starts_from_the_ekf_everywhere():
    # the dependency is decided in one place: batch runs after the EKF, whoever asks
    data = datasets.simulate("loop", seed=1, steps=30)
    runs = run_builtins(["batch"], data)
    assert runs.ran == ("ekf", "batch") and list(runs.estimates) == ["batch"]
    assert plan(["isam2"], data) == ("isam2",)  # known ids: iSAM2 needs nothing
    blind = datasets.simulate("loop", seed=1, steps=30, known_association=False)
    assert plan(["isam2", "ukf"], blind) == ("ekf", "ukf", "isam2")
    # batch's start is the EKF's estimate, poses and landmarks
    filt = ekf.run(data).estimate()
    start = (filt.pose_mean, dict(zip(filt.landmark_ids.tolist(), filt.landmark_mean, strict=True)))
    by_hand = graph.smooth(data, "batch", initial=start)
    np.testing.assert_array_equal(runs.results["batch"].pose_cov, by_hand.pose_cov)
    np.testing.assert_array_equal(runs.results["batch"].pose_mean, by_hand.pose_mean)
    assert runs.results["batch"].iterations <= graph.smooth(data, "batch").iterations


def test_options_that_do_not_apply_are_errors_naming_them():
    data = datasets.simulate("loop", seed=1, steps=20)
    for options, message in (
        ({"fixed-lag": graph.FixedLagParams()}, r"options for 'fixed-lag', which does not run"),
        ({"ekf": graph.ISAM2Params()}, r"options for 'ekf' must be a ekf.EKFOptions"),
        ({"isam2": graph.FixedLagParams()}, r"must be a graph.ISAM2Params, not FixedLagParams"),
        ({"ukf": ekf.EKFOptions(update="invariant")}, r"update='invariant' is not this variant"),
        ({"magic": ekf.EKFOptions()}, r"'magic', which is not a built-in estimator"),
        ([("ekf", ekf.EKFOptions())], r"options must be a mapping"),
    ):
        with pytest.raises(compare.CompareError, match=message):
            compare.compare(data, ("ekf", "ukf", "isam2", "batch"), options=options)
    with pytest.raises(compare.CompareError, match=r"\['ekf_options'\] are gone"):
        compare.compare(data, ekf_options={"gate": 0.999})
    with pytest.raises(compare.CompareError, match="which does not run here"):
        compare.monte_carlo("loop", runs=2, estimators=("ekf",), options={"batch": None})


def test_a_variant_keeps_its_own_fields_and_takes_the_users_others():
    data = datasets.simulate("loop", seed=2, steps=30)
    mine = ekf.EKFOptions(covariance_form="joseph", batch=False)
    cmp = compare.compare(data, ("fej-ekf",), options={"fej-ekf": mine}, progress=False)
    direct = ekf.run(
        data, ekf.EKFOptions(linearization="first-estimates", covariance_form="joseph", batch=False)
    )
    np.testing.assert_array_equal(cmp.estimates["fej-ekf"].pose_cov, direct.pose_cov)
    assert (
        ekf.variant_options("iekf", ekf.EKFOptions(update="iterated", iterations=3)).iterations == 3
    )


def test_options_from_the_command_line():
    parsed = options_from_text(
        [
            "ekf.gate=0.999",
            "isam2.relinearize_threshold=0.01",
            "iekf.iterations=3",
            "ekf.batch=false",
        ]
    )
    assert parsed["ekf"] == ekf.EKFOptions(gate=0.999, batch=False)
    assert parsed["isam2"] == graph.ISAM2Params(relinearize_threshold=0.01)
    assert parsed["iekf"] == ekf.EKFOptions(update="iterated", iterations=3)
    for text, message in (
        ("ekf.gat=0.9", r"'ekf' has no option 'gat'"),
        ("ekf.gate=0.9x", r"gate must be a plain number"),
        ("isam2.relinearize_skip=2.5", r"relinearize_skip must be a whole number"),
        ("isam2.lag=5", r"'isam2' has no option 'lag'"),
        ("ekf.iterations=3", r"iterations applies to update='iterated' only"),
        ("gate=0.9", r"expected NAME.FIELD=VALUE"),
    ):
        with pytest.raises(compare.CompareError, match=message):
            options_from_text([text])


def test_cli_estimate_runs_as_compare_runs(tmp_path, capsys):
    out = tmp_path / "batch.npz"
    args = ["estimate", "--dataset", "loop", "--estimator", "batch", "--no-progress"]
    assert cli.main([*args, "--option", "ekf.batch=false", "--out", str(out)]) == 0
    data = datasets.load("loop")
    cmp = compare.compare(
        data, ("batch",), options={"ekf": ekf.EKFOptions(batch=False)}, progress=False
    )
    assert np.abs(load_estimate(out).pose_cov - cmp.estimates["batch"].pose_cov).max() <= 1e-12
    assert cli.main([*args, "--option", "isam2.lag=3", "--out", str(out)]) == 1
    assert "'isam2' has no option 'lag'" in capsys.readouterr().err


def test_a_monte_carlo_result_shows_a_summary_and_names_what_it_left_out(tmp_path):
    mc = compare.monte_carlo("loop", runs=4, executor="serial", steps=20)
    text = repr(mc)
    assert len(text) < 200 and "runs=4" in text and "ekf, isam2" in text
    assert "anees" in mc._repr_html_()  # the credibility table in a notebook
    data = datasets.simulate("loop", steps=20)
    mine = ekf.run(data).estimate("mine")
    cmp = compare.compare(data, ("ekf", "isam2"), external={"mine": mine}, progress=False)
    report = (compare.write_report(cmp, tmp_path / "r", monte_carlo=mc) / "report.md").read_text()
    left = next(line for line in report.splitlines() if "Not in the Monte Carlo:" in line)
    assert "mine" in left and "ekf" not in left


def test_long_jobs_show_one_bar_that_stays_with_its_count(capsys, tmp_path):
    compare.monte_carlo("loop", runs=3, executor="serial", steps=10, progress=True)
    err = capsys.readouterr().err
    assert "monte_carlo loop: 3 runs of 2 estimators" in err and "3/3" in err
    compare.consistency(
        "loop", 4, estimators=("ekf",), sweep="heading-sigma=1,2", executor="serial",
        progress=True, steps=10,
    )  # fmt: skip
    err = capsys.readouterr().err
    assert "heading-sigma=1.0 (1/2)" in err and "heading-sigma=2.0 (2/2)" in err
    cmp = compare.compare(datasets.load("dissertation"), progress=False)
    compare.write_report(cmp, tmp_path / "r", progress=True)
    assert "report dissertation" in capsys.readouterr().err
    figs = cmp.figures(progress=True)  # one bar over the figure kinds
    for fig in figs.values():
        matplotlib.pyplot.close(fig)
    err = capsys.readouterr().err
    n = len(compare.figures.FIGURES)
    assert "figures of dissertation" in err and f"{n}/{n}" in err
    from dbnslam.progress import progress_bar

    with progress_bar(3, "x", show=False) as bar:
        assert bar.leave  # a finished bar stays on screen with its count and time
    compare.monte_carlo("loop", runs=2, executor="serial", steps=10, progress=False)
    assert capsys.readouterr().err == ""  # and quiet when asked
