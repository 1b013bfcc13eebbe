"""No traceback from what a file holds or what the disk does (issue 38): a covariance of 1e308
made the loaders raise numpy's LinAlgError; a sparse or inflating input was read whole; a full
disk during a write gave a raw OSError."""

from __future__ import annotations

import errno
import gzip
import os

import pytest

import dbnslam as ds
from dbnslam import datasets
from dbnslam.datasets import textio
from dbnslam.errors import DatasetError, EstimateError


@pytest.fixture(scope="module")
def estimate():
    return ds.ekf.run(datasets.load("dissertation")).estimate("ekf")


def test_a_huge_covariance_is_named_not_a_linalg_error(tmp_path, estimate):
    path = tmp_path / "e.csv"
    estimate.save(path)
    lines = path.read_text().splitlines()
    header = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    cols = lines[header].split(",")
    fields = lines[header + 1].split(",")
    for c in ("cov_xx", "cov_yy", "cov_thetatheta"):
        fields[cols.index(c)] = "1e308"
    lines[header + 1] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(EstimateError, match=r"e.csv:\d+: pose_cov has a variance of 1e\+308"):
        ds.estimates.load_estimate(path)


def test_a_sparse_input_is_refused_before_it_is_read(tmp_path):
    for name in ("big.csv", "big.g2o", "big.txt"):
        path = tmp_path / name
        with open(path, "wb") as f:
            f.truncate(textio.MAX_TEXT_BYTES + 1)  # sparse: no disk used
        with pytest.raises(DatasetError, match=f"{name}: larger than 1024 MiB"):
            datasets.load(path)


def test_a_gz_that_inflates_past_the_cap_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(textio, "MAX_TEXT_BYTES", 1 << 20)
    path = tmp_path / "bomb.txt.gz"
    with gzip.open(path, "wb") as f:
        f.write(b"ODOMETRY 0 0 0\n" * (1 << 17))  # 2 MiB inflated, a few KiB on disk
    assert path.stat().st_size < 1 << 16
    with pytest.raises(DatasetError, match="bomb.txt.gz: decompresses to more than 1 MiB"):
        datasets.load(path)


def test_a_full_disk_during_a_write_is_one_line_naming_the_file(tmp_path, estimate, monkeypatch):
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(
        EstimateError, match=r"e.npz: cannot be written \(No space left on device\)"
    ):
        estimate.save(tmp_path / "e.npz")
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]  # no temporary left
