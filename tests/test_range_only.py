"""Range-only SLAM: the range sensor, the shared delayed initialization (trilateration), both
estimators on simulated beacons, and the Plaza data sets read from the gtsam wheel."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from helpers import point, pose
from hypothesis import assume, given
from scipy import stats
from scipy.io import savemat

from dbnslam import cli, compare, datasets, ekf, graph, models, spatial
from dbnslam.errors import DatasetError, EKFOptionError, ModelError
from dbnslam.trilateration import trilaterate

RANGE = models.RangeSensor()


@given(x=pose, m=point)
def test_range_is_gtsam_pose2_range(x, m):
    assume(np.hypot(*(np.asarray(m) - np.asarray(x)[:2])) > 0.1)
    assert RANGE.predict(x, m)[0] == pytest.approx(gtsam.Pose2(*map(float, x)).range(m), abs=1e-9)


def test_one_range_cannot_place_a_landmark():
    with pytest.raises(ModelError, match="a range alone cannot place a landmark"):
        RANGE.inverse(np.zeros(3), np.array([2.0]))


BEACON = np.array([3.0, 4.0])


def _arc(n=12, radius=6.0, span=2.0):
    a = np.linspace(0.0, span, n)
    return np.column_stack([radius * np.cos(a), radius * np.sin(a) - 8.0])


def test_exact_ranges_place_the_beacon_exactly():
    p = _arc()
    fit = trilaterate(p, np.hypot(*(BEACON - p).T), np.full(len(p), 0.01))
    assert fit is not None and np.allclose(fit.mean, BEACON, atol=1e-9)


def test_a_straight_path_leaves_the_mirror_image_undecided():
    # from a straight line, the beacon and its mirror image fit the ranges equally well
    p = np.column_stack([np.linspace(0.0, 10.0, 20), np.zeros(20)])
    assert trilaterate(p, np.hypot(*(BEACON - p).T), np.full(20, 0.01)) is None
    assert trilaterate(p[:2], np.hypot(*(BEACON - p[:2]).T), np.full(2, 0.01)) is None


@pytest.mark.slow
def test_the_fit_covariance_is_the_monte_carlo_spread():
    rng = np.random.default_rng(0)
    p, sigma = _arc(), 0.2
    true = np.hypot(*(BEACON - p).T)
    fits = [
        trilaterate(p, true + sigma * rng.standard_normal(len(p)), np.full(len(p), sigma**2))
        for _ in range(400)
    ]
    means = np.array([f.mean for f in fits])
    cov = np.mean([f.cov for f in fits], axis=0)
    # first-order covariance against 400 draws: each variance within its chi-square interval
    n = len(means)
    for i in range(2):
        lo, hi = stats.chi2.ppf([0.0005, 0.9995], n - 1) / (n - 1)
        assert lo < np.var(means[:, i], ddof=1) / cov[i, i] < hi


@pytest.fixture(scope="module")
def beacons():
    return datasets.simulate("loop", sensor="range", max_range=20.0, seed=1)


def test_range_only_simulation_follows_the_sensor_model(beacons):
    t = beacons.truth
    m = np.array([t.landmark(j) for j in beacons.measurement_landmark])
    e = beacons.measurement_value[:, 0] - RANGE.predict(t.poses[beacons.measurement_step], m)[:, 0]
    s2 = beacons.measurement_cov[:, 0, 0]
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], len(e))
    assert lo < np.sum(e**2 / s2) < hi


def test_noise_free_at_truth_the_range_only_ekf_never_moves():
    data = datasets.simulate("loop", sensor="range", max_range=20.0, noise=False)
    result = ekf.run(data)
    assert len(result.landmark_ids) == data.num_landmarks
    assert np.allclose(result.pose_mean, data.truth.poses, atol=1e-9)
    truth = np.array([data.truth.landmark(j) for j in result.landmark_ids])
    assert np.allclose(result.landmark_mean, truth, atol=1e-9)
    assert np.allclose(result.nis[result.nis_dof > 0], 0.0, atol=1e-12)


def test_range_only_needs_known_association(beacons):
    with pytest.raises(EKFOptionError, match="range-only data need known association"):
        ekf.run(beacons, ekf.EKFOptions(association="jcbb"))


@pytest.mark.slow
def test_the_smoothers_reach_gtsams_own_optimum_on_ranges(beacons):
    batch = graph.smooth(beacons, "batch")
    fg, start = graph.build(beacons)
    theirs = gtsam.LevenbergMarquardtOptimizer(fg, start, gtsam.LevenbergMarquardtParams())
    optimum = theirs.optimize()
    assert batch.error == pytest.approx(fg.error(optimum), rel=1e-9)
    # iSAM2 holds each beacon's ranges back until they place it, then ends at that optimum up
    # to its one Gauss-Newton step per update: within a tenth of a standard deviation of it
    inc = graph.smooth(beacons, "isam2")
    e = inc.pose_mean - batch.pose_mean
    e[:, 2] = spatial.wrap_angle(e[:, 2])
    assert np.einsum("ki,kij,kj->k", e, np.linalg.inv(batch.pose_cov), e).max() < 0.01
    where = [list(batch.landmark_ids).index(j) for j in inc.landmark_ids]
    e = inc.landmark_mean - batch.landmark_mean[where]
    assert np.einsum("ki,kij,kj->k", e, np.linalg.inv(batch.landmark_cov[where]), e).max() < 0.01


def test_the_smoother_is_consistent_on_simulated_beacons(beacons):
    # the final joint of the batch smoother against the truth: chi-square with 3 + 2L dof
    batch = graph.smooth(beacons, "batch")
    j = batch.final
    truth = np.concatenate(
        [beacons.truth.poses[-1], *[beacons.truth.landmark(i) for i in j.landmark_ids]]
    )
    e = truth - j.mean
    e[2] = spatial.wrap_angle(e[2])
    assert e @ np.linalg.solve(j.cov, e) < stats.chi2.ppf(0.999, len(e))


PLAZA = {n: datasets.gtsam_data_file(f"{n.capitalize()}_.mat") for n in ("plaza1", "plaza2")}


@pytest.mark.parametrize("name", ["plaza1", "plaza2"])
def test_plaza_sizes_odometry_and_truth(name):
    data = datasets.load(name)
    from scipy.io import loadmat

    mat = loadmat(PLAZA[name])
    assert data.num_poses == len(mat["GT"]) and data.num_measurements == len(mat["TD"])
    assert (
        sorted(data.landmark_ids) == sorted(mat["TL"][:, 0].astype(int)) and data.sensor == "range"
    )
    # independent of how the heading was aligned: where the robot moves, the true motion in
    # the frame of the true pose is the odometry's distance straight ahead
    rel = spatial.tail_to_tail(data.truth.poses[:-1], data.truth.poses[1:])
    moving = data.odometry[:, 0] > 0.1
    assert np.median(np.abs(rel[moving, 0] - data.odometry[moving, 0])) < 0.01
    assert np.median(np.abs(rel[moving, 1])) < 0.02
    # each range goes to the pose nearest in time
    times = mat["GT"][:, 0]
    order = np.argsort(np.argsort(mat["TD"][:, 0], kind="stable"), kind="stable")
    gap = np.abs(times[data.measurement_step] - np.sort(mat["TD"][:, 0], kind="stable"))
    assert gap.max() <= np.diff(times).max() / 2 + 1e-9 and len(order) == data.num_measurements


def test_plaza_noise_comes_from_the_truth_and_explains_it():
    data = datasets.load("plaza2")
    meta = data.metadata
    assert "truth" in meta["noise"]
    t = data.truth
    m = np.array([t.landmark(j) for j in data.measurement_landmark])
    e = data.measurement_value[:, 0] - RANGE.predict(t.poses[data.measurement_step], m)[:, 0]
    # the scaled ranges are unbiased against the surveyed beacons
    assert abs(e.mean()) < 4 * meta["range_sigma"] / np.sqrt(len(e))
    # one scale for every beacon: a free fit (slope and offset) per beacon finds the same
    raw = data.measurement_value[:, 0] * meta["range_scale"]
    true = RANGE.predict(t.poses[data.measurement_step], m)[:, 0]
    for j in data.landmark_ids:
        mine = data.measurement_landmark == j
        slope, offset = np.polyfit(true[mine], raw[mine], 1)
        assert abs(slope - meta["range_scale"]) < 0.01 and abs(offset) < 0.3


def test_plaza_variables_are_named_when_missing_or_misshapen(tmp_path):
    from scipy.io import loadmat

    mat = {k: v for k, v in loadmat(PLAZA["plaza2"]).items() if not k.startswith("__")}
    bad = tmp_path / "bad.mat"
    savemat(bad, {k: v for k, v in mat.items() if k != "TL"})
    with pytest.raises(DatasetError, match=rf"^{bad}: variable 'TL' is missing$"):
        datasets.load(bad)
    savemat(bad, {**mat, "TD": mat["TD"][:, :3]})
    with pytest.raises(
        DatasetError, match=r"variable 'TD' must have shape \(n, 4\), got \(1816, 3\)"
    ):
        datasets.load(bad)
    td = mat["TD"].copy()
    td[7, 2] = 9
    savemat(bad, {**mat, "TD": td})
    with pytest.raises(DatasetError, match=r"variable 'TD' row 8: beacon 9 is not in 'TL'"):
        datasets.load(bad)
    (tmp_path / "text.mat").write_text("not a mat file")
    with pytest.raises(DatasetError, match="not a readable MATLAB file"):
        datasets.load(tmp_path / "text.mat")


@pytest.mark.slow
def test_datasets_lists_plaza_with_ground_truth(capsys):
    assert cli.main(["datasets"]) == 0
    out = capsys.readouterr().out
    for name in ("plaza1", "plaza2"):
        line = next(row for row in out.splitlines() if row.startswith(name + " "))
        assert " range " in line and line.split()[-1] == "yes"


@pytest.mark.slow
def test_fixed_lag_holds_only_the_ranges_of_its_window(beacons):
    # ranges from poses that left the window cannot be added; each beacon is still placed
    # from those inside it, and the last pose stays consistent with the truth
    lag = graph.smooth(beacons, "fixed-lag", params=graph.FixedLagParams(lag=10))
    assert sorted(lag.landmark_ids) == sorted(beacons.landmark_ids)
    e = beacons.truth.poses[-1] - lag.pose_mean[-1]
    e[2] = spatial.wrap_angle(e[2])
    assert e @ np.linalg.solve(lag.pose_cov[-1], e) < stats.chi2.ppf(0.999, 3)


@pytest.mark.parametrize("known", [True, False], ids=["known-ids", "true-association-only"])
def test_range_only_data_round_trip_through_the_csv_dataset_format(tmp_path, known):
    data = datasets.simulate("loop", sensor="range", steps=30, known_association=known)
    path = datasets.write_csv_dataset(data, tmp_path / "ranges.csv")
    back = datasets.read_csv_dataset(path)
    assert back.sensor == "range" and back.measurement_value.shape == (data.num_measurements, 1)
    for field in ("measurement_value", "measurement_cov", "measurement_landmark", "odometry"):
        assert np.array_equal(getattr(back, field), getattr(data, field)), field
    assert np.array_equal(back.truth.association, data.truth.association)
    text = path.read_text().splitlines()
    row = next(line for line in text if line.startswith("measurement,"))
    assert row.split(",")[7:12] == ["", "", "", "", ""]  # v1 and c11 only


def test_a_plaza_comparison_is_saved_and_loaded_with_the_same_tables(tmp_path):
    data = datasets.load("plaza2").prefix(300)
    cmp = compare.compare(data, progress=False)  # no exact-reference gap on ranges: skipped
    assert "error_gap_max" not in cmp.summary
    back = compare.Comparison.load(cmp.save(tmp_path / "plaza"))
    numbers = cmp.summary.select_dtypes("number").columns
    np.testing.assert_array_equal(back.summary[numbers], cmp.summary[numbers])
    assert back.data.sensor == "range" and len(back.per_step) == len(cmp.per_step)


@pytest.mark.slow
@pytest.mark.parametrize(
    "world, options",
    [("loop", {"max_range": 20.0}), ("loop", {}), ("esde", {})],
)
def test_cloning_makes_the_range_only_ekf_the_smoother_on_noise_free_data(world, options):
    # started at the truth, noise-free: both linearize at the truth, so with every range used
    # once and the correlations kept the EKF is the smoother (the exactness test of DESIGN.md)
    data = datasets.simulate(world, sensor="range", noise=False, **options)
    cloned = ekf.run(data, ekf.EKFOptions(range_initialization="cloning"))
    isam2 = graph.smooth(data, "isam2")
    batch = graph.smooth(data, "batch")
    est, ref = cloned.estimate(), isam2.estimate()
    assert set(cloned.landmark_ids.tolist()) == set(isam2.landmark_ids.tolist())
    np.testing.assert_allclose(est.pose_cov, ref.pose_cov, rtol=0, atol=1e-8)
    joint = batch.final.reordered(cloned.landmark_ids)
    np.testing.assert_allclose(cloned.final.cov, joint.cov, rtol=0, atol=1e-8)
    # the fit-and-insert initialization is not: it drops correlations and buffered ranges
    fitted = ekf.run(data)
    assert np.abs(fitted.final.cov - batch.final.reordered(fitted.landmark_ids).cov).max() > 1e-3


def test_clones_stay_out_of_what_the_filter_reports():
    data = datasets.simulate("loop", sensor="range", noise=False).prefix(12)
    stepper = ekf.Stepper(data, ekf.EKFOptions(range_initialization="cloning"))
    for view in stepper:  # while beacons wait, their clones are in the state, never reported
        assert np.all(view.landmark_ids >= 0)
        assert view.joint.cov.shape == (3 + 2 * len(view.landmark_ids),) * 2
    result = ekf.run(data, ekf.EKFOptions(range_initialization="cloning"))
    assert np.all(result.landmark_ids >= 0)


def test_an_unknown_range_initialization_is_named():
    with pytest.raises(EKFOptionError, match="unknown range_initialization 'magic'"):
        ekf.EKFOptions(range_initialization="magic")
