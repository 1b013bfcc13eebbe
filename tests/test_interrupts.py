"""An interrupt stops parallel work promptly: Ctrl-C (once or twice) or SIGTERM during a Monte
Carlo, from the command line or from Python, ends it within seconds and leaves no process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest


def _session(sid: int) -> list[int]:
    """The live processes of session ``sid`` (the command and anything it started)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if os.getsid(int(entry.name)) == sid:
                    stat = (entry / "stat").read_text()
                    if stat.rsplit(")", 1)[1].split()[0] != "Z":  # not a zombie
                        out.append(int(entry.name))
            except (ProcessLookupError, PermissionError, FileNotFoundError):
                continue
    return out


def _start(args: list[str]) -> subprocess.Popen:
    proc = subprocess.Popen(
        args,
        start_new_session=True,  # a session of its own, like a command typed in a terminal
        # with Ctrl-C's default action, as a terminal gives it (an earlier test in this worker
        # process, a Dask cluster say, may leave SIGINT ignored, which a child inherits)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    deadline = time.monotonic() + 90
    while len(_session(proc.pid)) < 3:  # the command and its two workers are running
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the workers never started"
        time.sleep(0.1)
    time.sleep(1.0)  # well inside the runs
    return proc


def _finish(proc: subprocess.Popen, timeout: float = 60) -> str:
    """The command's stderr once it ended; one that does not end is killed (its pipes closed)
    and the test fails saying so."""
    try:
        return proc.communicate(timeout=timeout)[1]
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        err = proc.communicate()[1]
        raise AssertionError(
            f"still running {timeout:g} s after the signal: {err[-500:]}"
        ) from None


LAB = ["consistency", "--world", "loop", "--runs", "400", "--estimators", "ekf", "isam2"]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("sig", "presses", "code"),
    [(signal.SIGINT, 1, 130), (signal.SIGINT, 2, 130), (signal.SIGTERM, 1, 143)],
    ids=["ctrl-c", "ctrl-c-twice", "sigterm"],
)
def test_the_command_stops_its_workers_at_once(tmp_path, sig, presses, code):
    proc = _start([sys.executable, "-m", "dbnslam", *LAB, "--out", str(tmp_path / "lab")])
    started = time.monotonic()
    for _ in range(presses):  # Ctrl-C reaches the whole process group, workers included
        os.killpg(proc.pid, sig) if sig == signal.SIGINT else proc.send_signal(sig)
        time.sleep(0.05)
    err = _finish(proc)
    assert proc.returncode == code, err
    assert time.monotonic() - started < 10
    assert err.strip().splitlines()[-1] in ("dbnslam: interrupted", "dbnslam: terminated")
    time.sleep(0.5)
    assert _session(proc.pid) == [], "a worker outlived the command"
    assert not (tmp_path / "lab").exists()


_SCRIPT = """
import dbnslam as ds
ds.compare.monte_carlo("loop", runs=400, estimators=("ekf", "isam2"))
"""


@pytest.mark.slow
@pytest.mark.parametrize("presses", [1, 2])
def test_monte_carlo_from_python_stops_its_workers_on_keyboard_interrupt(presses):
    proc = _start([sys.executable, "-c", _SCRIPT])
    started = time.monotonic()
    for _ in range(presses):
        os.killpg(proc.pid, signal.SIGINT)
        time.sleep(0.05)
    err = _finish(proc)
    assert "KeyboardInterrupt" in err and proc.returncode != 0
    assert time.monotonic() - started < 10
    time.sleep(0.5)
    assert _session(proc.pid) == [], "a worker outlived the interpreter"
