"""The g2o export is read by GTSAM's own reader (issue 38: ``gtsam.readG2o`` returned zero
factors, without an error, stopping at the leading comment and the ``FIX`` line) and equals the
toolkit's graph; the format follows the suffix (``--out e.kitti`` wrote TUM)."""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import L, X

import dbnslam as ds
from dbnslam import cli, datasets, exports


def _worlds():
    """esde, relative-position (its landmarks relabelled 1000 + j: g2o's EDGE_SE2_XY shares
    the pose ids' number space) and range-bearing (BR: GTSAM's L(j), ids as they are)."""
    rel = datasets.simulate("esde", seed=3)
    rel = dataclasses.replace(rel, measurement_landmark=rel.measurement_landmark + 1000, truth=None)
    rb = datasets.simulate("esde", seed=4, sensor="range-bearing")
    return {"relative-position": rel, "range-bearing": rb}


def _values(data, rng, ours: bool) -> gtsam.Values:
    """The same random poses and landmarks under our keys (X(k), L(j)) or GTSAM's reader's
    (the pose id, L(j))."""
    poses = data.dead_reckoning() + rng.normal(0, 0.3, (data.num_poses, 3))
    values = gtsam.Values()
    for k, (pid, p) in enumerate(zip(data.pose_ids, poses, strict=True)):
        values.insert(X(k) if ours else int(pid), gtsam.Pose2(*p))
    for j in data.landmark_ids:
        values.insert(L(int(j)), rng.normal(0, 20, 2))
    return values


def _errors(graph, values, kind) -> np.ndarray:
    return np.sort(
        [graph.at(i).error(values) for i in range(graph.size()) if isinstance(graph.at(i), kind)]
    )


@pytest.mark.parametrize("sensor", ["relative-position", "range-bearing"])
def test_gtsams_reader_reads_every_pose_edge_and_its_sightings(tmp_path, sensor):
    data = _worlds()[sensor]
    (path,) = exports.export_dataset(data, tmp_path / "dbn.g2o")
    graph, initial = gtsam.readG2o(str(path), False)
    poses = [k for k in initial.keys() if gtsam.Symbol(k).chr() == 0]
    assert len(poses) == data.num_poses
    dead = data.dead_reckoning()
    for k, pid in enumerate(data.pose_ids):
        assert np.allclose(initial.atPose2(int(pid)).translation(), dead[k, :2], atol=1e-9)
    ours, _ = ds.graph.build(data)
    rng = np.random.default_rng(0)
    theirs_at, ours_at = _values(data, rng, False), _values(data, np.random.default_rng(0), True)
    between = _errors(graph, theirs_at, gtsam.BetweenFactorPose2)
    assert len(between) == data.num_poses - 1
    np.testing.assert_allclose(
        between, _errors(ours, ours_at, gtsam.BetweenFactorPose2), rtol=1e-9, atol=1e-12
    )
    if sensor == "range-bearing":  # GTSAM's reader knows BR: every sighting, the same factor
        sightings = _errors(graph, theirs_at, gtsam.BearingRangeFactor2D)
        assert len(sightings) == data.num_measurements
        np.testing.assert_allclose(
            sightings, _errors(ours, ours_at, gtsam.BearingRangeFactor2D), rtol=1e-9, atol=1e-12
        )
    else:  # it knows no relative-position sighting (documented); the landmarks' guesses it reads
        landmarks = [k for k in initial.keys() if gtsam.Symbol(k).chr() == ord("l")]
        assert len(landmarks) == data.num_landmarks
    # and our own reader gives the dataset back
    back = datasets.read_g2o(path)
    assert back.sensor == data.sensor
    np.testing.assert_allclose(back.measurement_value, data.measurement_value, atol=1e-12)
    np.testing.assert_allclose(back.measurement_cov, data.measurement_cov, rtol=1e-9)


def test_an_exact_prior_is_fixed_after_the_edges(tmp_path):
    data = _worlds()["relative-position"]
    exact = dataclasses.replace(data, prior_cov=np.zeros((3, 3)))
    (path,) = exports.export_dataset(exact, tmp_path / "fixed.g2o")
    lines = path.read_text().splitlines()
    assert lines[-3].startswith("FIX ") and all(ln.startswith("# ") for ln in lines[-2:])
    graph, _ = gtsam.readG2o(str(path), False)
    assert graph.size() == data.num_poses - 1  # every odometry edge read
    assert np.all(datasets.read_g2o(path).prior_cov == 0)


def test_the_format_follows_the_suffix(tmp_path, capsys):
    k = tmp_path / "e.kitti"
    assert cli.main(["export", "--dataset", "loop", "--truth", "--out", str(k)]) == 0
    rows = [ln for ln in k.read_text().splitlines() if not ln.startswith("#")]
    assert len(rows[0].split()) == 12  # KITTI's 3x4, not TUM's 8
    g = tmp_path / "e.g2o"
    assert cli.main(["export", "--dataset", "esde", "--out", str(g)]) == 0
    assert datasets.read_g2o(g).num_poses == datasets.load("esde").num_poses
    capsys.readouterr()
    args = ["export", "--dataset", "loop", "--truth", "--format", "tum", "--out", str(k)]
    assert cli.main(args) == 1
    assert "the suffix says kitti but --format is tum" in capsys.readouterr().err
    assert exports.format_for("e.txt") == "tum" and exports.format_for("e.txt", "kitti") == "kitti"
