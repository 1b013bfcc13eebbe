"""A single file is the toolkit's only when its folder's record proves it (issue 38: a user's
``train.sh``, ``slides.html``, a report's own ``report.html`` and an input's
``e.landmarks.csv`` were replaced because they carried, or were near, a ``# run:`` line;
``Estimate.save`` overwrote a user's ``x.csv``; ``export --truth`` kept an earlier estimate's
covariance sidecar; a FIFO named like a dead run's temporary hung ``compare --out``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

import dbnslam as ds
from dbnslam import cli, datasets, exports, owned
from dbnslam.errors import DbnslamError, EstimateError
from dbnslam.outputs import MANIFEST, ownership_problem

MARKED = "# run: 0123456789abcdef (written by dbnslam)\n0 0 0 0 0 0 0 1\n"


@pytest.fixture(scope="module")
def estimate():
    return ds.ekf.run(datasets.load("dissertation")).estimate("ekf")


def test_a_users_file_with_the_toolkits_marker_is_never_replaced(tmp_path, capsys):
    for name in ("train.sh", "notes.tum", "poses.txt"):
        user = tmp_path / name
        user.write_text(MARKED)
        code = cli.main(["export", "--dataset", "loop", "--truth", "--out", str(user)])
        err = capsys.readouterr().err
        assert code == 1 and err.count("\n") == 1, err
        assert user.read_text() == MARKED  # untouched
    assert "a tum file is written as .tum or .txt, not .sh" in cli_error(tmp_path, capsys)


def cli_error(tmp_path, capsys) -> str:
    cli.main(["export", "--dataset", "loop", "--truth", "--out", str(tmp_path / "train.sh")])
    return capsys.readouterr().err


def test_a_users_page_is_never_taken_for_an_explorer_page(tmp_path, capsys):
    slides = tmp_path / "slides.html"
    text = "<!-- run: 0123456789abcdef -->\n<html><body>my slides</body></html>\n"
    slides.write_text(text)
    assert cli.main(["explore", "--world", "dissertation", "--out", str(slides)]) != 0
    assert "is not a file dbnslam wrote" in capsys.readouterr().err
    assert slides.read_text() == text
    page = tmp_path / "explorer.html"  # its own page, though, it replaces
    assert cli.main(["explore", "--world", "dissertation", "--out", str(page)]) == 0
    assert cli.main(["explore", "--world", "dissertation", "--out", str(page)]) == 0


def test_nothing_is_written_inside_a_report_folder(tmp_path, capsys, estimate):
    report = tmp_path / "report"
    ds.compare.write_report(ds.compare.compare(datasets.load("dissertation"), ["ekf"]), report)
    assert ownership_problem(report) is None
    before = {p.name: p.read_bytes() for p in report.iterdir()}
    assert cli.main(["explore", "--out", str(report / "report.html")]) != 0
    assert "inside a folder dbnslam wrote as a whole" in capsys.readouterr().err
    args = ["export", "--dataset", "dissertation", "--truth", "--out", str(report / "t.tum")]
    assert cli.main(args) == 1
    assert "inside a folder dbnslam wrote as a whole" in capsys.readouterr().err
    with pytest.raises(EstimateError, match="inside a folder dbnslam wrote"):
        estimate.save(report / "ekf.npz")
    assert {p.name: p.read_bytes() for p in report.iterdir()} == before
    assert ownership_problem(report) is None  # still exactly the report


def test_save_refuses_a_users_file_unless_told(tmp_path, estimate):
    mine = tmp_path / "x.csv"
    mine.write_text("my,own,table\n")
    with pytest.raises(EstimateError, match="x.csv: exists and is not a file dbnslam wrote"):
        estimate.save(mine)
    assert mine.read_text() == "my,own,table\n"
    estimate.save(mine, overwrite=True)
    estimate.save(mine)  # now it is the toolkit's: replaced without a word
    assert ds.estimates.load_estimate(mine).num_poses == estimate.num_poses


def test_a_users_landmarks_file_beside_stops_the_whole_pair(tmp_path, estimate):
    lm = tmp_path / "e.landmarks.csv"
    lm.write_text("# run: 0123456789abcdef\nid,x,y\n")
    with pytest.raises(EstimateError, match="e.landmarks.csv: exists and is not a file"):
        estimate.save(tmp_path / "e.csv")
    assert not (tmp_path / "e.csv").exists()  # nothing half-written
    assert lm.read_text() == "# run: 0123456789abcdef\nid,x,y\n"


def test_an_edited_export_is_the_users_now(tmp_path, estimate):
    path = tmp_path / "e.tum"
    estimate.to_tum(path)
    estimate.to_tum(path)  # its own: replaced
    with open(path, "a") as f:
        f.write("# my note\n")
    with pytest.raises(DbnslamError, match="e.tum: exists and is not a file dbnslam wrote"):
        estimate.to_tum(path)
    assert path.read_text().endswith("# my note\n")


def test_the_truth_over_an_estimate_export_drops_its_sidecar(tmp_path, capsys, estimate):
    path = tmp_path / "e.tum"
    data = datasets.load("dissertation")
    estimate.to_tum(path)
    assert (tmp_path / "e.tum.cov.csv").is_file()
    exports.export_truth(data, path)
    assert not (tmp_path / "e.tum.cov.csv").exists()  # covariances of other poses: gone
    record = json.loads((tmp_path / owned.RECORD).read_text())
    assert set(record["files"]) == {"e.tum"}


def test_a_pair_is_recorded_with_one_token(tmp_path, estimate):
    written = estimate.save(tmp_path / "e.csv")
    record = json.loads((tmp_path / owned.RECORD).read_text())["files"]
    assert {record[p.name]["token"] for p in written} == {record["e.csv"]["token"]}
    assert len(written) == 2


def test_a_forged_record_entry_proves_nothing(tmp_path):
    user = tmp_path / "mine.tum"
    user.write_text("0 0 0 0 0 0 0 1\n")
    forged = {"written_by": "dbnslam", "files": {"mine.tum": {"kind": "tum", "size": 1,
              "sha256": "0" * 64, "token": "x"}}}  # fmt: skip
    (tmp_path / owned.RECORD).write_text(json.dumps(forged))
    assert owned.file_problem(user, "tum") is not None  # size and hash do not match


@pytest.mark.parametrize("where", ["target", "record", "sidecar"])
def test_fifos_are_refused_never_opened(tmp_path, estimate, where):
    names = {"target": "e.tum", "record": owned.RECORD, "sidecar": "e.tum.cov.csv"}
    os.mkfifo(tmp_path / names[where])
    t0 = time.monotonic()
    try:
        estimate.to_tum(tmp_path / "e.tum")
    except DbnslamError as exc:
        assert where != "record", exc
        assert "is not a regular file" in str(exc)
    assert time.monotonic() - t0 < 20


def test_a_fifo_in_a_dead_runs_temporary_hangs_no_report(tmp_path):
    out = tmp_path / "report"
    stale = tmp_path / ".report.dbnslam-tmp-new-999999-0123456789abcdef"
    stale.mkdir()
    os.mkfifo(stale / ".dbnslam-tmp-owner")
    code = (
        "import dbnslam as ds; ds.compare.write_report("
        f"ds.compare.compare(ds.datasets.load('dissertation'), ['ekf']), {str(out)!r})"
    )
    done = subprocess.run([sys.executable, "-c", code], timeout=120, capture_output=True,
                          env={**os.environ, "MPLBACKEND": "Agg"})  # fmt: skip
    assert done.returncode == 0, done.stderr.decode()[-2000:]
    assert ownership_problem(out) is None
    assert stale.exists()  # not provably ours: left alone


def test_a_manifest_that_is_a_fifo_is_not_a_report(tmp_path):
    folder = tmp_path / "report"
    folder.mkdir()
    os.mkfifo(folder / MANIFEST)
    assert "no readable" in ownership_problem(folder)
