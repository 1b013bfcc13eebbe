"""The Estimate type and its files: lossless round trips, and every bad file named by key/line."""

from __future__ import annotations

import pickle
from dataclasses import replace

import numpy as np
import pytest

import dbnslam as ds
from dbnslam import datasets, ekf, graph
from dbnslam.errors import EstimateError
from dbnslam.estimates import align, landmarks_path, load_estimate


@pytest.fixture(scope="module")
def loop():
    return datasets.load("loop")


@pytest.fixture(scope="module")
def ekf_estimate(loop):
    return ekf.run(loop, joint_every=25).estimate()


def _same(a: ds.Estimate, b: ds.Estimate, joint=True):
    assert a.name == b.name and a.distribution == b.distribution
    for key in ("pose_ids", "pose_mean", "pose_cov", "landmark_ids", "landmark_mean"):
        assert np.array_equal(getattr(a, key), getattr(b, key)), key
    assert np.array_equal(a.landmark_cov, b.landmark_cov)
    assert np.array_equal(a.nis, b.nis, equal_nan=True) and np.array_equal(a.nis_dof, b.nis_dof)
    if joint:
        assert np.array_equal(a.final_cov, b.final_cov)
        assert list(a.joints) == list(b.joints)
        for k in a.joints:
            assert np.array_equal(a.joints[k].cov, b.joints[k].cov)
            assert np.array_equal(a.joints[k].landmark_ids, b.joints[k].landmark_ids)


def test_builtin_results_provide_the_estimate_without_loss(loop):
    r = ekf.run(loop, joint_every=50)
    e = r.estimate()
    assert np.array_equal(e.final.mean, r.final.mean) and np.array_equal(e.final.cov, r.final.cov)
    assert np.array_equal(e.pose_cov, r.pose_cov) and set(e.joints) == set(r.joints)
    assert e.association.shape == (loop.num_measurements,)
    assert np.array_equal(e.association, loop.measurement_landmark)  # known ids are kept
    s = graph.smooth(loop, "isam2", joint_every=50)
    f, sm = s.estimate(), s.estimate(distribution="smoothed")
    assert f.distribution == "filtering" and np.array_equal(f.pose_cov, s.filter_cov)
    assert sm.distribution == "smoothed" and np.array_equal(sm.pose_cov, s.pose_cov)
    assert np.array_equal(f.final.mean, s.final.mean)  # the same joint, whichever view
    assert graph.smooth(loop, "batch").estimate().distribution == "smoothed"


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_save_and_load_round_trip_bit_for_bit(tmp_path, ekf_estimate, suffix):
    path = tmp_path / f"mine{suffix}"
    ekf_estimate.save(path)
    back = load_estimate(path)
    _same(ekf_estimate, back, joint=suffix == ".npz")
    if suffix == ".csv":
        assert landmarks_path(path).is_file() and back.final is None
    else:
        assert np.array_equal(back.association, ekf_estimate.association)
        assert back.runtime_s == ekf_estimate.runtime_s


def test_written_files_get_the_mode_a_plain_open_gives(tmp_path, ekf_estimate):
    import os

    old = os.umask(0o022)
    try:
        ekf_estimate.save(tmp_path / "a.npz")
        ekf_estimate.save(tmp_path / "a.csv")
    finally:
        os.umask(old)
    for name in ("a.npz", "a.csv", "a.landmarks.csv", ".dbnslam-files.json"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o644, name
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        ".dbnslam-files.json",
        "a.csv",
        "a.landmarks.csv",
        "a.npz",
    ]  # the files and the record of what the toolkit wrote (dbnslam.owned)


def test_estimates_pickle(ekf_estimate):
    back = pickle.loads(pickle.dumps(ekf_estimate))
    _same(ekf_estimate, back)


def test_scaling_the_covariance_scales_nees_by_its_inverse(loop, ekf_estimate):
    # theory: (e^T (c P)^-1 e) = (e^T P^-1 e) / c
    half = ekf_estimate.scaled(0.5, name="half")
    nees = ds.compare.metrics.nees(loop.truth.poses, ekf_estimate.pose_mean, ekf_estimate.pose_cov)
    nees_half = ds.compare.metrics.nees(loop.truth.poses, half.pose_mean, half.pose_cov)
    assert np.allclose(nees_half[1:], 2.0 * nees[1:], rtol=1e-9)
    assert half.nis is None  # an innovation statistic cannot be rescaled honestly


def test_align_maps_rows_to_steps_by_pose_id():
    vp = datasets.load("victoria-park-1k")
    est = ekf.run(vp).estimate()
    every_other = replace(
        est,
        pose_ids=est.pose_ids[::2],
        pose_mean=est.pose_mean[::2],
        pose_cov=est.pose_cov[::2],
        nis=None,
        nis_dof=None,
        final_cov=None,
        joints={},
    )
    assert np.array_equal(align(every_other, vp), np.arange(0, vp.num_poses, 2))


# ---------------------------------------------------------------------------- bad input


def _npz(tmp_path, est, **changes):
    """Save ``est`` as NPZ and rewrite some keys (``None`` drops one)."""
    path = tmp_path / "bad.npz"
    est.save(path, overwrite=True)  # over the one an earlier call rewrote
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    for key, value in changes.items():
        if value is None:
            arrays.pop(key)
        else:
            arrays[key] = value
    np.savez(path, **arrays)
    return path


def _broken(a, index, value):
    a = a.copy()
    a[index] = value
    return a


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda e: {"pose_cov": None}, r"bad.npz: missing key 'pose_cov'"),
        (lambda e: {"landmark_mean": e.landmark_mean[:-1]}, r"landmark_mean must have shape"),
        (lambda e: {"pose_mean": e.pose_mean[:, :2]}, r"pose_mean must have shape \(101, 3\)"),
        (lambda e: {"pose_mean": _broken(e.pose_mean, (7, 1), np.nan)}, r"pose_mean\[7\] is not"),
        (lambda e: {"pose_cov": _broken(e.pose_cov, (4, 0, 1), 1.0)}, r"pose_cov\[4\].*symmetric"),
        (lambda e: {"pose_cov": _broken(e.pose_cov, 5, -np.eye(3))}, r"pose_cov\[5\].*semi-def"),
        (lambda e: {"pose_cov": _broken(e.pose_cov, (6, 0, 0), np.nan)}, r"pose_cov\[6\].*NaN"),
        (
            lambda e: {"landmark_cov": _broken(e.landmark_cov, 2, [[1.0, 2.0], [2.0, 1.0]])},
            r"landmark_cov\[2\].*semi-definite",
        ),
        (lambda e: {"final_cov": e.final_cov[:-1, :-1]}, r"final_cov must have shape"),
        (lambda e: {"pose_ids": e.pose_ids.astype(float) + 0.5}, r"pose_ids must hold integers"),
        (lambda e: {"extra": np.zeros(2)}, r"unexpected key 'extra'"),
        (lambda e: {"nis_dof": None}, r"nis and nis_dof must be given together"),
        (lambda e: {"metadata": np.array("{not json")}, r"metadata is not a JSON string"),
        (lambda e: {"joint_cov_25": None}, r"missing key 'joint_cov_25'"),
    ],
)
def test_bad_npz_files_name_the_file_and_key(tmp_path, ekf_estimate, change, message):
    path = _npz(tmp_path, ekf_estimate, **change(ekf_estimate))
    with pytest.raises(EstimateError, match=message) as info:
        load_estimate(path)
    assert str(info.value).startswith(str(path))
    assert "\n" not in str(info.value)


def test_npz_ids_that_the_dataset_does_not_have(tmp_path, loop, ekf_estimate):
    path = _npz(tmp_path, ekf_estimate, pose_ids=_broken(ekf_estimate.pose_ids, 3, 999))
    with pytest.raises(EstimateError, match=r"bad.npz: pose_ids\[3\] = 999 is not a pose of"):
        align(load_estimate(path), loop)
    no_joints = replace(ekf_estimate, joints={}, association=None)
    path = _npz(tmp_path, no_joints, landmark_ids=_broken(ekf_estimate.landmark_ids, 1, 77))
    with pytest.raises(EstimateError, match=r"landmark_ids\[1\] = 77 is not a landmark of"):
        align(load_estimate(path), loop)
    # with its association log, an estimate may name landmarks itself; the log must fit them
    logged = replace(ekf_estimate, joints={})
    path = _npz(tmp_path, logged, landmark_ids=_broken(ekf_estimate.landmark_ids, 1, 77))
    first = int(np.flatnonzero(logged.association == ekf_estimate.landmark_ids[1])[0])
    with pytest.raises(
        EstimateError, match=rf"bad.npz: association\[{first}\] is .*not one of the estimate"
    ):
        align(load_estimate(path), loop)
    swapped = ekf_estimate.pose_ids.copy()
    swapped[[3, 4]] = swapped[[4, 3]]
    path = _npz(tmp_path, ekf_estimate, pose_ids=swapped)
    with pytest.raises(EstimateError, match=r"rows must be in the dataset's order"):
        align(load_estimate(path), loop)


def test_not_an_npz_file(tmp_path):
    path = tmp_path / "x.npz"
    path.write_text("hello")
    with pytest.raises(EstimateError, match=r"x.npz: not a readable NPZ file"):
        load_estimate(path)
    with pytest.raises(EstimateError, match=r"no such file"):
        load_estimate(tmp_path / "missing.npz")
    with pytest.raises(EstimateError, match=r"unknown estimate format '.txt'"):
        load_estimate(tmp_path / "x.txt")


def _csv(tmp_path, est, line: int, new: str | None, landmarks: bool = False):
    """Save ``est`` as CSV and replace (or drop, ``new=None``) one line of one of the files."""
    path = tmp_path / "mine.csv"
    est.save(path, overwrite=True)  # over the one an earlier call rewrote
    target = landmarks_path(path) if landmarks else path
    lines = target.read_text().splitlines()
    if new is None:
        del lines[line - 1]
    else:
        lines[line - 1] = new
    target.write_text("\n".join(lines) + "\n")
    return path, target


# poses file: lines 1-5 comments (name, distribution, runtime_s, landmarks, run), 6 the
# header, 7 pose 0, 8 pose 1, ...; landmarks file: 1-2 comments (poses, run), 3 the header
@pytest.mark.parametrize(
    ("line", "new", "landmarks", "message"),
    [
        (
            6,
            "pose_id,x,y,theta,cov_xx,cov_xy,cov_xtheta,cov_yy,cov_ytheta",
            False,
            r"mine.csv:6: missing column 'cov_thetatheta'",
        ),
        (
            6,
            "pose_id,x,y,z,theta,cov_xx,cov_xy,cov_xtheta,cov_yy,cov_ytheta,cov_thetatheta",
            False,
            r"mine.csv:6: unknown column 'z'",
        ),
        (9, "2,1_0,0,0,1,0,0,1,0,1,,0", False, r"mine.csv:9: column x is '1_0', expected a number"),
        (9, "2,nan,0,0,1,0,0,1,0,1,,0", False, r"mine.csv:9: column x is 'nan', expected a number"),
        (9, "2,1e999,0,0,1,0,0,1,0,1,,0", False, r"mine.csv:9: column x is 1e999, out of range"),
        (9, "2,1,0,0,1,0,0,1,0", False, r"mine.csv:9: 9 fields, the header has 12"),
        (9, "2,1,0,0,1,2,0,1,0,1,,0", False, r"mine.csv:9: pose_cov is not positive semi"),
        (9, "2,1,0,0,-1,0,0,1,0,1,,0", False, r"mine.csv:9: pose_cov is not positive semi"),
        (9, "２,1,0,0,1,0,0,1,0,1,,0", False, r"mine.csv:9: column pose_id is '２', expected an"),
        (9, "2,1,0,0,1,0,0,1,0,1,1,-2", False, r"mine.csv:9: nis_dof is -2, expected >= 0"),
        (9, "1,1,0,0,1,0,0,1,0,1,,0", False, r"mine.csv:9: pose_ids = 1 appears twice"),
        (6, "landmark,x,y,cov_xx,cov_xy,cov_yy,cov_zz", True, r"mine.landmarks.csv:3: unknown"),
        (4, "16,1,2,1,3,1", True, r"mine.landmarks.csv:4: landmark_cov is not positive semi"),
        (5, "17,1,2,1,0", True, r"mine.landmarks.csv:5: 5 fields, the header has 6"),
    ],
)
def test_bad_csv_files_name_the_file_and_line(
    tmp_path, ekf_estimate, line, new, landmarks, message
):
    if landmarks and new.startswith("landmark,"):
        line = 3
    path, _ = _csv(tmp_path, ekf_estimate, line, new, landmarks)
    with pytest.raises(EstimateError, match=message) as info:
        load_estimate(path)
    assert "\n" not in str(info.value)


def test_csv_ids_that_the_dataset_does_not_have_name_the_line(tmp_path, loop, ekf_estimate):
    path, _ = _csv(tmp_path, ekf_estimate, 9, "999,1,0,0,1,0,0,1,0,1,,0")
    with pytest.raises(EstimateError, match=r"mine.csv:9: pose_ids = 999 is not a pose of"):
        align(load_estimate(path), loop)
    j = int(ekf_estimate.landmark_ids[2])
    path, _ = _csv(tmp_path, ekf_estimate, 4, f"{9000 + j},1,2,1,0,1", landmarks=True)
    with pytest.raises(EstimateError, match=r"mine.landmarks.csv:4: landmark_ids = 90\d\d is"):
        align(load_estimate(path), loop)


def test_csv_written_by_another_program_with_a_bom_and_no_landmarks(tmp_path, loop):
    r = ekf.run(loop)
    iu = np.triu_indices(3)
    rows = ["pose_id,x,y,theta,cov_xx,cov_xy,cov_xtheta,cov_yy,cov_ytheta,cov_thetatheta"]
    for pid, m, P in zip(loop.pose_ids, r.pose_mean, r.pose_cov, strict=True):
        rows.append(",".join([str(pid), *(f"{v:.17g}" for v in m), *(f"{v:.17g}" for v in P[iu])]))
    path = tmp_path / "theirs.csv"
    path.write_bytes(b"\xef\xbb\xbf" + ("\r\n".join(rows) + "\r\n").encode())
    est = load_estimate(path)
    assert est.name == "theirs" and est.distribution == "filtering" and est.nis is None
    assert np.array_equal(est.pose_mean, r.pose_mean)
    assert len(est.landmark_ids) == 0
    bad = tmp_path / "bad.csv"
    bad.write_bytes(path.read_bytes()[:200] + b"\xff\xfe" + path.read_bytes()[200:])
    with pytest.raises(EstimateError, match=r"bad.csv:\d+: not UTF-8"):
        load_estimate(bad)


def test_in_memory_estimates_are_validated_too(ekf_estimate):
    with pytest.raises(EstimateError, match=r"estimate 'ekf': distribution must be one of"):
        replace(ekf_estimate, distribution="posterior")
    with pytest.raises(EstimateError, match=r"estimate 'ekf': pose_cov must have shape"):
        replace(ekf_estimate, pose_cov=ekf_estimate.pose_cov[:, 0])
    with pytest.raises(EstimateError, match=r"pose_ids is empty"):
        replace(ekf_estimate, pose_ids=[], pose_mean=np.zeros((0, 3)), pose_cov=np.zeros((0, 3, 3)))
    with pytest.raises(EstimateError, match=r"scaled: factor must be"):
        ekf_estimate.scaled(-1.0)


def test_a_csv_estimate_is_one_unit_with_its_landmarks_file(tmp_path, loop, ekf_estimate):
    # saving an estimate without landmarks over an earlier pair removes the stale companion
    path = tmp_path / "x.csv"
    ekf_estimate.save(path)
    assert len(load_estimate(path).landmark_ids) == len(ekf_estimate.landmark_ids)
    poses_only = ds.Estimate(
        name="poses",
        distribution="filtering",
        pose_ids=ekf_estimate.pose_ids,
        pose_mean=ekf_estimate.pose_mean,
        pose_cov=ekf_estimate.pose_cov,
        landmark_ids=np.zeros(0, dtype=int),
        landmark_mean=np.zeros((0, 2)),
        landmark_cov=np.zeros((0, 2, 2)),
    )
    poses_only.save(path)
    assert not landmarks_path(path).exists()
    assert len(load_estimate(path).landmark_ids) == 0
    # a landmarks file of another save is refused, not mixed in
    ekf_estimate.save(path)
    stale = landmarks_path(path).read_text()
    ekf.run(loop.prefix(50)).estimate().save(tmp_path / "other.csv")
    ekf_estimate.save(path)
    landmarks_path(path).write_text(stale)
    with pytest.raises(EstimateError, match=r"x.landmarks.csv: belongs to another save than"):
        load_estimate(path)
    # a user's own file of that name is never touched, nor read as the estimate's
    mine = "landmark,x,y,cov_xx,cov_xy,cov_yy\n1,0,0,1,0,1\n"
    landmarks_path(path).write_text(mine)
    poses_only.save(path)
    assert landmarks_path(path).read_text() == mine
    assert len(load_estimate(path).landmark_ids) == 0


def test_a_csv_estimate_keeps_its_runtime(tmp_path, ekf_estimate):
    path = tmp_path / "x.csv"
    ekf_estimate.save(path)
    assert load_estimate(path).runtime_s == pytest.approx(ekf_estimate.runtime_s, rel=1e-12)


def test_a_replace_keeping_the_covariances_does_not_validate_them_again(monkeypatch):
    # the final joint's eigendecomposition once per estimate, not once per replace; a covariance
    # that became writable (and may have changed) is checked again
    import dataclasses

    from dbnslam.estimates import estimate as module

    data = datasets.simulate("loop", seed=3, steps=15)
    est = ekf.run(data).estimate()
    calls = []
    real = module.covariance_problem
    monkeypatch.setattr(module, "covariance_problem", lambda m: calls.append(m.shape) or real(m))
    renamed = dataclasses.replace(est, name="renamed")
    assert calls == [] and renamed.final_cov is est.final_cov
    copied = est.final_cov.copy()  # a new array: validated
    again = dataclasses.replace(est, final_cov=copied)
    assert calls == [copied.shape] and again.final_cov is not copied
    broken = est.final_cov.copy()
    broken[0, 0] = -1.0
    broken.setflags(write=False)
    with pytest.raises(EstimateError, match="final_cov"):
        dataclasses.replace(est, final_cov=broken)
