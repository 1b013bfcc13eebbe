"""Exports other tools read: evo reads every TUM and KITTI file the toolkit writes, and its APE
equals the comparison's ATE; the g2o DBN reads back to the same dataset."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from evo.core import metrics as evo_metrics
from evo.main_ape import ape
from evo.tools import file_interface

import dbnslam as ds
from dbnslam import compare, datasets, exports
from dbnslam.errors import DbnslamError

EVO_APE = Path(sys.executable).with_name("evo_ape")


@pytest.fixture(scope="module", params=["loop", "city-trees-1k"])
def compared(request):
    data = datasets.load(request.param)
    # the exports only: no reference check (on city-trees-1k it replaces iSAM2, test_reference)
    return data, compare.compare(data, ("ekf", "isam2"), progress=False, reference_gap_steps=0)


def _evo_ape(truth_file, est_file, align: bool) -> float:
    ref = file_interface.read_tum_trajectory_file(truth_file)
    est = file_interface.read_tum_trajectory_file(est_file)
    result = ape(ref, est, evo_metrics.PoseRelation.translation_part, align=align)
    return float(result.stats["rmse"])


def test_evo_reads_the_tum_exports_and_its_ape_is_the_ate(compared, tmp_path):
    data, cmp = compared
    truth = exports.export_truth(data, tmp_path / "truth.tum")[0]
    summary = cmp.summary
    for name, estimate in cmp.estimates.items():
        written = estimate.to_tum(tmp_path / f"{name}.tum")
        assert written == [tmp_path / f"{name}.tum", tmp_path / f"{name}.tum.cov.csv"]
        assert _evo_ape(truth, written[0], align=False) == pytest.approx(
            summary.loc[name, "ate_rmse"], rel=0, abs=1e-9
        )
        assert _evo_ape(truth, written[0], align=True) == pytest.approx(
            summary.loc[name, "ate_rmse_aligned"], rel=0, abs=1e-9
        )


def test_the_evo_ape_command_reads_them_as_written(tmp_path):
    data = datasets.load("loop")
    est = ds.ekf.run(data).estimate()
    truth = exports.export_truth(data, tmp_path / "truth.txt")[0]
    path = est.to_tum(tmp_path / "ekf.txt")[0]
    done = subprocess.run(
        [str(EVO_APE), "tum", str(truth), str(path), "--no_warnings"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    rmse = float(next(ln.split()[1] for ln in done.stdout.splitlines() if "rmse" in ln))
    err = np.linalg.norm(est.pose_mean[:, :2] - data.truth.poses[:, :2], axis=1)
    assert rmse == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-5)  # evo prints 6 digits


def test_tum_rows_are_the_pose_and_its_yaw_quaternion(tmp_path):
    est = ds.ekf.run(datasets.load("loop")).estimate()
    path = est.to_tum(tmp_path / "ekf.tum")[0]
    traj = file_interface.read_tum_trajectory_file(path)
    assert np.array_equal(traj.timestamps, est.pose_ids.astype(float))
    assert np.allclose(traj.positions_xyz[:, :2], est.pose_mean[:, :2], rtol=0, atol=1e-12)
    assert np.all(traj.positions_xyz[:, 2] == 0)
    yaw = np.array([np.arctan2(R[1, 0], R[0, 0]) for R in traj.poses_se3])
    assert np.allclose(ds.spatial.wrap_angle(yaw - est.pose_mean[:, 2]), 0, atol=1e-12)
    cov = np.loadtxt(path.with_name(path.name + ".cov.csv"), delimiter=",", skiprows=3)
    assert np.array_equal(cov[:, 0], est.pose_ids)
    iu = np.triu_indices(3)
    assert np.allclose(cov[:, 1:], est.pose_cov[:, iu[0], iu[1]], rtol=1e-15, atol=0)


def test_evo_reads_the_kitti_export_as_the_same_poses(tmp_path):
    data = datasets.load("loop")
    path = exports.export_truth(data, tmp_path / "truth.kitti", "kitti")[0]
    poses = file_interface.read_kitti_poses_file(path).poses_se3
    tum = file_interface.read_tum_trajectory_file(
        exports.export_truth(data, tmp_path / "truth.tum")[0]
    ).poses_se3
    assert len(poses) == data.num_poses
    assert np.allclose(np.array(poses), np.array(tum), rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["loop", "victoria-park-1k", "city-trees-1k"])
def test_the_g2o_dbn_reads_back_as_the_same_dataset(name, tmp_path):
    data = datasets.load(name)
    if name == "loop":  # a prior that is not zero goes through EDGE_PRIOR_SE2
        assert np.any(data.prior_cov != 0)
    path = exports.export_dataset(data, tmp_path / f"{name}.g2o")[0]
    back = datasets.read_g2o(path)
    assert np.array_equal(back.pose_ids, data.pose_ids)
    assert np.array_equal(back.measurement_step, data.measurement_step)
    assert np.array_equal(back.measurement_landmark, data.measurement_landmark)
    for field in ("prior_mean", "odometry", "measurement_value"):
        assert np.array_equal(getattr(back, field), getattr(data, field)), field
    for field in ("prior_cov", "odometry_cov", "measurement_cov"):
        a, b = getattr(back, field), getattr(data, field)
        # the file holds the information in the relative pose's frame (a rotation of Q^-1):
        # back to Q, exact up to float64 round-off of the rotations, relative to |Q|
        scale = np.abs(b).max(axis=(-2, -1), keepdims=True)
        assert np.all(np.abs(a - b) <= 8 * np.finfo(float).eps * scale), field
    # the same problem: both graphs give the same error wherever they are evaluated (the
    # covariances equal to round-off: relative 1e-12)
    graph_a, values = ds.graph.build(data)
    graph_b, _ = ds.graph.build(back)
    assert graph_b.error(values) == pytest.approx(graph_a.error(values), rel=1e-12)


def test_an_export_never_replaces_a_users_file_and_replaces_its_own(tmp_path):
    data = datasets.load("loop")
    user = tmp_path / "mine.tum"
    user.write_text("1 2 3 4 5 6 7 8\n")
    with pytest.raises(DbnslamError, match="mine.tum: exists and is not a file dbnslam wrote"):
        exports.export_truth(data, user)
    assert user.read_text() == "1 2 3 4 5 6 7 8\n"
    sidecar = tmp_path / "ekf.tum.cov.csv"
    sidecar.write_text("my notes\n")
    est = ds.ekf.run(data).estimate()
    with pytest.raises(DbnslamError, match="ekf.tum.cov.csv: exists"):
        est.to_tum(tmp_path / "ekf.tum")
    assert not (tmp_path / "ekf.tum").exists()  # nothing half-written
    sidecar.unlink()
    first = est.to_tum(tmp_path / "ekf.tum")
    again = est.to_tum(tmp_path / "ekf.tum")  # its own files: replaced
    assert first == again


def test_an_estimate_without_covariance_exports_tum_without_a_sidecar(tmp_path):
    est = ds.ekf.run(datasets.load("loop")).estimate()
    est.to_tum(tmp_path / "e.tum")
    nan = ds.Estimate(
        name="no-cov",
        distribution="filtering",
        pose_ids=est.pose_ids,
        pose_mean=est.pose_mean,
        pose_cov=np.full_like(est.pose_cov, np.nan),
        landmark_ids=est.landmark_ids,
        landmark_mean=est.landmark_mean,
        landmark_cov=est.landmark_cov,
    )
    assert nan.to_tum(tmp_path / "e.tum") == [tmp_path / "e.tum"]
    assert not (tmp_path / "e.tum.cov.csv").exists()  # the stale sidecar went with it


def test_bad_exports_are_named(tmp_path):
    data = datasets.load("loop")
    est = ds.ekf.run(data).estimate()
    with pytest.raises(DbnslamError, match="unknown format 'csv'; choose from tum"):
        exports.export_estimate(est, tmp_path / "a", "csv")
    with pytest.raises(DbnslamError, match="has no ground truth"):
        exports.export_truth(datasets.load("victoria-park-1k"), tmp_path / "t.tum")
    with pytest.raises(DbnslamError, match="g2o holds a dataset's DBN"):
        exports.export_estimate(est, tmp_path / "a.g2o", "g2o")
    with pytest.raises(DbnslamError, match="timestamps must increase"):
        exports.export_estimate(est, tmp_path / "a.tum", stamps=np.zeros(est.num_poses))
    assert not list(tmp_path.iterdir())


def test_the_export_command_writes_each_kind_and_names_what_is_wrong(tmp_path, capsys):
    from dbnslam import cli

    out = tmp_path / "ekf.tum"
    assert cli.main(["export", "--dataset", "loop", "--estimator", "ekf", "--out", str(out)]) == 0
    assert capsys.readouterr().out.split() == [str(out), str(out) + ".cov.csv"]
    saved = tmp_path / "ekf.npz"
    data = datasets.load("loop")
    ds.ekf.run(data).estimate().save(saved)
    k = tmp_path / "ekf.kitti"
    args = ["export", "--estimate", f"mine={saved}", "--format", "kitti", "--out", str(k)]
    assert cli.main(args) == 0
    assert len(file_interface.read_kitti_poses_file(k).poses_se3) == data.num_poses
    g = tmp_path / "loop.g2o"
    assert cli.main(["export", "--dataset", "loop", "--format", "g2o", "--out", str(g)]) == 0
    assert datasets.read_g2o(g).num_measurements == data.num_measurements
    capsys.readouterr()
    bad = {
        ("--dataset", "loop", "--format", "csv", "--truth"): "unknown format 'csv'; choose from",
        ("--dataset", "loop"): "say what to export as tum: --estimator NAME, --truth",
        ("--dataset", "loop", "--truth", "--estimator", "ekf"): "--estimator or --truth, not both",
        ("--estimate", f"mine={saved}", "--truth"): "go with --dataset, not --estimate",
        ("--dataset", "victoria-park-1k", "--truth"): "has no ground truth",
        ("--dataset", "loop", "--truth", "--format", "g2o"): "suffix says tum but --format is g2o",
    }
    for extra, message in bad.items():
        assert cli.main(["export", *extra, "--out", str(tmp_path / "x.tum")]) == 1, extra
        err = capsys.readouterr().err
        assert err.startswith("dbnslam: error: ") and message in err and err.count("\n") == 1
    user = tmp_path / "notes.txt"
    user.write_text("mine\n")
    assert cli.main(["export", "--dataset", "loop", "--truth", "--out", str(user)]) == 1
    assert "notes.txt: exists and is not a file dbnslam wrote" in capsys.readouterr().err
    assert user.read_text() == "mine\n"
    assert not (tmp_path / "x.tum").exists()
