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
from dbnslam.errors import DatasetError  # noqa: E402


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
    with pytest.raises(outputs.OutputError, match=r"refusing to replace this folder \(no readable"):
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
    compare.write_report(small_cmp, out)  # exactly what it wrote: replaced
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_a_file_the_user_added_changed_or_nested_is_never_lost(tmp_path, small_cmp):
    out = compare.write_report(small_cmp, tmp_path / "report")
    notes = out / "my_notes.md"
    notes.write_text("what I saw")
    with pytest.raises(outputs.OutputError, match=r"my_notes.md is not one of the files"):
        compare.write_report(small_cmp, out)
    assert notes.read_text() == "what I saw"
    notes.unlink()
    (out / "summary.csv").write_text("edited by hand")
    with pytest.raises(outputs.OutputError, match=r"summary.csv was changed since dbnslam"):
        compare.write_report(small_cmp, out)
    assert (out / "summary.csv").read_text() == "edited by hand"
    (out / "summary.csv").unlink()  # a file it wrote, removed: refused too (not a copy of it)
    with pytest.raises(outputs.OutputError, match=r"summary.csv, which dbnslam wrote, is missing"):
        compare.write_report(small_cmp, out)
    outer = compare.write_report(small_cmp, tmp_path / "outer")
    inner = compare.write_report(small_cmp, outer / "inner")
    (inner / "sub").mkdir()
    (inner / "sub" / "notes.txt").write_text("nested")
    with pytest.raises(outputs.OutputError, match=r"inner/.* is not one of the files"):
        compare.write_report(small_cmp, outer)
    assert (inner / "sub" / "notes.txt").read_text() == "nested"


def test_a_forged_manifest_protects_nothing_it_does_not_describe(tmp_path, small_cmp):
    folder = tmp_path / "thesis"
    (folder / "chapters").mkdir(parents=True)
    (folder / "notes.txt").write_text("mine")
    (folder / "chapters" / "ch1.tex").write_text("\\chapter{One}")
    (folder / outputs.MANIFEST).write_text('{"written_by": "dbnslam"}')
    with pytest.raises(outputs.OutputError, match="does not list the files"):
        compare.write_report(small_cmp, folder)
    forged = {"written_by": "dbnslam", "kind": "report", "files": {}}
    (folder / outputs.MANIFEST).write_text(json.dumps(forged))
    with pytest.raises(outputs.OutputError, match="is not one of the files dbnslam wrote"):
        compare.write_report(small_cmp, folder)
    assert (folder / "chapters" / "ch1.tex").exists() and (folder / "notes.txt").exists()


def test_a_report_never_replaces_a_saved_comparison(tmp_path, small_cmp):
    kept = small_cmp.save(tmp_path / "kept")
    with pytest.raises(outputs.OutputError, match=r"a dbnslam 'comparison', not a 'report'"):
        compare.write_report(small_cmp, kept)
    assert compare.Comparison.load(kept).summary.shape == small_cmp.summary.shape


def test_estimate_never_writes_over_its_input_or_a_users_file(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    data = datasets.load("dissertation")
    datasets.write_csv_dataset(data, tmp_path / "mydata.csv")
    before = (tmp_path / "mydata.csv").read_bytes()
    args = ["estimate", "--dataset", "mydata.csv", "--estimator", "ekf", "--out"]
    assert cli.main([*args, "mydata.csv"]) == 1
    assert "is the input dataset" in capsys.readouterr().err
    assert (tmp_path / "mydata.csv").read_bytes() == before
    (tmp_path / "results.csv").write_text("my results")
    assert cli.main([*args, "results.csv"]) == 1
    assert "not a file dbnslam wrote" in capsys.readouterr().err
    assert (tmp_path / "results.csv").read_text() == "my results"
    (tmp_path / "results.csv").unlink()
    (tmp_path / "results.landmarks.csv").write_text("my landmarks")
    assert cli.main([*args, "results.csv"]) == 1
    assert (tmp_path / "results.landmarks.csv").read_text() == "my landmarks"
    (tmp_path / "results.landmarks.csv").unlink()
    assert cli.main([*args, "ekf.npz"]) == 0
    assert cli.main([*args, "ekf.npz"]) == 0  # its own file: replaced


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
    users = tmp_path / f".report.dbnslam-tmp-backup-{dead.pid}-mine"  # only named like one
    for folder, token in ((stale, "abc"), (live, "def")):
        folder.mkdir()
        (folder / ".dbnslam-tmp-owner").write_text(token)
    users.mkdir()
    (users / "keep.txt").write_text("mine")
    compare.write_report(small_cmp, out)
    assert not stale.exists() and live.exists() and (users / "keep.txt").exists()


def test_every_state_a_kill_can_leave_a_temporary_in_is_swept(tmp_path, small_cmp):
    # killed while the folder was made (empty, or an empty owner file), after the previous
    # report was swapped into it (exactly a toolkit output, no owner file), and halfway
    # through removing it (the owner file, written first and removed last, still there)
    out = tmp_path / "report"
    dead = subprocess.Popen(["true"])
    dead.wait()
    name = f".report.dbnslam-tmp-new-{dead.pid}-"
    (tmp_path / (name + "a1")).mkdir()
    (tmp_path / (name + "a2")).mkdir()
    (tmp_path / (name + "a2") / ".dbnslam-tmp-owner").write_text("")
    swapped = compare.write_report(small_cmp, tmp_path / "previous")
    swapped.rename(tmp_path / (name + "a3"))
    half = tmp_path / (name + "a4")
    half.mkdir()
    (half / ".dbnslam-tmp-owner").write_text("a4")
    (half / "per_step.csv").write_text("x")
    mine = tmp_path / (name + "a5")  # a user's folder named like one: not provably ours
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    compare.write_report(small_cmp, out)
    assert sorted(p.name for p in tmp_path.iterdir()) == [name + "a5", "report"]
    assert (mine / "notes.txt").read_text() == "mine"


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
    assert "no readable" in err[0] and "cannot be written" in err[1]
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


@pytest.mark.parametrize("name", ["d.txt", "d.csv", "d.g2o", "d.mat", "e.npz", "e.landmarks.csv"])
def test_a_fifo_or_a_device_is_refused_at_once_never_waited_on(tmp_path, name):
    """A FIFO would block the read forever: every reader refuses it (and /dev/zero, a
    folder) at once with the toolkit's error; run in a child so a regression cannot hang."""
    import sys

    fifo = tmp_path / name
    os.mkfifo(fifo)
    if name == "e.landmarks.csv":  # the companion of a CSV estimate
        est = tmp_path / "e.csv"
        ekf_est = __import__("dbnslam").ekf.run(datasets.load("dissertation")).estimate()
        ekf_est.save(tmp_path / "x.csv")
        est.write_text(
            (tmp_path / "x.csv").read_text().replace("x.landmarks.csv", "e.landmarks.csv")
        )
        target, loader = est, "load_estimate"
    elif name.endswith(".npz"):
        target, loader = fifo, "load_estimate"
    else:
        target, loader = fifo, "datasets.load"
    code = (
        "import dbnslam as ds, sys\n"
        f"try:\n    ds.{loader}({str(target)!r})\n"
        "except ds.errors.DbnslamError as e:\n    print(e); sys.exit(3)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 3, done.stderr[-500:]
    assert "is a FIFO, not a regular file" in done.stdout
    (tmp_path / "zero.csv").symlink_to("/dev/zero")  # endless
    (tmp_path / "folder.csv").mkdir()
    for other, kind in (("zero.csv", "a device"), ("folder.csv", "a folder")):
        with pytest.raises(DatasetError, match=f"is {kind}, not a regular file"):
            datasets.load(tmp_path / other)


def test_a_folder_that_appears_at_out_during_the_write_is_never_replaced(tmp_path, monkeypatch):
    out = tmp_path / "report"

    def fill(tmp):
        (tmp / "a.txt").write_text("new")
        if fill.user_during_fill:  # the user makes the folder while the report is filled
            out.mkdir()
            (out / "notes.txt").write_text("mine")

    fill.user_during_fill = True
    with pytest.raises(outputs.OutputError, match=r"refusing to replace this folder \(no readable"):
        outputs.write_folder(out, fill, "report")
    assert (out / "notes.txt").read_text() == "mine"
    (out / "notes.txt").unlink()
    out.rmdir()
    real = outputs._renameat2

    def late(a, b, flags):  # ... or in the last instant, after every check
        if flags == outputs._RENAME_NOREPLACE:
            out.mkdir()
            (out / "notes.txt").write_text("mine")
        return real(a, b, flags)

    monkeypatch.setattr(outputs, "_renameat2", late)
    fill.user_during_fill = False
    with pytest.raises(outputs.OutputError, match="appeared while the output was written"):
        outputs.write_folder(out, fill, "report")
    assert (out / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]  # no temporary left
