"""compare(): tables, the EKF-against-smoother columns, figures, the report, Monte Carlo, CLI."""

from __future__ import annotations

import copy
import pickle
import re
from concurrent.futures import ThreadPoolExecutor

import matplotlib
import numpy as np
import pandas as pd
import pytest
from scipy import stats

matplotlib.use("Agg")

from dbnslam import cli, compare, datasets, ekf, plotting  # noqa: E402
from dbnslam.compare import figures  # noqa: E402


@pytest.fixture(scope="module")
def loop_cmp():
    return compare.compare(datasets.load("loop"))


def test_tables_have_a_row_per_estimator_step_and_landmark(loop_cmp):
    data = loop_cmp.data
    assert list(loop_cmp.summary.index) == ["ekf", "isam2", "batch"]
    assert len(loop_cmp.per_step) == 3 * data.num_poses
    assert len(loop_cmp.landmarks) == 3 * 24
    ps = loop_cmp.per_step
    assert set(ps.loc[ps.estimator == "isam2", "distribution"]) == {"filtering"}
    assert set(ps.loc[ps.estimator == "batch", "distribution"]) == {"smoothed"}
    s = loop_cmp.summary
    assert s.loc["ekf", "reference"] == "truth"
    lo, hi = s.loc["ekf", ["pose_nees_lo", "pose_nees_hi"]]
    assert lo < 3 < hi
    # the EKF's per-step NEES is recomputed independently here from its own arrays
    r = loop_cmp.results["ekf"]
    e = data.truth.poses - r.pose_mean
    e[:, 2] = (e[:, 2] + np.pi) % (2 * np.pi) - np.pi
    mine = np.einsum("ki,kij,kj->k", e, np.linalg.pinv(r.pose_cov), e)
    assert np.allclose(ps.loc[ps.estimator == "ekf", "nees"], mine)


def test_noise_free_ekf_and_smoother_are_the_same_gaussian():
    # theory (the exactness test): identical joints, so KL 0, Mahalanobis 0, ratios 1
    data = datasets.simulate("loop", noise=False)
    s = compare.compare(data).summary.loc["ekf"]
    assert s["joint_kl"] == pytest.approx(0.0, abs=1e-8)
    assert s["mahalanobis_max"] == pytest.approx(0.0, abs=1e-6)
    assert s["cov_ratio_min"] == pytest.approx(1.0, abs=1e-7)
    assert s["cov_ratio_max"] == pytest.approx(1.0, abs=1e-7)


def test_without_truth_the_batch_smoother_is_the_reference():
    cmp = compare.compare(datasets.load("victoria-park").prefix(400))
    assert set(cmp.summary["reference"]) == {"batch smoother"}
    assert cmp.summary.loc["batch", "ate_rmse"] == pytest.approx(0.0, abs=1e-12)
    assert "pose_nees" not in cmp.summary


def test_unknown_association_replays_the_ekf_log():
    # the smoothers replay the EKF's association; where it found every true pairing, they
    # must solve the very graph of the known-id run: the same metrics, to rounding
    data = datasets.simulate("loop", known_association=False, measurement_sigma=(0.05, 0.05))
    known = datasets.simulate("loop", measurement_sigma=(0.05, 0.05))
    np.testing.assert_array_equal(data.measurement_value, known.measurement_value)
    cmp = compare.compare(data, ("isam2", "batch"), options={"ekf": ekf.EKFOptions(gate=0.999)})
    assert list(cmp.summary.index) == ["isam2", "batch"]
    reference = compare.compare(known, ("isam2", "batch")).summary
    for column in ("ate_rmse", "landmark_rmse", "pose_nees", "landmark_nees"):
        assert cmp.summary.loc["batch", column] == pytest.approx(
            reference.loc["batch", column], rel=1e-9
        )


def test_bad_estimator_is_named():
    with pytest.raises(compare.CompareError, match=r"unknown estimators \[.fastslam.\]"):
        compare.compare(datasets.load("dissertation"), ("ekf", "fastslam"))


def test_plot_functions_draw_into_the_given_axes(loop_cmp):
    fig, axes = matplotlib.pyplot.subplots(1, 3)
    assert figures.plot_trajectories_on_axes(axes[0], loop_cmp) is axes[0]
    ellipses = sum(len(c.get_offsets()) for c in axes[0].collections)
    assert len(axes[0].lines) >= 4 and ellipses >= 3 * 24  # every landmark of 3 estimates
    ps = loop_cmp.per_step
    assert (
        figures.plot_nees_on_axes(
            axes[1], np.arange(101), {"ekf": ps.loc[ps.estimator == "ekf", "nees"]}
        )
        is axes[1]
    )
    assert plotting.plot_covariance_on_axes(axes[2], np.eye(3), "I") is axes[2]
    matplotlib.pyplot.close(fig)
    figs = loop_cmp.figures()
    assert set(figs) == {
        "trajectories",
        "nees",
        "covariances",
        "information",
        "fill_in",
        "bayes_tree",
    }
    for f in figs.values():
        matplotlib.pyplot.close(f)


@pytest.mark.slow
def test_report_is_written_atomically(loop_cmp, tmp_path, monkeypatch):
    out = tmp_path / "report"
    compare.write_report(loop_cmp, out)
    names = {p.name for p in out.iterdir()}
    assert {
        "summary.csv",
        "per_step.csv",
        "landmarks.csv",
        "report.md",
        "trajectories.png",
    } <= names
    assert "![trajectories](trajectories.png)" in (out / "report.md").read_text()
    good = (out / "summary.csv").read_text()

    def broken(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", broken)
    with pytest.raises(KeyboardInterrupt):
        compare.write_report(loop_cmp, out)
    assert (out / "summary.csv").read_text() == good  # the earlier report is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]  # no temporary left


# ------------------------------------------------------------------------- Monte Carlo

MC = {"world": "loop", "runs": 4, "seed": 7, "steps": 40, "laps": 1}


@pytest.mark.slow
def test_monte_carlo_same_seed_same_numbers_whatever_the_executor():
    serial = compare.monte_carlo(**MC, executor="serial")
    with ThreadPoolExecutor(2) as pool:
        threads = compare.monte_carlo(**MC, executor=pool)
    processes = compare.monte_carlo(**MC)
    for other in (threads, processes):
        for name in ("ekf", "isam2"):
            assert np.array_equal(serial.nees[name], other.nees[name])
    assert serial.nees["ekf"].shape == (4, 41)
    different = compare.monte_carlo(**{**MC, "seed": 8}, executor="serial")
    assert not np.allclose(different.nees["ekf"], serial.nees["ekf"])


@pytest.mark.slow
def test_monte_carlo_on_a_local_dask_cluster():
    import distributed  # in the test extra

    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        on_dask = compare.monte_carlo(**MC, executor=client)
    serial = compare.monte_carlo(**MC, executor="serial")
    for name in ("ekf", "isam2"):
        assert np.array_equal(serial.nees[name], on_dask.nees[name])


def test_monte_carlo_rejects_bad_options():
    with pytest.raises(compare.CompareError, match="runs must be an integer >= 1"):
        compare.monte_carlo("loop", runs=0)
    with pytest.raises(compare.CompareError, match=r"unknown estimators \[.fastslam.\]"):
        compare.monte_carlo("loop", runs=2, estimators=("fastslam",))
    with pytest.raises(compare.CompareError, match="nothing to compare"):
        compare.monte_carlo("loop", runs=2, estimators=())
    with pytest.raises(compare.CompareError, match=r"confidence must be in \(0, 1\)"):
        compare.monte_carlo("loop", runs=2, confidence=1.5)
    with pytest.raises(datasets.DatasetError, match="unknown options"):
        compare.monte_carlo("loop", runs=2, radus=3)


# -------------------------------------------------------------------------------- CLI


@pytest.mark.slow
def test_cli_compare_prints_the_summary_and_writes_the_report(tmp_path, capsys):
    assert cli.main(["compare", "--out", str(tmp_path / "r"), "--no-progress", "--jobs", "2"]) == 0
    out = capsys.readouterr().out
    assert "reference: truth" in out and "joint_kl" in out
    assert (tmp_path / "r" / "report.md").is_file()
    # where the time went, one line: each estimator, the rest of compare, the report's figures
    # and its tables and pages
    (split,) = [line for line in out.splitlines() if line.startswith("time: ")]
    parts = dict(p.rsplit(" ", 2)[0:2] for p in split[len("time: ") :].split(", "))
    assert list(parts)[:3] == ["ekf", "isam2", "batch"], split
    assert list(parts)[3:] == ["references and metrics", "figures", "tables and pages"], split
    assert all(float(v) >= 0 for v in parts.values())
    assert "isam2 ran in a process of its own, beside the others (--jobs)" in out
    # the wait for it is said apart, not counted as references and metrics
    (waited,) = re.findall(r"this process then waited ([0-9.]+) s for it", out)
    assert float(waited) >= 0


def test_cli_compare_errors_are_one_line(tmp_path, capsys):
    assert cli.main(["compare", "--dataset", "nope", "--out", str(tmp_path / "r")]) == 1
    assert cli.main(["compare", "--dataset", "victoria-park", "--runs", "3"]) == 1
    assert cli.main(["compare", "--out", str(tmp_path / "no" / "such" / "r")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("dbnslam: error: ") for line in err)
    assert "--runs needs a simulated world" in err[1]
    assert not (tmp_path / "r").exists()


# ------------------------------------------------------------------- keeping comparisons


@pytest.mark.parametrize("known", [True, False, "hidden"])
def test_a_saved_comparison_loads_with_the_same_tables(tmp_path, known):
    if known == "hidden":  # real data whose ids are hidden: they are the scores' labels
        data = datasets.load("victoria-park-1k").without_association()
    elif known:
        data = datasets.load("loop")
    else:
        data = datasets.simulate("loop", known_association=False, measurement_sigma=(0.05, 0.05))
    # an EKF option kept with it; the gate only where the association is by distance
    kept = ekf.EKFOptions(gate=0.999) if known is False else ekf.EKFOptions(batch=False)
    cmp = compare.compare(data, ("ekf", "isam2", "batch"), options={"ekf": kept})
    out = cmp.save(tmp_path / "kept")
    back = compare.Comparison.load(out)
    pd.testing.assert_frame_equal(back.summary, cmp.summary)
    pd.testing.assert_frame_equal(back.per_step, cmp.per_step)
    pd.testing.assert_frame_equal(back.landmarks, cmp.landmarks)
    assert back.references == cmp.references and back.reference == cmp.reference
    assert (back.association is None) == (known is True)
    if known == "hidden":
        assert cmp.summary["da_correct"].notna().all()
    drawn = {"trajectories", "nees"} if data.truth is not None else {"trajectories"}
    assert set(back.figures(["trajectories", "nees"])) == drawn  # NEES needs the truth
    with pytest.raises(compare.CompareError, match="not a saved comparison"):
        compare.Comparison.load(tmp_path)


def test_results_and_comparisons_pickle_and_deep_copy(loop_cmp):
    for obj in (loop_cmp, loop_cmp.data, *loop_cmp.results.values(), *loop_cmp.estimates.values()):
        back = pickle.loads(pickle.dumps(obj))
        assert type(back) is type(obj)
        copy.deepcopy(obj)
    back = pickle.loads(pickle.dumps(loop_cmp))
    pd.testing.assert_frame_equal(back.summary, loop_cmp.summary)
    assert back.results["batch"].gtsam == {}  # GTSAM objects are left out
    assert np.array_equal(back.results["batch"].final.cov, loop_cmp.results["batch"].final.cov)
    assert np.array_equal(back.data.landmark_ids, loop_cmp.data.landmark_ids)


def test_single_run_nees_band_is_one_steps_and_the_share_outside_it(loop_cmp):
    # one run: the band of a single step's NEES (chi-square 3 / 2 dof), not of the steps'
    # mean, and the share outside it recomputed from the per-step table
    s, ps = loop_cmp.summary, loop_cmp.per_step
    assert s.loc["batch", ["pose_nees_lo", "pose_nees_hi"]].tolist() == pytest.approx(
        stats.chi2.ppf([0.025, 0.975], 3).tolist()
    )
    assert s.loc["batch", ["landmark_nees_lo", "landmark_nees_hi"]].tolist() == pytest.approx(
        stats.chi2.ppf([0.025, 0.975], 2).tolist()
    )
    for name in s.index:
        nees = ps.loc[(ps.estimator == name) & (ps.step >= 1), "nees"].to_numpy()
        lo, hi = stats.chi2.ppf([0.025, 0.975], 3)
        assert s.loc[name, "pose_nees_outside"] == pytest.approx(np.mean((nees < lo) | (nees > hi)))


def test_the_ellipse_collection_draws_the_same_ellipses_as_one_patch_each():
    rng = np.random.default_rng(4)
    A = rng.normal(size=(5, 2, 2))
    covs, means = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(2), rng.normal(size=(5, 2))
    fig, ax = matplotlib.pyplot.subplots()
    plotting.plot_ellipses_on_axes(ax, means, covs)
    for m, P in zip(means, covs, strict=True):
        plotting.plot_ellipse_on_axes(ax, m, P)
    (coll,) = ax.collections
    for i, patch in enumerate(ax.patches):  # full axes in both
        assert np.isclose(coll.get_widths()[i], patch.width)
        assert np.isclose(coll.get_heights()[i], patch.height)
        assert np.isclose(np.cos(np.radians(2 * (coll.get_angles()[i] - patch.angle))), 1.0)
    # and the data limits hold every ellipse: x extent sqrt(chi2 * P_xx) about the mean
    reach = np.sqrt(stats.chi2.ppf(0.95, 2) * covs[:, 0, 0])
    lo, hi = ax.dataLim.x0, ax.dataLim.x1
    assert lo <= np.min(means[:, 0] - reach) + 1e-12 and hi >= np.max(means[:, 0] + reach) - 1e-12
    matplotlib.pyplot.close(fig)
