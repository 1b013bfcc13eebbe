"""The command line: the datasets table, the version, one-line errors with exit code 1."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

import dbnslam
from dbnslam import cli, datasets


@pytest.mark.slow
def test_datasets_lists_every_dataset_with_victoria_park_counts(capsys):
    assert cli.main(["datasets"]) == 0
    out = capsys.readouterr().out
    for name in datasets.available():
        assert name in out
    vp = next(line for line in out.splitlines() if line.startswith("victoria-park "))
    assert vp.split()[1:4] == ["6969", "151", "3640"]
    assert max(map(len, out.splitlines())) <= 100  # no description column unless --long
    assert cli.main(["datasets", "--long"]) == 0
    assert datasets.describe("plaza1") in capsys.readouterr().out


@pytest.mark.slow
def test_the_static_catalogue_is_what_loading_finds():
    # dbnslam datasets and --help answer from dbnslam.catalogue without loading anything
    from dbnslam import catalogue
    from dbnslam.compare.builtins import ESTIMATORS

    assert catalogue.ESTIMATORS == ESTIMATORS
    assert list(catalogue.DATASETS) == datasets.available()
    for name, (sizes, _) in catalogue.DATASETS.items():
        summary = datasets.load(name).summary()
        assert tuple(summary[c] for c in catalogue.COLUMNS) == sizes, name


def test_help_and_datasets_import_nothing_heavy():
    import subprocess
    import sys

    probe = (
        "import sys; from dbnslam import cli\n"
        "for argv in (['--help'], ['--version'], ['datasets']):\n"
        "    try: cli.main(argv)\n"
        "    except SystemExit: pass\n"
        "names = ('gtsam', 'numpy', 'pandas', 'matplotlib', 'scipy')\n"
        "heavy = [m for m in names if m in sys.modules]\n"
        "print('heavy:', heavy, file=sys.stderr)\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert out.stderr.strip().splitlines()[-1] == "heavy: []", out.stderr[-500:]


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"dbnslam {dbnslam.__version__}"


def test_library_errors_become_one_line_and_exit_code_1(monkeypatch, capsys, tmp_path):
    def broken(name, **options):
        raise datasets.DatasetError("x.txt:3: ODOMETRY: field dx is 'a', expected a number")

    monkeypatch.setattr(datasets, "load", broken)
    out = str(tmp_path / "e.npz")
    assert cli.main(["estimate", "--dataset", "x.txt", "--estimator", "ekf", "--out", out]) == 1
    err = capsys.readouterr().err
    assert err == "dbnslam: error: x.txt:3: ODOMETRY: field dx is 'a', expected a number\n"


def test_bad_arguments_exit_non_zero(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["frobnicate"])
    assert info.value.code == 1
    err = capsys.readouterr().err
    assert err.startswith("dbnslam: error: argument COMMAND: invalid choice: 'frobnicate'")
    assert err.count("\n") == 1
    assert cli.main([]) == 2  # no command: usage on stderr, exit 2 as argparse does
    err = capsys.readouterr().err
    assert err.startswith("usage: dbnslam") and "a command is required" in err


@pytest.mark.slow
def test_installed_console_script_runs():
    exe = shutil.which("dbnslam")
    cmd = [exe, "--version"] if exe else [sys.executable, "-m", "dbnslam", "--version"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    assert out.stdout.startswith("dbnslam ")


def test_ctrl_c_during_start_up_is_one_line_and_exit_130():
    import signal
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "dbnslam", "compare", "--dataset", "esde", "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a shell's background job ignores SIGINT and children inherit that: restore it
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    # wait until the interpreter handles SIGINT itself (bit 2 of SigCgt), then a little more:
    # inside the command's imports of numpy, gtsam and matplotlib (about 2 s)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        with open(f"/proc/{proc.pid}/status") as fh:
            status = fh.read()
        caught = int(next(x for x in status.splitlines() if x.startswith("SigCgt")).split()[1], 16)
        if caught & (1 << (signal.SIGINT - 1)):
            break
        time.sleep(0.02)
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert err.strip() == "dbnslam: interrupted"


def test_cli_bad_numbers_are_one_line(tmp_path, capsys):
    assert cli.main(["compare", "--seed", "-1", "--out", str(tmp_path / "r")]) == 1
    assert cli.main(["compare", "--runs", "-2", "--out", str(tmp_path / "r")]) == 1
    assert cli.main(["dbn", "--steps", "0", "--out", str(tmp_path / "d")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("dbnslam: error: ") for line in err)
    assert "--seed must be >= 0" in err[0] and "--runs must be >= 0" in err[1]
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_ctrl_c_swallowed_on_its_way_still_ends_the_command(monkeypatch, capsys):
    # a library that catches the interrupted import's ImportError (or an exception inside a
    # callback) must not turn Ctrl-C into a finished run with exit code 0
    import os
    import signal

    def swallowing(args):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            import time

            time.sleep(0.5)  # the handler runs here
        except KeyboardInterrupt:
            pass  # what a careless library does
        return 0

    monkeypatch.setattr(cli, "cmd_datasets", swallowing)
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        assert cli.main(["datasets"]) == 130
    finally:  # main leaves the signals ignored after an interrupt (the process exits next)
        for sig, handler in before.items():
            signal.signal(sig, handler)
    assert capsys.readouterr().err.strip() == "dbnslam: interrupted"


def test_runs_and_scheduler_are_checked_before_any_work(tmp_path, monkeypatch, capsys):
    from dbnslam import cli as cli_module
    from dbnslam import cli_executors

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(cli_executors, "SCHEDULER_TIMEOUT_S", 1)
    base = ["consistency", "--world", "loop", "--runs", "4", "--no-progress"]
    assert cli_module.main(["compare", "--runs", str(10**9)]) == 1
    assert "more than 100000" in capsys.readouterr().err
    lab = ["consistency", "--world", "loop", "--no-progress"]
    assert cli_module.main([*lab, "--runs", str(10**12)]) == 1  # was a MemoryError
    assert "more than 100000" in capsys.readouterr().err
    assert cli_module.main([*lab, "--runs", "4", "--seed", "-5"]) == 1  # was a traceback
    assert "seed must be a whole number >= 0" in capsys.readouterr().err
    for address, message in (
        ("not a url", "not a scheduler address"),
        ("", "not a scheduler address"),
        ("tcp://127.0.0.1:1", "no Dask scheduler answered within 1 s"),
    ):
        assert cli_module.main([*base, "--scheduler", address]) == 1
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not list(tmp_path.iterdir())  # nothing written
