"""The Dataset schema: validation when built, views, tidy tables."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from dbnslam import datasets
from dbnslam.errors import DatasetError


@pytest.fixture(scope="module")
def loop():
    return datasets.simulate("loop", seed=2)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: {"sensor": "sonar"}, "unknown sensor 'sonar'"),
        (lambda d: {"prior_mean": [0.0, np.nan, 0.0]}, "prior_mean is not finite"),
        (lambda d: {"prior_cov": np.diag([1.0, -1.0, 1.0])}, "prior_cov is not positive semi"),
        (lambda d: {"odometry": d.odometry[:, :2]}, r"odometry must have shape \(n, 3\)"),
        (lambda d: {"odometry_cov": d.odometry_cov[:-1]}, "odometry covariances"),
        (
            lambda d: {"odometry_cov": _poke(d.odometry_cov, 7, (0, 1), 1.0)},
            r"odometry_cov\[7\] \(step 8\) is not symmetric",
        ),
        (
            lambda d: {"measurement_value": _poke(d.measurement_value, 3, (1,), np.inf)},
            r"measurement_value\[3\] is not finite",
        ),
        (
            lambda d: {"measurement_cov": _poke(d.measurement_cov, 5, (0, 0), -1.0)},
            r"measurement_cov\[5\] is not positive semi-definite",
        ),
        (lambda d: {"measurement_step": d.measurement_step[::-1]}, "not ordered by step"),
        (lambda d: {"measurement_step": d.measurement_step + 1000}, "measurement step outside"),
        (lambda d: {"pose_ids": np.zeros(d.num_poses, int)}, "pose ids are not unique"),
        (lambda d: {"measurement_landmark": np.full(d.num_measurements, -3)}, "landmark ids"),
        (lambda d: {"measurement_cov": d.measurement_cov[:-1]}, "different lengths"),
    ],
)
def test_invalid_datasets_are_refused_with_the_reason(loop, change, message):
    with pytest.raises(DatasetError, match=message):
        replace(loop, **change(loop))


def _poke(arr, i, index, value):
    out = np.array(arr)
    out[(i, *index)] = value
    return out


def test_truth_must_cover_the_measured_landmarks(loop):
    t = loop.truth
    with pytest.raises(DatasetError, match="measured but have no ground truth"):
        replace(loop, truth=replace(t, landmark_ids=t.landmark_ids + 100))
    with pytest.raises(DatasetError, match="truth has 5 poses"):
        replace(loop, truth=replace(t, poses=t.poses[:5]))


def test_arrays_are_read_only(loop):
    with pytest.raises(ValueError, match="read-only"):
        loop.odometry[0, 0] = 1.0


def test_step_view_matches_the_flat_arrays(loop):
    steps = loop.steps
    assert len(steps) == loop.num_poses and steps[0].odometry is None
    assert np.array_equal(steps[4].odometry, loop.odometry[3])
    assert sum(len(s.measurements) for s in steps) == loop.num_measurements
    sl = loop.measurement_slice(10)
    assert [m.landmark for m in steps[10].measurements] == list(loop.measurement_landmark[sl])


def test_prefix_keeps_the_first_steps_and_their_sightings(loop):
    p = loop.prefix(10)
    assert p.num_steps == 10 and p.truth.poses.shape == (11, 3)
    assert p.measurement_step.max() <= 10
    assert p.num_measurements == int(np.sum(loop.measurement_step <= 10))
    with pytest.raises(DatasetError, match="prefix of 500 steps"):
        loop.prefix(500)


def test_tidy_tables(loop):
    steps = loop.to_frame()
    assert len(steps) == loop.num_poses
    assert steps["measurements"].sum() == loop.num_measurements
    assert np.isnan(steps.loc[0, "u_x"]) and steps.loc[1, "u_x"] == loop.odometry[0, 0]
    meas = loop.to_frame("measurements")
    assert len(meas) == loop.num_measurements and meas["landmark"].dtype == pd.Int64Dtype()
    unknown = loop.without_association().to_frame("measurements")
    assert unknown["landmark"].isna().all()
    assert len(loop.to_frame("landmarks")) == 24
    with pytest.raises(DatasetError, match="unknown table"):
        loop.to_frame("poses")


def test_summary_counts(loop):
    s = loop.summary()
    assert (s["poses"], s["landmarks"], s["measurements"]) == (101, 24, loop.num_measurements)
    assert s["ground truth"] == "yes" and s["association"] == "known"


def test_the_measurement_table_follows_the_sensors_dimension():
    # a range is one number with one variance: no z_1, r_01, r_11 columns (and no IndexError)
    ranges = datasets.simulate("loop", sensor="range", steps=20)
    table = ranges.to_frame("measurements")
    assert list(table.columns) == ["step", "pose_id", "landmark", "z_0", "r_00"]
    assert np.array_equal(table["z_0"], ranges.measurement_value[:, 0])
    assert np.array_equal(table["r_00"], ranges.measurement_cov[:, 0, 0])


def test_the_docs_csv_dataset_example_loads(tmp_path):
    from pathlib import Path

    page = Path(__file__).resolve().parents[1] / "docs" / "datasets.md"
    section = page.read_text(encoding="utf-8").split("## Your own data: the CSV dataset format", 1)[
        1
    ]
    example = section.split("```", 2)[1].strip("\n")
    (tmp_path / "my-run.csv").write_text(example + "\n", encoding="utf-8")
    data = datasets.load(tmp_path / "my-run.csv")
    assert data.name == "my-run" and data.num_poses == 2 and data.num_measurements == 2
    assert data.truth is not None and list(data.truth.landmark_ids) == [7]
    # and the command a reader runs next works on it (issue 38: KeyError: 8 - the landmark the
    # unlabelled sighting starts has no truth)
    from dbnslam import cli

    out = tmp_path / "report"
    assert cli.main(["compare", "--dataset", str(tmp_path / "my-run.csv"), "--no-progress",
                     "--out", str(out)]) == 0  # fmt: skip
    assert (out / "report.html").is_file()
