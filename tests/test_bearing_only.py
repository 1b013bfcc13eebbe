"""Bearing-only SLAM: the sensor added as one registered model (models.BearingSensor), its
landmarks placed by the parallax of their rays (dbnslam.triangulation), the EKF by stochastic
cloning of the poses, the smoothers with GTSAM's BearingFactor2D held until the rays cross."""

from __future__ import annotations

import math
import re

import gtsam
import numpy as np
import pytest

from dbnslam import compare, datasets, ekf, graph, models
from dbnslam.datasets.csvdata import write_csv_dataset
from dbnslam.errors import DbnslamError, EKFOptionError, GraphError, ModelError
from dbnslam.triangulation import triangulate


def test_the_bearing_model_is_gtsams_bearing_factor_and_its_jacobians_are_derivatives():
    sensor = models.sensor_model("bearing")
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = np.r_[rng.normal(size=2) * 3, rng.uniform(-math.pi, math.pi)]
        m = rng.normal(size=2) * 4
        z, H_x, H_m = sensor.linearize(x, m)
        # GTSAM's own bearing: Pose2.bearing(Point2), the BearingFactor2D's prediction
        assert z[0] == pytest.approx(gtsam.Pose2(*x).bearing(m).theta(), abs=1e-12)
        eps = 1e-6
        for c in range(3):  # central differences, pose then landmark
            d = np.zeros(3)
            d[c] = eps
            central = sensor.residual(sensor.predict(x + d, m), sensor.predict(x - d, m))
            assert H_x[0, c] == pytest.approx(central[0] / (2 * eps), abs=1e-7)
        for c in range(2):
            d = np.zeros(2)
            d[c] = eps
            central = sensor.residual(sensor.predict(x, m + d), sensor.predict(x, m - d))
            assert H_m[0, c] == pytest.approx(central[0] / (2 * eps), abs=1e-7)
    with pytest.raises(ModelError, match="cannot place a landmark"):
        sensor.inverse(np.zeros(3), [0.1])


def test_rays_place_a_landmark_only_past_the_parallax():
    m = np.array([5.0, 2.0])

    def bearing(pose):  # noqa: E306
        return math.atan2(m[1] - pose[1], m[0] - pose[0]) - pose[2]

    near = [np.array([0.0, 0.0, 0.3]), np.array([0.1, 0.0, 0.3])]  # 0.1 m apart: ~1 degree
    far = [np.array([0.0, 0.0, 0.3]), np.array([2.0, -1.0, 0.0])]
    var = [1e-4, 1e-4]
    assert triangulate(near, [bearing(p) for p in near], var) is None
    # the angle between the rays seen from the landmark, by hand: the test's threshold
    a = [math.atan2(p[1] - m[1], p[0] - m[0]) for p in far]
    parallax = abs(a[0] - a[1])
    z = [bearing(p) for p in far]
    assert triangulate(far, z, var, min_parallax=parallax + 1e-9) is None
    placed = triangulate(far, z, var, min_parallax=parallax - 1e-9)
    np.testing.assert_allclose(placed.mean, m, atol=1e-12)
    assert placed.parallax == pytest.approx(parallax, abs=1e-12)
    behind = [far[0], np.r_[far[1][:2], math.pi]]  # the second looks away: depth < 0
    away = [z[0], bearing(behind[1]) + math.pi]
    assert triangulate(behind, away, var, min_parallax=0.0) is None
    assert triangulate(far[:1], z[:1], var[:1], min_parallax=0.0) is None  # one ray: nothing


@pytest.mark.parametrize("world", ["loop", "esde"])
def test_noise_free_at_truth_the_cloning_ekf_is_the_smoother(world):
    # started at the truth, noise-free: both linearize at the truth; with every bearing used
    # once (the clones) and the correlations kept, the EKF is iSAM2 at every step and batch
    # at the end (the exactness test of DESIGN.md), placing each landmark at the same step
    data = datasets.simulate(world, sensor="bearing", noise=False)
    filt = ekf.run(data, progress=False)
    isam2 = graph.smooth(data, "isam2", progress=False)
    batch = graph.smooth(data, "batch", initial=filt.estimate(), progress=False)
    assert sorted(filt.landmark_ids.tolist()) == sorted(isam2.landmark_ids.tolist())
    assert len(filt.landmark_ids) == data.num_landmarks
    np.testing.assert_allclose(filt.pose_mean, data.truth.poses, rtol=0, atol=1e-8)
    np.testing.assert_allclose(filt.pose_cov, isam2.filter_cov, rtol=0, atol=1e-8)
    joint = batch.final.reordered(filt.landmark_ids)
    np.testing.assert_allclose(filt.final.mean, joint.mean, rtol=0, atol=1e-8)
    np.testing.assert_allclose(filt.final.cov, joint.cov, rtol=0, atol=1e-8)
    assert np.all(filt.landmark_ids >= 0)  # the clones never reported


def test_bearing_only_data_round_trip_through_the_csv_format(tmp_path):
    data = datasets.simulate("loop", sensor="bearing", seed=5, steps=30)
    path = write_csv_dataset(data, tmp_path / "bearing.csv")
    back = datasets.load(path)
    assert back.sensor == "bearing"
    np.testing.assert_array_equal(back.measurement_value, data.measurement_value)
    np.testing.assert_array_equal(back.measurement_cov, data.measurement_cov)


def test_bearing_only_options_and_the_refusals_name_the_sensor():
    data = datasets.simulate("loop", sensor="bearing", steps=20)
    with pytest.raises(EKFOptionError, match="bearing-only data need known association"):
        ekf.run(data, ekf.EKFOptions(association="nn"), progress=False)
    with pytest.raises(EKFOptionError, match="range_initialization applies to range-only"):
        ekf.run(data, ekf.EKFOptions(range_initialization="cloning"), progress=False)


def test_a_bearing_only_comparison_runs_end_to_end(tmp_path):
    data = datasets.simulate("loop", sensor="bearing", seed=1)
    cmp = compare.compare(
        data, ("ekf", "fej-ekf", "invariant-ekf", "isam2", "batch"), progress=False
    )
    assert list(cmp.summary.index) == ["ekf", "fej-ekf", "invariant-ekf", "isam2", "batch"]
    assert np.all(np.isfinite(cmp.summary["ate_rmse"]))
    out = compare.write_report(cmp, tmp_path / "report", progress=False)
    assert (out / "report.html").exists() and (out / "summary.csv").exists()


def test_one_bearing_leaves_a_landmark_undetermined_and_the_toolkit_says_why():
    # the factor graph of step 0: each landmark has one bearing factor, so GTSAM's marginals
    # meet an indeterminant system; the toolkit explains it in the sensor's terms, and batch
    # refuses before GTSAM is asked
    data = datasets.simulate("loop", sensor="bearing", seed=0).prefix(0)
    landmarks = graph.measurement_landmarks(data)
    start = {int(j): data.truth.landmark(int(j)) for j in set(landmarks.tolist())}
    g, values = graph.build(data, initial=(data.truth.poses[:1], start))
    with pytest.raises(RuntimeError) as info:
        gtsam.Marginals(g, values)
    said = str(graph.explain_indeterminant(info.value, data, landmarks))
    assert re.search(r"under-determined near L\((\d+)\).*L\(\1\) has 1 bearing\(s\).*a ray", said)
    with pytest.raises(GraphError, match=r"its 1 bearing\(s\) cannot place it"):
        graph.smooth(data, "batch", progress=False)


def test_the_lesson_figure_follows_the_landmark_until_its_rays_cross(tmp_path):
    # (c) is the step the EKF first holds the landmark (read from ekf.run's joints, not the
    # stepper the figure uses), and (b) shows more bearings than (a)'s one
    import matplotlib

    matplotlib.use("Agg")
    from dbnslam.scenes import bearing_only_figure

    data = datasets.simulate("loop", sensor="bearing", seed=0)
    fig = bearing_only_figure(data, landmark=16)
    titles = [ax.get_title() for ax in fig.axes]
    run = ekf.run(data, joint_every=1, progress=False)
    joined = min(k for k, j in run.joints.items() if 16 in j.landmark_ids.tolist())
    assert titles[0].startswith("(a) step 0: one bearing")
    assert int(re.search(r"\(b\) step \d+: (\d+) bearings", titles[1]).group(1)) > 1
    assert titles[2].startswith(f"(c) step {joined}:") and "m16 joins" in titles[2]
    fig.savefig(tmp_path / "lesson.png")  # looked at: docs/figures/bearing_only.png
    with pytest.raises(DbnslamError, match="not bearing-only"):
        bearing_only_figure(datasets.simulate("loop", steps=5))


@pytest.mark.parametrize("method", ["fixed-lag", "batch-fixed-lag"])
def test_the_fixed_lag_smoothers_hold_bearings_too(method):
    # with a window longer than the run nothing leaves it: on noise-free data started at the
    # truth each is the cloning EKF at every step, BearingFactor2D held until the rays cross
    data = datasets.simulate("loop", sensor="bearing", seed=2, noise=False)
    filt = ekf.run(data, progress=False)
    params = {"fixed-lag": graph.FixedLagParams, "batch-fixed-lag": graph.BatchFixedLagParams}
    window = graph.smooth(data, method, params=params[method](lag=1000.0), progress=False)
    assert sorted(window.landmark_ids.tolist()) == sorted(filt.landmark_ids.tolist())
    np.testing.assert_allclose(window.filter_cov, filt.pose_cov, rtol=0, atol=1e-8)
    np.testing.assert_allclose(window.filter_mean, filt.pose_mean, rtol=0, atol=1e-8)


@pytest.mark.parametrize("sensor", ["bearing", "range"])
def test_the_stepper_walks_the_dbns_stages_while_landmarks_wait(sensor):
    # the DBN starts a landmark at its first sighting; the EKF holds it once its sightings
    # place it, and until then each sighting is an initialization stage (the sightings wait):
    # with the steps it joined (read from ekf.run's joints), the two walks are one
    data = datasets.simulate("dissertation", sensor=sensor, seed=0, duration=10, landmarks=6)
    run = ekf.run(data, joint_every=1, progress=False)
    placed_at = {}
    for k in sorted(run.joints):
        for j in run.joints[k].landmark_ids.tolist():
            placed_at.setdefault(j, k)
    walked = [(v.stage, v.step) for v in ekf.Stepper(data)]
    staged = [(s.stage, s.step) for s in graph.ekf_stage_graphs(data, placed_at=placed_at)]
    assert walked == staged
    assert staged != [(s.stage, s.step) for s in graph.ekf_stage_graphs(data)]  # it matters


def test_the_explorer_steps_through_a_bearing_only_world(tmp_path):
    # the offline page of a bearing-only world: every stage drawn, the clones of the waiting
    # bearings in the state's views
    from dbnslam.explorer import StageExplorer
    from dbnslam.explorer_page import write_explorer_page

    data = datasets.simulate("dissertation", sensor="bearing", seed=0, duration=10, landmarks=6)
    explorer = StageExplorer(data)
    waiting = [set(explorer.go_to(i).waiting) for i in range(explorer.num_stages)]
    placed = [a - b for a, b in zip(waiting[:-1], waiting[1:], strict=True)]  # clones -> map
    assert any(waiting) and any(placed)
    view = explorer.go_to(waiting.index(next(w for w in waiting if w)))
    assert not set(view.waiting) & set(view.landmark_ids.tolist())  # a clone is no landmark
    # the page of its first steps (every stage drawn: the bearings still wait in clones)
    page = write_explorer_page(data, out=tmp_path / "explorer.html", steps=3, progress=False)
    assert "dbnslam stage explorer" in page.read_text(encoding="utf-8")


def test_the_invariant_update_moves_a_heading_clone_as_an_angle():
    # a pose clone's heading is an angle, not a point: the right-invariant group step moves it
    # by its own additive correction (its error has no position coupling) and leaves its zero
    # partner at zero (the clone's position moves as a point, as a landmark does)
    from dbnslam.ekf import invariant
    from dbnslam.ekf.cloning import ClonedPoses
    from dbnslam.ekf.state import EKFState

    rng = np.random.default_rng(4)
    sensor = models.sensor_model("bearing")
    state = EKFState([1.0, 0.5, 0.3], np.diag([0.04, 0.03, 0.02]))
    state.append_landmark(7)
    state.mean[3:5] = [4.0, 2.5]
    A = rng.normal(size=(5, 5)) * 0.1
    state.cov[:5, :5] = A @ A.T + np.diag([0.04, 0.03, 0.02, 0.3, 0.2])
    clones = ClonedPoses(sensor)
    clones.add(state, 9, [0.7], [[1e-4]], 0)  # landmark 9 waits: the robot's pose cloned
    (heading,) = state.heading_ids
    h = state.landmark_start(heading)
    prior = state.mean.copy()
    z = sensor.predict(prior[:3], prior[3:5]) + 0.05
    out = invariant.update(state, sensor, z[None], np.array([[[1e-3]]]), [7])
    step = out.K @ out.innovation
    assert abs(step[h]) > 1e-6  # the clone's heading is corrected (it is correlated)
    assert state.mean[h] == pytest.approx(prior[h] + step[h], abs=1e-15)
    assert state.mean[h + 1] == 0.0 and not state.cov[h + 1].any()
