"""iSAM's cityTrees10000 and its noise-free twin: sizes as published, a truth that explains the
noise the files declare, the reduced g2o file's truth, and the iSAM reader's errors."""

from __future__ import annotations

import gzip

import numpy as np
import pytest
from scipy import stats

from dbnslam import cli, datasets, spatial
from dbnslam.errors import DatasetError

CITY = datasets.package_data_file("isam/cityTrees10000.txt.gz")
TWIN = datasets.package_data_file("isam/cityTrees10000_groundtruth.txt.gz")


@pytest.fixture(scope="module")
def city():
    return datasets.load("city-trees-10k")


@pytest.mark.slow
def test_sizes_are_those_the_data_readme_publishes(city):
    # iSAM's data README: 10000 poses, 100 landmarks, 4443 landmark measurements, 9999 odometry
    assert (city.num_poses, city.num_landmarks, city.num_measurements, city.num_steps) == (
        10000,
        100,
        4443,
        9999,
    )
    assert city.known_association and city.truth is not None
    # landmark ids are their own number space: the first sightings name landmarks 11, 32, 41
    # from pose 5 while poses 11, 32 and 41 exist
    assert list(city.measurement_landmark[:3]) == [11, 32, 41] and 11 in set(city.pose_ids)
    # sqrt-information 50 0 0 50 0 100 and 10 0 10, by hand
    assert np.allclose(city.odometry_cov[0], np.diag([0.02**2, 0.02**2, 0.01**2]), rtol=1e-12)
    assert np.allclose(city.measurement_cov[0], 0.1**2 * np.eye(2), rtol=1e-12)


def _chi2_of_residuals(data):
    """Sum of the squared Mahalanobis residuals of odometry and sightings against the truth,
    with its number of degrees of freedom."""
    t = data.truth
    r = data.odometry - spatial.tail_to_tail(t.poses[:-1], t.poses[1:])
    r[:, 2] = spatial.wrap_angle(r[:, 2])
    odo = np.einsum("ki,kij,kj->", r, np.linalg.inv(data.odometry_cov), r)
    m = np.array([t.landmark(j) for j in data.measurement_landmark])
    e = data.measurement_value - spatial.relative_point(t.poses[data.measurement_step], m)
    sight = np.einsum("ki,kij,kj->", e, np.linalg.inv(data.measurement_cov), e)
    return odo, 3 * data.num_steps, sight, 2 * data.num_measurements


@pytest.mark.parametrize("name", ["city-trees-10k", "city-trees-1k"])
def test_the_truth_explains_the_noise_the_file_declares(name, city):
    # independent of how the truth was built: if it is the simulator's, the noisy file's
    # residuals against it are draws of the declared noise, chi-square with 3K and 2M dof
    data = city if name == "city-trees-10k" else datasets.load(name)
    for total, dof in np.reshape(_chi2_of_residuals(data), (2, 2)):
        lo, hi = stats.chi2.ppf([1e-4, 1 - 1e-4], dof)
        assert lo < total < hi, (name, total, dof)


def test_the_truth_lands_every_noise_free_sighting_on_its_landmark(city):
    twin = datasets.read_isam(TWIN)
    t = city.truth
    world = spatial.compound_point(t.poses[twin.measurement_step], twin.measurement_value)
    true = np.array([t.landmark(j) for j in twin.measurement_landmark])
    # the data README: every sighting points at one world point to the files' rounding
    assert np.linalg.norm(world - true, axis=1).max() < 0.02
    assert np.allclose(t.poses[0], 0.0) and np.array_equal(city.pose_ids, twin.pose_ids)


def test_the_reduced_g2o_file_gets_the_same_truth(city):
    small = datasets.load("city-trees-1k")
    assert small.num_steps == 999 and small.truth is not None
    np.testing.assert_array_equal(small.truth.poses, city.truth.poses[:1000])
    for j, point in zip(small.truth.landmark_ids, small.truth.landmarks, strict=True):
        np.testing.assert_array_equal(point, city.truth.landmark(j))
    # the g2o file holds 406 of the 409 sightings of those steps, with the same values
    np.testing.assert_array_equal(small.odometry, city.odometry[:999])


@pytest.mark.slow
def test_a_twin_that_disagrees_is_refused(tmp_path):
    lines = gzip.decompress(TWIN.read_bytes()).decode().splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("LANDMARK 5 11 "))
    lines[i] = "LANDMARK 5 11 -3.5 2.5 10 0 10"  # one metre off
    bad = tmp_path / "twin.txt"
    bad.write_text("\n".join(lines) + "\n")
    data = datasets.read_isam(CITY)
    with pytest.raises(DatasetError, match=r"landmark 11 lands 0\.\d+ m from"):
        datasets.truth_from_noise_free(data, datasets.read_isam(bad))
    del lines[i]
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match="no sighting of landmark 11 at step 5"):
        datasets.truth_from_noise_free(data, datasets.read_isam(bad))


ISAM_CASES = [  # line 1 EDGE2 0 1 ...; line 6 LANDMARK 5 11 ...
    (1, "EDGE2 0 1 -1.01267 -0.00904743 -3.13485 50 0 0 50 0", "EDGE2 expects 11 fields"),
    (1, "EDGE2 0 1 -1.01267 -0.00904743 -3.13485 0 0 0 50 0 100", "not positive definite"),
    (6, "LANDMARK 5 11 -2.60167 2.61634 10 0 1_0", "field syy is '1_0', expected a number"),
    (6, "LANDMARK 7 11 -2.60167 2.61634 10 0 10", "sighting from pose 7, which does not exist"),
    (5, "EDGE2 2 5 1.01708 0.00068714 0.00488109 50 0 0 50 0 100", "does not extend the odo"),
    (5, "EDGE2 4 1 1.01708 0.00068714 0.00488109 50 0 0 50 0 100", "a loop closure"),
    (3, "ODOMETRY 2 3 1 0 0 50 0 0 50 0 100", "unknown tag 'ODOMETRY', expected EDGE2"),
]


@pytest.mark.parametrize(("lineno", "line", "message"), ISAM_CASES)
def test_malformed_isam_lines_name_file_line_and_problem(tmp_path, lineno, line, message):
    lines = gzip.decompress(CITY.read_bytes()).decode().splitlines()[:40]
    lines[lineno - 1] = line
    path = tmp_path / "city.txt"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError) as info:
        datasets.load(path)
    text = str(info.value)
    assert text.startswith(f"{path}:{lineno}: ") and message in text and "\n" not in text


def test_a_truncated_gzip_file_is_named(tmp_path):
    path = tmp_path / "city.txt.gz"
    path.write_bytes(CITY.read_bytes()[:1000])
    with pytest.raises(DatasetError, match=rf"^{path}: cannot be read"):
        datasets.load(path)


def test_a_gzipped_isam_file_loads_by_path_like_the_named_set(city):
    data = datasets.load(CITY)
    np.testing.assert_array_equal(data.measurement_value, city.measurement_value)
    assert data.truth is None  # the truth comes with the name, from the twin


@pytest.mark.slow
def test_datasets_lists_the_city_sets_with_ground_truth(capsys):
    assert cli.main(["datasets"]) == 0
    out = capsys.readouterr().out
    for name, size in (("city-trees-10k", ["10000", "100", "4443"]), ("city-trees-1k", None)):
        line = next(row for row in out.splitlines() if row.startswith(name + " "))
        assert line.split()[-1] == "yes", line  # the ground truth column
        if size:
            assert line.split()[1:4] == size


@pytest.mark.slow
def test_verdicts_on_data_nobody_here_wrote(city):
    """city-trees-10k: the EKF, FEJ and OC filters are over-confident in their final joint or
    their innovations; the invariant EKF, iSAM2 and batch pass every test of the verdict."""
    from dbnslam import compare

    names = ("ekf", "fej-ekf", "oc-ekf", "invariant-ekf", "isam2", "batch")
    cmp = compare.compare(city, names, progress=False, reference_gap_steps=0)
    verdict = cmp.summary["verdict"]
    assert set(verdict[["ekf", "fej-ekf", "oc-ekf"]]) == {"over-confident"}
    assert set(verdict[["invariant-ekf", "isam2", "batch"]]) == {"consistent"}
    # the EKF's over-confidence lies along one direction of the joint, far beyond chi2(1)
    assert (
        cmp.summary.loc["ekf", "joint_worst_z2"] > 10 * cmp.summary.loc["ekf", "joint_worst_bound"]
    )
