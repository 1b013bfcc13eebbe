"""Bring your own estimator: external estimates in compare, Monte Carlo, figures, the report, the
command line, and a filter from another library (filterpy) validated through the public API."""

from __future__ import annotations

import runpy
from dataclasses import replace
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
import pytest

matplotlib.use("Agg")

import dbnslam as ds  # noqa: E402
from dbnslam import cli, compare, datasets, ekf, graph  # noqa: E402
from dbnslam.errors import EstimateError  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "filterpy_ekf_slam.py"
NUMERIC = [
    "poses",
    "ate_rmse",
    "ate_max",
    "landmark_rmse",
    "pose_nees",
    "pose_nees_lo",
    "pose_nees_hi",
    "landmark_nees",
    "nis_mean",
    "nis_lo",
    "nis_hi",
    "mahalanobis_mean",
    "mahalanobis_max",
    "joint_kl",
    "joint_shape_kl",
    "cov_ratio_min",
    "cov_ratio_max",
]
# low noise: the regime where a filter's linearization holds (as in test_ekf_run)
QUIET = {"odometry_sigma": (0.01, 0.005, 0.002), "measurement_sigma": (0.05, 0.05)}


def over_confident(data):
    """A wrong filter: iSAM2's per-step filtering marginals claimed twice as certain."""
    smoothed = graph.smooth(data, "isam2", pose_marginals=False, progress=False)
    return smoothed.estimate().scaled(0.5, name="half")


@pytest.fixture(scope="module")
def loop():
    return datasets.load("loop")


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_a_saved_builtin_estimate_gives_the_native_summary_row(tmp_path, loop, suffix):
    path = tmp_path / f"mine{suffix}"
    ekf.run(loop).estimate().save(path)
    cmp = compare.compare(loop, external={"mine": str(path)})
    native, mine = cmp.summary.loc["ekf"], cmp.summary.loc["mine"]
    assert list(cmp.summary.index) == ["ekf", "isam2", "batch", "mine"]
    assert mine["distribution"] == "filtering"
    checked = [c for c in NUMERIC if not (suffix == ".csv" and c in _JOINT)]
    for column in checked:
        assert mine[column] == pytest.approx(native[column], rel=1e-12, abs=1e-12), column
    if suffix == ".csv":  # the pose-only format carries no joint: those columns stay empty
        assert all(np.isnan(mine[c]) for c in _JOINT)
    ps = cmp.per_step
    a = ps[ps.estimator == "ekf"].drop(columns=["estimator"]).reset_index(drop=True)
    b = ps[ps.estimator == "mine"].drop(columns=["estimator"]).reset_index(drop=True)
    pd.testing.assert_frame_equal(a, b, rtol=1e-12, atol=1e-15)


_JOINT = ("joint_kl", "joint_shape_kl", "cov_ratio_min", "cov_ratio_max")


def test_an_external_estimate_under_a_builtin_name_is_refused(loop):
    est = ekf.run(loop).estimate()
    with pytest.raises(compare.CompareError, match="has the name of a built-in estimator"):
        compare.compare(loop, external={"ekf": est})
    with pytest.raises(compare.CompareError, match="nothing to compare"):
        compare.compare(loop, (), external={})
    with pytest.raises(compare.CompareError, match="returned dict, expected a dbnslam Estimate"):
        compare.compare(loop, (), external={"x": lambda data: {}})
    with pytest.raises(TypeError, match="data must be a dbnslam Dataset"):
        compare.compare("loop")


def test_a_bad_file_stops_the_comparison_before_any_estimator_runs(tmp_path, loop, monkeypatch):
    path = tmp_path / "mine.csv"
    ekf.run(loop).estimate().save(path)
    text = path.read_text().replace("\n50,", "\n5000,", 1)
    path.write_text(text)
    ran = []
    monkeypatch.setattr(ekf, "run", lambda *a, **k: ran.append(1))
    with pytest.raises(EstimateError, match=r"mine.csv:\d+: pose_ids = 5000 is not a pose"):
        compare.compare(loop, external={"mine": path})
    assert not ran


def test_an_estimate_of_some_steps_is_tabulated_on_those_steps(loop):
    full = graph.smooth(loop, "isam2").estimate()
    rows = np.arange(0, loop.num_poses, 4)
    some = replace(
        full,
        name="sparse",
        pose_ids=full.pose_ids[rows],
        pose_mean=full.pose_mean[rows],
        pose_cov=full.pose_cov[rows],
        joints={},
    )
    cmp = compare.compare(loop, ("isam2",), external={"sparse": some})
    ps = cmp.per_step
    assert np.array_equal(ps.loc[ps.estimator == "sparse", "step"], rows)
    s = cmp.summary.loc["sparse"]
    assert s["poses"] == len(rows)
    # the same poses as the reference: Mahalanobis distance 0, same NEES at those steps
    assert s["mahalanobis_max"] == 0.0
    ref = ps[(ps.estimator == "isam2") & ps.step.isin(rows)]["nees"].to_numpy()
    assert np.allclose(ps.loc[ps.estimator == "sparse", "nees"], ref, rtol=1e-12)


def test_an_over_confident_estimate_is_flagged_in_one_run(loop):
    cmp = compare.compare(loop, external={"half": over_confident})
    s, ps = cmp.summary, cmp.per_step
    # theory: NEES of 0.5 P is twice that of P; the means are iSAM2's, so distance 0
    ratio = (
        ps.loc[ps.estimator == "half", "nees"].to_numpy()[1:]
        / (ps.loc[ps.estimator == "isam2", "nees"].to_numpy()[1:])
    )
    assert np.allclose(ratio, 2.0, rtol=1e-9)
    assert s.loc["half", "mahalanobis_max"] == 0.0
    # against the batch joint: every covariance-ratio eigenvalue halves
    for c in ("cov_ratio_min", "cov_ratio_max"):
        assert s.loc["half", c] == pytest.approx(0.5 * s.loc["isam2", c], rel=1e-9)
    figs = cmp.figures(["nees", "trajectories", "covariances"])
    lines = {line.get_label(): line for line in figs["nees"].axes[0].lines}
    assert np.allclose(lines["half"].get_ydata(), ps.loc[ps.estimator == "half", "nees"])
    labels = [t.get_text() for t in figs["trajectories"].axes[0].get_legend().get_texts()]
    assert "half (filtering)" in labels
    assert len(figs["covariances"].axes) >= 2 * 4  # reference + ekf, isam2, half (+ colorbars)
    with pytest.raises(compare.CompareError, match=r"unknown names \['nees_plot'\]"):
        cmp.figures(["nees_plot"])


@pytest.mark.slow
def test_monte_carlo_detects_the_over_confident_filter():
    runs = 20
    mc = compare.monte_carlo(
        "loop",
        runs=runs,
        seed=3,
        estimators=("isam2",),
        external={"half": over_confident},
        **QUIET,
    )
    # theory: halving the covariance doubles every NEES, run by run and step by step
    assert np.allclose(mc.nees["half"][:, 1:], 2.0 * mc.nees["isam2"][:, 1:], rtol=1e-9)
    lo, hi = mc.band
    avg = mc.average.groupby("estimator")["nees"].apply(lambda v: v.to_numpy()[1:])
    # iSAM2's filtering marginal is consistent: its grand mean (runs x steps values of a
    # chi-square(3) if consistent) lies inside the band of `runs` values, which is wider
    assert lo < avg["isam2"].mean() < hi
    assert avg["half"].mean() > hi
    out = mc.outside()
    assert out["half"] > out["isam2"]
    # a step's average is outside for "half" exactly when iSAM2's is outside [lo/2, hi/2]
    expect = np.mean((avg["isam2"] < lo / 2) | (avg["isam2"] > hi / 2))
    assert out["half"] == pytest.approx(expect, abs=1e-12)


def test_monte_carlo_factories_must_reach_the_worker_processes():
    # the local workers inherit the factories: a lambda runs there (the EKF on the engine Monte
    # Carlo runs its own on, so that the two are equal bit for bit)
    mine = compare.monte_carlo(
        "loop", runs=2, steps=10, estimators=("ekf",),
        external={"x": lambda data: ekf.run(data, engine="auto").estimate("x")},
    )  # fmt: skip
    np.testing.assert_array_equal(mine.nees["x"], mine.nees["ekf"])
    # another executor is sent them pickled: a lambda cannot go, and the error says so
    from concurrent.futures import ThreadPoolExecutor

    with (
        ThreadPoolExecutor(1) as pool,
        pytest.raises(compare.CompareError, match="cannot be sent to worker processes"),
    ):
        compare.monte_carlo("loop", runs=2, executor=pool, external={"x": lambda data: None})
    with pytest.raises(compare.CompareError, match="must be a callable"):
        compare.monte_carlo("loop", runs=2, external={"x": "file.npz"})


def test_unknown_association_estimates_keep_their_association_for_the_truth():
    data = datasets.simulate("loop", known_association=False, measurement_sigma=(0.05, 0.05))
    options = ekf.EKFOptions(gate=0.999)
    mine = ekf.run(data, options).estimate("mine")
    cmp = compare.compare(data, ("isam2",), external={"mine": mine}, options={"ekf": options})
    lms = cmp.landmarks
    # the same association and the same truth matching as the toolkit's EKF would get
    truth = {int(j): data.truth.landmark(int(j)) for j in data.truth.landmark_ids}
    first = {}
    for i, j in enumerate(mine.association.tolist()):
        if j >= 0:
            first.setdefault(j, data.truth.association[i])
    mine_rows = lms[lms.estimator == "mine"]
    expected = np.array([truth[first[int(j)]] for j in mine_rows.landmark])
    assert np.array_equal(mine_rows[["true_x", "true_y"]].to_numpy(), expected)
    assert set(lms.columns) == set(
        compare.compare(datasets.load("victoria-park-1k").prefix(50), ("ekf",)).landmarks.columns
    )


# -------------------------------------------------------------------------------- CLI


def test_cli_estimate_then_compare_with_it(tmp_path, capsys):
    est = tmp_path / "mine.csv"
    assert cli.main(["estimate", "--estimator", "ekf", "--out", str(est), "--no-progress"]) == 0
    assert est.is_file() and (tmp_path / "mine.landmarks.csv").is_file()
    out = tmp_path / "r"
    argv = ["compare", "--estimators", "batch", "--estimate", f"mine={est}", "--out", str(out)]
    assert cli.main([*argv, "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "mine" in printed.splitlines()[1]
    summary = pd.read_csv(out / "summary.csv", index_col=0)
    assert list(summary.index) == ["batch", "mine"]
    assert set(pd.read_csv(out / "per_step.csv")["estimator"]) == {"batch", "mine"}
    assert set(pd.read_csv(out / "landmarks.csv")["estimator"]) == {"batch", "mine"}
    assert (out / "trajectories.png").is_file() and (out / "nees.png").is_file()


@pytest.mark.slow
def test_cli_compare_victoria_park_with_another_programs_csv(tmp_path, capsys):
    # an EKF estimate in the CSV format, written with pandas rather than the toolkit's writer
    data = datasets.load("victoria-park-1k")
    r = ekf.run(data)
    iu = np.triu_indices(3)
    poses = pd.DataFrame(r.pose_mean, columns=["x", "y", "theta"])
    poses.insert(0, "pose_id", data.pose_ids)
    for name, (i, j) in zip(ds.estimates.CSV_POSE_COLUMNS[4:], zip(*iu, strict=True), strict=True):
        poses[name] = r.pose_cov[:, i, j]
    poses.to_csv(tmp_path / "theirs.csv", index=False)
    C = r.landmark_cov
    pd.DataFrame(
        {
            "landmark": r.landmark_ids,
            "x": r.landmark_mean[:, 0],
            "y": r.landmark_mean[:, 1],
            "cov_xx": C[:, 0, 0],
            "cov_xy": C[:, 0, 1],
            "cov_yy": C[:, 1, 1],
        }
    ).to_csv(tmp_path / "theirs.landmarks.csv", index=False)
    argv = ["compare", "--dataset", "victoria-park-1k", "--estimators", "batch"]
    argv += ["--estimate", f"mine={tmp_path / 'theirs.csv'}", "--out", str(tmp_path / "r")]
    assert cli.main([*argv, "--no-progress"]) == 0
    summary = pd.read_csv(tmp_path / "r" / "summary.csv", index_col=0)
    assert summary.loc["mine", "reference"] == "batch smoother"
    assert 0.0 < summary.loc["mine", "ate_rmse"] < np.inf


def test_cli_bad_estimate_arguments_are_one_line(tmp_path, capsys):
    assert cli.main(["compare", "--estimate", f"mine={tmp_path / 'none.npz'}"]) == 1
    with pytest.raises(SystemExit) as info:
        cli.main(["compare", "--estimate", "no-equals-sign"])
    assert info.value.code == 1
    assert cli.main(["estimate", "--estimator", "ekf", "--out", str(tmp_path / "x.txt")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3
    assert err[0].startswith("dbnslam: error: ") and "none.npz: no such file" in err[0]
    assert err[1].startswith("dbnslam compare: error: argument --estimate: expected NAME=PATH")
    assert err[2].startswith("dbnslam: error: ") and "must end in .npz or .csv" in err[2]


def test_cli_choices_are_the_librarys():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices
    for command, dest in (("compare", "estimators"), ("estimate", "estimator")):
        action = next(a for a in sub[command]._actions if a.dest == dest)
        assert tuple(action.choices) == compare.ESTIMATORS


# ------------------------------------------------------------------- the worked example


def test_filterpy_worked_example_through_the_public_interface(capsys):
    example = runpy.run_path(str(EXAMPLE))
    # noise-free data started at the truth: every linearization point is the truth, so an
    # exact EKF equals iSAM2's filtering marginals (the exactness test); filterpy's diffuse
    # pre-allocated landmarks differ only by the prior information eps = 1/sd0^2 per landmark
    # coordinate.  The problem is then linear, so its final information is the exact one plus
    # eps on the landmark block, and the smallest eigenvalue of S_batch^-1 S_filterpy is
    # 1 / (1 + eps lambda_max(S_LL)), S_LL the batch joint's landmark block.
    data = datasets.simulate("loop", noise=False)
    cmp = compare.compare(data, external={"filterpy": example["filterpy_estimate"]})
    s = cmp.summary.loc["filterpy"]
    assert s["per_step_reference"] == "isam2" and s["joint_reference"] == "batch"
    assert s["mahalanobis_max"] < 1e-9 and abs(s["joint_kl"]) < 1e-9
    lam = np.linalg.eigvalsh(cmp.estimates["batch"].final_cov[3:, 3:]).max()
    expected = 1.0 / (1.0 + lam / example["DIFFUSE_SD"] ** 2)
    assert 1.0 - s["cov_ratio_min"] == pytest.approx(1.0 - expected, rel=1e-4)
    assert s["cov_ratio_max"] == pytest.approx(1.0, abs=1e-9)
    assert example["main"](["--dataset", "dissertation"]) == 0
    assert "filterpy" in capsys.readouterr().out
