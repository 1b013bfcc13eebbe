"""Output folders: a user's file or folder is never replaced, an interrupted or killed write
leaves the old report or the new one and nothing else, and modes follow the umask."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

from dbnslam import cli, compare, datasets, outputs  # noqa: E402


@pytest.fixture(scope="module")
def small_cmp():
    return compare.compare(datasets.load("dissertation"), progress=False)


def _manifest(folder: Path) -> dict:
    return json.loads((folder / outputs.MANIFEST).read_text())


def test_a_users_file_or_folder_is_never_replaced(tmp_path, small_cmp):
    mine = tmp_path / "notes.txt"
    mine.write_text("my thesis")
    with pytest.raises(outputs.OutputError, match="exists and is not a folder; refusing"):
        compare.write_report(small_cmp, mine)
    assert mine.read_text() == "my thesis"
    folder = tmp_path / "data"
    folder.mkdir()
    (folder / "keep.csv").write_text("1,2\n")
    with pytest.raises(outputs.OutputError, match="is a folder dbnslam did not write"):
        compare.write_report(small_cmp, folder)
    assert [p.name for p in folder.iterdir()] == ["keep.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "notes.txt"]


@pytest.mark.slow
def test_a_report_replaces_only_a_report_it_wrote(tmp_path, small_cmp):
    out = tmp_path / "report"
    compare.write_report(small_cmp, out)
    meta = _manifest(out)
    assert meta["written_by"] == "dbnslam" and meta["kind"] == "report"
    assert set(meta["files"]) == {p.name for p in out.iterdir()} - {outputs.MANIFEST}
    (out / "stale.png").write_text("from an older version")
    compare.write_report(small_cmp, out)
    assert not (out / "stale.png").exists()  # the whole folder was swapped
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


@pytest.mark.slow
def test_folders_and_files_get_the_modes_of_plain_mkdir_and_open(tmp_path, small_cmp):
    old = os.umask(0o022)
    try:
        out = compare.write_report(small_cmp, tmp_path / "report")
        figs = tmp_path / "figs"
        assert cli.main(["dbn", "--out", str(figs)]) == 0
    finally:
        os.umask(old)
    for folder in (out, figs):
        assert folder.stat().st_mode & 0o777 == 0o755
        for f in folder.iterdir():
            assert f.stat().st_mode & 0o777 == 0o644, f


def test_stale_temporaries_of_a_killed_run_are_swept_and_live_ones_kept(tmp_path, small_cmp):
    out = tmp_path / "report"
    dead = subprocess.Popen(["true"])  # a process that has ended: its pid is free
    dead.wait()
    stale = tmp_path / f".report.dbnslam-tmp-new-{dead.pid}-abc"
    live = tmp_path / f".report.dbnslam-tmp-new-{os.getpid()}-def"
    stale.mkdir()
    live.mkdir()
    compare.write_report(small_cmp, out)
    assert not stale.exists() and live.exists()


def test_cli_refuses_bad_out_before_any_work(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.txt").write_text("x")
    started = time.perf_counter()
    assert cli.main(["compare", "--out", "."]) == 1
    assert cli.main(["compare", "--out", "x" * 300]) == 1
    assert cli.main(["dbn", "--out", "mine.txt"]) == 1
    assert cli.main(["compare", "--out", str(tmp_path / "no" / "such")]) == 1
    assert time.perf_counter() - started < 30  # refused up front: no estimator ran (~1 s)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all(line.startswith("dbnslam: error: ") for line in err)
    assert "did not write" in err[0] and "cannot be written" in err[1]
    assert "not a folder" in err[2] and "does not exist" in err[3]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.txt"]


_WRITER = """
import sys, matplotlib
matplotlib.use("Agg")
from dbnslam import compare, datasets
cmp = compare.compare(datasets.load(sys.argv[2]), progress=False)
print("ready", flush=True)
compare.write_report(cmp, sys.argv[1])
print("done", flush=True)
"""


def _report_dataset(out: Path) -> str:
    """Which dataset the complete report at ``out`` is of (every listed file present)."""
    meta = _manifest(out)
    assert all((out / f).is_file() for f in meta["files"])
    text = (out / "report.md").read_text()
    return text.splitlines()[0].removeprefix("# dbnslam report: ")


@pytest.mark.slow
def test_a_killed_write_leaves_the_old_report_or_the_new_one_and_nothing_else(tmp_path):
    out = tmp_path / "report"
    compare.write_report(compare.compare(datasets.load("loop"), progress=False), out)
    rng = random.Random(11)
    seen, interrupted = [], 0
    for delay in [0.0, *(rng.uniform(0.0, 1.5) for _ in range(4)), None]:
        proc = subprocess.Popen(
            [sys.executable, "-c", _WRITER, str(out), "dissertation"],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert proc.stdout.readline().strip() == "ready"
        if delay is None:  # the last run is left to finish
            assert proc.stdout.readline().strip() == "done"
        else:
            time.sleep(delay)
            proc.send_signal(signal.SIGKILL)
        proc.wait()
        proc.stdout.close()
        seen.append(_report_dataset(out))  # old (loop) or new (dissertation), always complete
        others = {p.name for p in tmp_path.iterdir()} - {"report"}
        assert all(name.startswith(".report.dbnslam-tmp-") for name in others), others
        interrupted += bool(others)
        outputs.sweep_stale(out)  # what the next run does first
        assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]
    assert seen[0] == "loop" and seen[-1] == "dissertation"
    assert interrupted >= 1  # some kills did land inside the write


@pytest.mark.slow
@pytest.mark.parametrize(
    ("sig", "code", "line"),
    [(signal.SIGTERM, 143, "dbnslam: terminated"), (signal.SIGHUP, 129, "dbnslam: hung up")],
    ids=["sigterm", "sighup"],
)
def test_sigterm_and_sighup_clean_up_and_exit_143_and_129(tmp_path, sig, code, line):
    # SIGHUP: the terminal was closed; nothing is left beside the target either
    out = tmp_path / "report"
    compare.write_report(compare.compare(datasets.load("dissertation"), progress=False), out)
    before = (out / "summary.csv").read_text()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dbnslam",
            "compare",
            "--dataset",
            "esde",
            "--out",
            str(out),
            "--no-progress",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(4.0)  # past start-up, inside the estimators
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code
    assert err.strip().splitlines()[-1] == line
    assert (out / "summary.csv").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_an_error_while_filling_names_the_users_folder_not_the_temporary(tmp_path):
    from dbnslam.errors import DatasetError

    target = tmp_path / "mine"

    def fill(tmp):
        raise DatasetError(f"{tmp / 'dataset.csv'}: cannot be written")

    with pytest.raises(DatasetError) as info:
        outputs.write_folder(target, fill, "comparison")
    assert str(info.value) == f"{target / 'dataset.csv'}: cannot be written"
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing left behind
