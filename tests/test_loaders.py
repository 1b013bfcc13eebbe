"""Loaders and writers: the shipped files, round trips, and every kind of malformed line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dbnslam import datasets
from dbnslam.errors import DatasetError

VP = datasets.gtsam_data_file("victoria_park.txt")
VP_1K = datasets.gtsam_data_file("victoriaPark_reduced_1k.g2o")


@pytest.fixture(scope="module")
def vp():
    return datasets.load("victoria-park")


def test_victoria_park_sizes_and_ids(vp):
    assert (vp.num_poses, vp.num_steps, vp.num_measurements, vp.num_landmarks) == (
        6969,
        6968,
        3640,
        151,
    )
    assert vp.sensor == "relative-position" and vp.truth is None and vp.known_association
    # the file's ids are kept: pose 4 is followed by pose 6 because 5 is a landmark
    assert list(vp.pose_ids[:6]) == [0, 1, 2, 3, 4, 6]
    assert vp.landmark_ids[0] == 5
    # the first lines of the file, by hand
    assert np.allclose(vp.odometry[0], [0.000985144, -3.63222e-10, -1.54136e-06])
    assert np.allclose(vp.odometry_cov[0], np.diag([1e-4, 4e-6, 4e-6]))
    first = vp.measurements_at(4)[0]
    assert first.landmark == 5 and np.allclose(first.value, [11.5387, -3.2007])
    assert np.allclose(first.cov, 0.4 * np.eye(2))
    assert not set(vp.landmark_ids) & set(vp.pose_ids)


def test_reduced_g2o_is_the_first_thousand_poses_read_as_sqrt_information(vp):
    # victoriaPark_reduced_1k.g2o holds VP's first 999 odometry steps and its sightings of
    # landmarks seen more than once; read as square-root information its matrices are
    # exactly the covariances of victoria_park.txt.
    k = datasets.load("victoria-park-1k")
    p = vp.prefix(999)
    assert np.array_equal(k.pose_ids, p.pose_ids)
    assert np.allclose(k.odometry, p.odometry) and np.allclose(k.odometry_cov, p.odometry_cov)
    counts = dict(zip(*np.unique(p.measurement_landmark, return_counts=True), strict=True))
    keep = np.array([counts[lm] > 1 for lm in p.measurement_landmark])
    assert k.num_measurements == keep.sum() == 606
    assert np.array_equal(k.measurement_landmark, p.measurement_landmark[keep])
    assert np.allclose(k.measurement_value, p.measurement_value[keep])
    assert np.allclose(k.measurement_cov, p.measurement_cov[keep])


def test_city_trees_landmark_ids_have_their_own_number_space():
    c = datasets.load("city-trees-1k")
    assert (c.num_poses, c.num_landmarks, c.num_measurements) == (1000, 66, 406)
    assert set(c.landmark_ids) & set(c.pose_ids)  # LANDMARK2 ids overlap pose ids, legitimately


def test_available_names_and_aliases():
    names = datasets.available()
    for n in (
        "dissertation",
        "loop",
        "esde",
        "grid",
        "victoria-park",
        "victoria-park-1k",
        "city-trees-1k",
    ):
        assert n in names
    assert datasets.load("sim-loop").num_poses == datasets.load("loop").num_poses
    with pytest.raises(DatasetError, match="unknown dataset 'nope'; available: dissertation"):
        datasets.load("nope")
    with pytest.raises(DatasetError, match="no such file"):
        datasets.load("missing/file.g2o")


# ------------------------------------------------------------------------- round trips


def _same(a, b):
    for f in (
        "odometry",
        "odometry_cov",
        "measurement_step",
        "measurement_value",
        "measurement_cov",
        "measurement_landmark",
        "pose_ids",
        "prior_mean",
    ):
        assert np.allclose(getattr(a, f), getattr(b, f), rtol=1e-12, atol=1e-15), f


def test_victoria_park_text_round_trip(vp, tmp_path):
    out = datasets.write_victoria_park(vp, tmp_path / "vp.txt")
    _same(vp, datasets.load(out))
    assert out.read_text() == VP.read_text()  # the shipped file, byte for byte


@pytest.mark.parametrize("information", datasets.INFORMATION_KINDS)
def test_g2o_round_trip(vp, tmp_path, information):
    data = vp.prefix(1500)
    out = datasets.write_g2o(data, tmp_path / "vp.g2o", information=information)
    _same(data, datasets.read_g2o(out, information=information))


def test_g2o_round_trip_of_a_simulation_uses_landmark2(tmp_path):
    sim = datasets.simulate("loop", seed=1)  # landmark ids 0..23 collide with pose ids
    with pytest.raises(DatasetError, match="also pose ids"):
        datasets.write_g2o(sim, tmp_path / "a.g2o")
    out = datasets.write_g2o(sim, tmp_path / "a.g2o", landmark_tag="LANDMARK2")
    back = datasets.read_g2o(out)
    _same(sim, back)
    with pytest.raises(DatasetError, match="also pose ids"):
        datasets.write_victoria_park(sim, tmp_path / "a.txt")


def test_writers_refuse_what_the_format_cannot_hold_and_leave_old_files(tmp_path):
    target = tmp_path / "keep.txt"
    target.write_text("old\n")
    rb = datasets.simulate("dissertation", sensor="range-bearing")
    with pytest.raises(DatasetError, match="relative-position"):
        datasets.write_victoria_park(rb, target)
    assert target.read_text() == "old\n"
    with pytest.raises(DatasetError, match="does not exist"):
        datasets.write_victoria_park(datasets.load("victoria-park-1k"), tmp_path / "no" / "x.txt")
    assert list(tmp_path.iterdir()) == [target]  # no temporary file left behind


# ------------------------------------------------------------------- malformed lines


def _corrupt(src: Path, tmp_path: Path, lineno: int, new_line: str) -> Path:
    lines = src.read_text().splitlines()
    lines[lineno - 1] = new_line
    out = tmp_path / src.name
    out.write_text("\n".join(lines) + "\n")
    return out


VP_CASES = [  # (line, replacement, expected message); line 1 is ODOMETRY 0 1, line 5 LANDMARK 4 5
    (
        1,
        "ODOMETRY 0 1 0.000985144 -3.63222e-10 -1.54136e-06 0.0001 0 0 4e-06 0",
        "ODOMETRY expects 11 fields",
    ),
    (
        1,
        "ODOMETRY 0 1 abc -3.63222e-10 -1.54136e-06 0.0001 0 0 4e-06 0 4e-06",
        "field dx is 'abc', expected a number",
    ),
    (
        1,
        "ODOMETRY 0 1 nan -3.63222e-10 -1.54136e-06 0.0001 0 0 4e-06 0 4e-06",
        "field dx is nan, expected a finite number",
    ),
    (5, "LANDMARK 4 5 11.5387 -3.2007 inf 0 0.4", "field cxx is inf, expected a finite number"),
    (
        5,
        "LANDMARK 4 5 11.5387 -3.2007 -0.4 0 0.4",
        "LANDMARK: covariance is not positive semi-definite",
    ),
    (
        1,
        "ODOMETRY 0 1 0.000985144 -3.63222e-10 -1.54136e-06 0.0001 1 0 4e-06 0 4e-06",
        "ODOMETRY: covariance is not positive semi-definite",
    ),
    (5, "LANDMARK 99999 5 11.5387 -3.2007 0.4 0 0.4", "sighting from pose 99999, which does not"),
    (
        6,
        "ODOMETRY 4 5 0.08819 -4.08686e-06 -0.000112047 0.0001 0 0 4e-06 0 4e-06",
        "pose id 5 is used already",
    ),
    (
        2,
        "ODOMETRY 1 0 0.00492658 -1.35875e-08 -6.57618e-06 0.0001 0 0 4e-06 0 4e-06",
        "pose id 0 is used already",
    ),
    (5, "LANDMARK 4 3 11.5387 -3.2007 0.4 0 0.4", "landmark id 3 is a pose id"),
    (
        3,
        "ODOMETRI 2 3 0.0265992 -4.82655e-07 -4.12159e-05 0.0001 0 0 4e-06 0 4e-06",
        "unknown tag 'ODOMETRI'",
    ),
    (
        7,
        "ODOMETRY 3 7 0.136021 -7.5832e-06 -0.000118978 0.0001 0 0 4e-06 0 4e-06",
        "starts at pose 3, but the last pose is 6",
    ),
    (5, "LANDMARK 4 -5 11.5387 -3.2007 0.4 0 0.4", "expected a non-negative id"),
]


@pytest.mark.parametrize(("lineno", "line", "message"), VP_CASES)
def test_malformed_victoria_park_lines_name_file_line_and_problem(tmp_path, lineno, line, message):
    path = _corrupt(VP, tmp_path, lineno, line)
    with pytest.raises(DatasetError) as info:
        datasets.load(path)
    text = str(info.value)
    assert text.startswith(f"{path}:{lineno}: ") and message in text
    assert "\n" not in text


def test_sighting_twice_from_one_pose(tmp_path):
    lines = VP.read_text().splitlines()
    lines.insert(5, lines[4])  # LANDMARK 4 5 ... twice
    path = tmp_path / "dup.txt"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match=rf"{path}:6: LANDMARK: landmark 5 is sighted twice"):
        datasets.load(path)


G2O_CASES = [  # line 1 is EDGE_SE2 0 1 ...; line 5 is EDGE_SE2 4 6
    (
        1,
        "EDGE_SE2 0 1 0.000985144 -3.63222e-10 -1.54136e-06 100 0 0 500 0",
        "EDGE_SE2 expects 11 fields",
    ),
    (1, "EDGE_SE2 0 1 0.000985144 x -1.54136e-06 100 0 0 500 0 500", "field dy is 'x'"),
    (
        1,
        "EDGE_SE2 0 1 0.000985144 -3.63222e-10 -1.54136e-06 100 0 0 500 0 -inf",
        "field Itt is -inf, expected a finite number",
    ),
    (
        1,
        "EDGE_SE2 0 1 0.000985144 -3.63222e-10 -1.54136e-06 0 0 0 500 0 500",
        "sqrt-information matrix is not positive definite",
    ),
    (
        5,
        "EDGE_SE2 2 6 0.08819 -4.08686e-06 -0.000112047 100 0 0 500 0 500",
        "does not extend the odometry chain at pose 4 (loop closures",
    ),
    (
        5,
        "EDGE_SE2 4 3 0.08819 -4.08686e-06 -0.000112047 100 0 0 500 0 500",
        "joins two poses that exist already: a loop closure; loop closures between poses are "
        "not part of this DBN",
    ),
    (5, "VERTEX_SE3 4 6 0 0 0", "unknown tag 'VERTEX_SE3'"),
]


@pytest.mark.parametrize(("lineno", "line", "message"), G2O_CASES)
def test_malformed_g2o_lines_name_file_line_and_problem(tmp_path, lineno, line, message):
    path = _corrupt(VP_1K, tmp_path, lineno, line)
    with pytest.raises(DatasetError) as info:
        datasets.read_g2o(path, information="sqrt-information")
    text = str(info.value)
    assert text.startswith(f"{path}:{lineno}: ") and message in text


def test_g2o_sighting_from_a_missing_pose(tmp_path):
    path = tmp_path / "x.g2o"
    path.write_text("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2_XY 7 9 1 1 1 0 1\n")
    with pytest.raises(DatasetError, match=rf"{path}:2: EDGE_SE2_XY: sighting from pose 7"):
        datasets.read_g2o(path)


# ---------------------------------------------------------------------- CSV dataset format


@pytest.mark.parametrize(
    "data",
    [
        datasets.load("loop"),
        datasets.simulate("esde", sensor="range-bearing", known_association=False, seed=4),
        datasets.load("victoria-park-1k"),
    ],
    ids=["loop", "esde-range-bearing-unknown-ids", "victoria-park-1k"],
)
def test_csv_dataset_round_trip_bit_for_bit(tmp_path, data):
    path = datasets.write_csv_dataset(data, tmp_path / "mine.csv")
    back = datasets.load(path)
    assert back.name == data.name and back.sensor == data.sensor
    for key in (
        "prior_mean",
        "prior_cov",
        "odometry",
        "odometry_cov",
        "measurement_step",
        "measurement_value",
        "measurement_cov",
        "measurement_landmark",
        "pose_ids",
    ):
        assert np.array_equal(getattr(back, key), getattr(data, key)), key
    assert (back.truth is None) == (data.truth is None)
    if data.truth is not None:
        order = np.argsort(data.truth.landmark_ids)
        assert np.array_equal(back.truth.poses, data.truth.poses)
        assert np.array_equal(back.truth.landmark_ids, data.truth.landmark_ids[order])
        assert np.array_equal(back.truth.landmarks, data.truth.landmarks[order])
        if data.truth.association is not None:
            assert np.array_equal(back.truth.association, data.truth.association)


CSV_HEAD = "record,pose_id,landmark,v1,v2,v3,c11,c12,c13,c22,c23,c33"
CSV_OK = [
    CSV_HEAD,
    "prior,0,,0,0,0,1e-4,0,0,1e-4,0,1e-6",
    "odometry,1,,0.5,0,0.1,2.5e-3,0,0,4e-4,0,1e-4",
    "measurement,1,7,2.0,0.5,,0.01,0,,0.01,,",
    "measurement,0,,3.1,-1.2,,0.01,0,,0.01,,",
]
CSV_CASES = [  # (line to replace, new text, message)
    (2, "prior,0,,0,0,0,1e-4,0,0,1e-4,0,-1e-6", ":2: prior: covariance is not positive semi"),
    (3, "odometry,1,,0.5,0,1_0,2.5e-3,0,0,4e-4,0,1e-4", ":3: column v3 is '1_0', expected a nu"),
    (3, "odometry,0,,0.5,0,0.1,2.5e-3,0,0,4e-4,0,1e-4", ":3: odometry: pose 0 exists already"),
    (3, "odom,1,,0.5,0,0.1,2.5e-3,0,0,4e-4,0,1e-4", ":3: unknown record 'odom'"),
    (4, "measurement,1,7,2.0,0.5,9,0.01,0,,0.01,,", ":4: measurement: column v3 must be empty"),
    (4, "measurement,1,7,2.0,,,0.01,0,,0.01,,", ":4: measurement: column v2 is empty"),
    (4, "measurement,5,7,2.0,0.5,,0.01,0,,0.01,,", ":4: measurement from pose 5, which no"),
    (4, "measurement,1,-7,2.0,0.5,,0.01,0,,0.01,,", ":4: measurement: column landmark is -7"),
    (4, "measurement,1,7,2.0,0.5,,0.01,0", ":4: 8 fields, the header has 12"),
    (5, "prior,0,,0,0,0,1e-4,0,0,1e-4,0,1e-6", ":5: prior: a second prior (the first is on line"),
    (1, "record,pose_id,landmark,v1,v2,v3,c11,c12,c13,c22,c23", ":1: missing column 'c33'"),
]


@pytest.mark.parametrize(("lineno", "line", "message"), CSV_CASES)
def test_malformed_csv_dataset_lines_name_file_line_and_problem(tmp_path, lineno, line, message):
    lines = list(CSV_OK)
    lines[lineno - 1] = line
    path = tmp_path / "mine.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError) as info:
        datasets.load(path)
    assert str(info.value).startswith(str(path)) and message in str(info.value)
    assert "\n" not in str(info.value)


def test_a_minimal_csv_dataset_reads(tmp_path):
    path = tmp_path / "mine.csv"
    path.write_text("# sensor: relative-position\n" + "\n".join(CSV_OK) + "\n")
    data = datasets.load(path)
    assert data.num_poses == 2 and data.num_measurements == 2
    assert list(data.measurement_step) == [0, 1]  # ordered by step, the file's order kept within
    assert list(data.measurement_landmark) == [-1, 7] and data.truth is None
    path.write_text("# sensor: sonar\n" + "\n".join(CSV_OK) + "\n")
    with pytest.raises(DatasetError, match="'# sensor: sonar' is not one of"):
        datasets.load(path)


# ------------------------------------------------------------------ strict number syntax


@pytest.mark.parametrize(
    ("field", "message"),
    [
        ("1_0", "field dx is '1_0', expected a number"),
        ("１.0", "field dx is '１.0', expected a number"),  # full-width digit
        ("0x10", "field dx is '0x10', expected a number"),
        ("nan", "field dx is nan, expected a finite number"),
        ("-Infinity", "field dx is -Infinity, expected a finite number"),
    ],
)
def test_only_plain_numbers_are_numbers(tmp_path, field, message):
    path = tmp_path / "x.g2o"
    path.write_text(f"EDGE_SE2 0 1 {field} 0 0 1 0 0 1 0 1\n")
    with pytest.raises(DatasetError, match=rf"x.g2o:1: EDGE_SE2: {message}"):
        datasets.read_g2o(path)


@pytest.mark.parametrize("big", [2**56, 2**63, 10**30])
def test_ids_beyond_a_gtsam_key_are_refused_at_their_line(tmp_path, big):
    path = tmp_path / "x.g2o"
    path.write_text(f"EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2_XY 1 {big} 1 1 1 0 1\n")
    with pytest.raises(DatasetError, match=r"x.g2o:2: EDGE_SE2_XY: field l is \d+, above"):
        datasets.read_g2o(path)


def test_invalid_utf8_names_its_line_and_a_bom_is_accepted(tmp_path):
    good = "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2_XY 1 9 1 1 1 0 1\n"
    path = tmp_path / "bom.g2o"
    path.write_bytes(b"\xef\xbb\xbf" + good.encode())
    assert datasets.read_g2o(path).num_measurements == 1
    bad = tmp_path / "bad.g2o"
    bad.write_bytes(good.encode() + b"# caf\xe9\n")
    with pytest.raises(DatasetError, match=r"bad.g2o:3: not UTF-8"):
        datasets.read_g2o(bad)


def test_a_g2o_vertex_no_edge_reaches_is_reported(tmp_path):
    path = tmp_path / "x.g2o"
    path.write_text(
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 7 5 5 0\n"
        "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n"
    )
    with pytest.raises(DatasetError, match=r"x.g2o:3: VERTEX_SE2: pose vertex 7 is reached by"):
        datasets.read_g2o(path)
    path.write_text("VERTEX_XY 5 1 1\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n")
    with pytest.raises(DatasetError, match=r"x.g2o:1: VERTEX_XY: landmark vertex 5 is sighted"):
        datasets.read_g2o(path)
