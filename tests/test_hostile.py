"""Untrusted estimates never end in a traceback: a plain .npy named .npz, a zip bomb, metadata
nested 200,000 deep, a constant NIS sequence, a singular final joint (issue 'files safe')."""

from __future__ import annotations

import io
import zipfile
from dataclasses import replace

import numpy as np
import pytest

import dbnslam as ds
from dbnslam import compare, datasets, ekf
from dbnslam.errors import EstimateError
from dbnslam.estimates import files


@pytest.fixture(scope="module")
def loop_estimate():
    data = datasets.load("loop")
    return data, ekf.run(data, progress=False).estimate()


def _rewrite(src, dst, replace_member=None, extra=None):
    with zipfile.ZipFile(src) as z, zipfile.ZipFile(dst, "w") as w:
        for n in z.namelist():
            w.writestr(n, replace_member(n, z.read(n)) if replace_member else z.read(n))
        for n, b in (extra or {}).items():
            w.writestr(n, b)


def test_hostile_npz_files_are_one_line_errors(tmp_path, loop_estimate, monkeypatch):
    _, est = loop_estimate
    good = tmp_path / "good.npz"
    est.save(good)
    np.save(tmp_path / "x.npy", np.arange(3))
    (tmp_path / "plain.npz").write_bytes((tmp_path / "x.npy").read_bytes())
    with pytest.raises(EstimateError, match="not a readable NPZ file .not a zip archive"):
        ds.load_estimate(tmp_path / "plain.npz")

    def deep(name, raw):
        if name != "metadata.npy":
            return raw
        buf = io.BytesIO()
        np.save(buf, np.array("[" * 200_000 + "]" * 200_000))
        return buf.getvalue()

    _rewrite(good, tmp_path / "deep.npz", deep)
    with pytest.raises(EstimateError, match="nested too deeply|longer than"):
        ds.load_estimate(tmp_path / "deep.npz")
    monkeypatch.setattr(files, "MAX_NPZ_BYTES", 1000)  # the cap, without writing a GB
    with pytest.raises(EstimateError, match=r"inflates to \d+ bytes, more than 1000"):
        ds.load_estimate(good)


def test_a_constant_nis_and_a_singular_joint_give_empty_columns_and_a_note(loop_estimate):
    data, est = loop_estimate
    constant = replace(est, nis=np.where(est.nis_dof > 0, est.nis_dof, np.nan), name="c")
    F = est.final_cov.copy()
    F[:, 5] = F[5, :] = 0.0  # a landmark coordinate claimed exactly known
    singular = replace(est, final_cov=F, name="s")
    cmp = compare.compare(data, ("batch",), external={"c": constant, "s": singular})
    assert np.isnan(cmp.summary.loc["c", "nis_autocorr"])  # undefined, not a crash
    assert np.isnan(cmp.summary.loc["s", "joint_kl"]) and np.isnan(
        cmp.summary.loc["s", "joint_nees"]
    )
    assert "singular" in cmp.notes["s"]


@pytest.mark.parametrize(
    "name", ["a\n# sensor: range-bearing", "tab\there\\n", "\x1b[31mred", "ok"]
)
def test_any_name_round_trips_and_never_adds_a_header_line(tmp_path, name):
    data = replace(datasets.load("dissertation"), name=name)
    path = datasets.write_csv_dataset(data, tmp_path / "d.csv")
    back = datasets.load(path)
    assert back.name == name and back.sensor == data.sensor
    est = ekf.run(data, progress=False).estimate().renamed(name)
    est.save(tmp_path / "e.csv")
    assert ds.load_estimate(tmp_path / "e.csv").name == name


def test_a_saved_comparison_reads_only_its_own_files(tmp_path):
    import json

    cmp = compare.compare(datasets.load("dissertation"), ("ekf",), progress=False)
    kept = cmp.save(tmp_path / "kept")
    meta_path = kept / "comparison.json"
    meta = json.loads(meta_path.read_text())
    (tmp_path / "outside.npz").write_bytes((kept / meta["estimates"]["ekf"]).read_bytes())
    for bad, message in (
        ({**meta, "estimates": {"ekf": "../outside.npz"}}, "not a file of this folder"),
        ({**meta, "estimates": {"ekf": str(tmp_path / "outside.npz")}}, "not a file of this"),
        ({k: v for k, v in meta.items() if k != "seconds"}, "has no 'seconds'"),
        ({**meta, "references": {"joint": "nobody"}}, "'references' must name estimates"),
        ([1, 2], "not a JSON object"),
    ):
        meta_path.write_text(json.dumps(bad))
        with pytest.raises(compare.CompareError, match=message):
            compare.Comparison.load(kept)


def test_escape_sequences_in_a_name_are_shown_never_sent_to_the_terminal(tmp_path, capsys):
    from dbnslam import cli

    data = replace(datasets.load("dissertation"), name="\x1b[2Jevil")
    path = datasets.write_csv_dataset(data, tmp_path / "d.csv")
    out = tmp_path / "r"
    args = ["compare", "--dataset", str(path), "--estimators", "ekf", "--out", str(out)]
    assert cli.main([*args, "--no-progress"]) == 0
    report = (out / "report.md").read_text()
    printed = capsys.readouterr().out
    assert "\\x1b[2Jevil" in report and "\\x1b[2Jevil" in printed  # shown
    assert "\x1b" not in report and "\x1b" not in printed  # never sent


def test_copies_are_as_safe_as_originals_and_every_estimate_is_revalidated(loop_estimate):
    import copy
    import pickle

    data, est = loop_estimate
    for clone in (pickle.loads(pickle.dumps(est)), copy.deepcopy(est)):
        assert not clone.pose_mean.flags.writeable and not clone.final_cov.flags.writeable
    for clone in (pickle.loads(pickle.dumps(data)), copy.deepcopy(data)):
        assert not clone.measurement_value.flags.writeable
    mutated = copy.deepcopy(est)
    mutated.pose_mean.setflags(write=True)  # forced open, then changed
    mutated.pose_mean[3] = np.nan
    with pytest.raises(EstimateError, match=r"pose_mean\[3\] is not finite"):
        compare.compare(data, (), external={"m": mutated})


def test_extreme_finite_values_are_refused_with_their_key(loop_estimate):
    _, est = loop_estimate
    with pytest.raises(EstimateError, match=r"pose_mean\[0\] is beyond 1e\+12 m"):
        replace(est, pose_mean=est.pose_mean * 0 + 1e308)
    with pytest.raises(EstimateError, match=r"nis_dof\[\d+\] is 4611686018427387904"):
        replace(est, nis_dof=np.where(est.nis_dof > 0, 2**62, 0))


def test_a_mat_file_is_refused_by_its_declared_size_before_it_is_inflated(monkeypatch):
    from dbnslam.datasets import plaza
    from dbnslam.errors import DatasetError

    monkeypatch.setattr(plaza, "MAX_MAT_CELLS", 1000)  # Plaza1 declares ~0.16 million values
    with pytest.raises(DatasetError, match=r"Plaza1_.mat: declares \d+ values, more than 1000"):
        datasets.load("plaza1")


def _with_pose_cov(est, row, cov):
    covs = np.array(est.pose_cov)
    covs[row] = cov
    return replace(est, pose_cov=covs)


@pytest.mark.parametrize(
    "scale, what",
    [(1e-310, "subnormal"), (1e-200, "tiny"), (1e30, "huge")],
)
def test_covariances_whose_numbers_cannot_give_finite_columns_are_refused(
    loop_estimate, scale, what
):
    # a subnormal pose covariance made pose_nees 3e305 (two such steps: inf) and still a
    # "consistent" verdict; 1e30 m^2 variances overflow traces and determinants downstream
    _, est = loop_estimate
    with pytest.raises(EstimateError, match=r"pose_cov\[5\] has a variance of .* outside"):
        _with_pose_cov(est, 5, scale * np.eye(3))
    with pytest.raises(EstimateError, match=r"landmark_cov\[0\] has a variance of .* outside"):
        replace(est, landmark_cov=np.array(est.landmark_cov) * 0 + scale * np.eye(2))
    with pytest.raises(EstimateError, match=r"final_cov has a variance of .* outside"):
        replace(est, final_cov=np.eye(len(est.final_cov)) * scale)


def test_an_exactly_known_pose_and_ordinary_small_variances_are_kept(loop_estimate):
    _, est = loop_estimate
    exact = _with_pose_cov(est, 0, np.zeros((3, 3)))  # the prior pins pose 0
    assert np.all(exact.pose_cov[0] == 0)
    small = _with_pose_cov(est, 5, 1e-90 * np.eye(3))
    assert small.pose_cov[5, 0, 0] == 1e-90


def test_a_dataset_noise_covariance_out_of_range_is_refused_with_its_line(tmp_path):
    from dbnslam.errors import DatasetError

    data = datasets.load("loop")
    cov = np.array(data.measurement_cov)
    cov[4] = 1e-310 * np.eye(cov.shape[1])
    with pytest.raises(DatasetError, match=r"measurement_cov\[4\] has a variance of .* outside"):
        replace(data, measurement_cov=cov)


def test_a_nis_too_large_to_sum_is_refused_with_its_key(loop_estimate):
    _, est = loop_estimate  # nis 1e308 per step made nis_mean inf without a word
    with pytest.raises(EstimateError, match=r"nis\[\d+\] is 1e\+308"):
        replace(est, nis=np.where(est.nis_dof > 0, 1e308, 0.0))


def test_an_asymmetric_covariance_in_a_saved_estimate_is_refused_at_load(tmp_path, loop_estimate):
    # 9e-10 asymmetry on 1e-12 variances: absolute, it looks like rounding; relative to the
    # matrix it is 900 times the matrix's own scale
    _, est = loop_estimate
    covs = np.array(est.pose_cov)
    covs[7] = 1e-12 * np.eye(3)
    covs[7, 0, 1] += 9e-10
    path = tmp_path / "bad.npz"
    good = tmp_path / "good.npz"
    est.save(good)

    def member(name, raw):
        if name != "pose_cov.npy":
            return raw
        buf = io.BytesIO()
        np.save(buf, covs)
        return buf.getvalue()

    _rewrite(good, path, member)
    with pytest.raises(EstimateError, match=r"bad.npz: pose_cov\[7\] is not symmetric"):
        ds.load_estimate(path)
