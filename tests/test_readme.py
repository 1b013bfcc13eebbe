"""The commands of the README and of the documentation pages (``docs/*.md``) run as written:
every shell command and Python block, shortened where it is long (fewer runs, a shorter
dataset), in a folder of its own."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: The README first, then the site's pages with examples, in the order a reader meets them.
PAGES = [README] + [
    ROOT / "docs" / name
    for name in (
        "getting-started.md",
        "validate.md",
        "association.md",
        "datasets.md",
        "files.md",
        "notebooks.md",
        "consistency.md",
        "teaching.md",
        "speed.md",
        "results.md",
    )
]

#: What makes a long example short enough for the suite: the same commands, less work.
SHORTER = (
    ("victoria-park", "victoria-park-1k"),
    ("--runs 50", "--runs 4"),
    ("runs=50", "runs=4"),
    ("heading-sigma=1,2,5,10", "heading-sigma=5"),  # a sweep of one point: the same code
    ("fixed-lag.lag=5,10,20,50", "fixed-lag.lag=5"),  # both fixed-lag sweeps
    ("city-trees-1k", "loop"),  # the tour and the exports: the same calls on a smaller world
    ("explore --out explorer.html", "explore --steps 1 --out explorer.html"),
    ("victoria-park-1k --without-ids", "loop --without-ids"),  # JCBB on a small world
)


def _blocks(kind: str, pages=None) -> list[str]:
    """The fenced blocks of ``pages`` (default: the README and the docs pages) whose info
    string is ``kind`` ('' for untagged)."""
    out = []
    for page in pages or PAGES:
        text = page.read_text(encoding="utf-8")
        out += [
            m.group(2)
            for m in re.finditer(r"^```(\w*)\n(.*?)^```", text, re.S | re.M)
            if m.group(1) == kind
        ]
    return out


def _shorter(text: str) -> str:
    for long, short in SHORTER:
        text = text.replace(long, short).replace("victoria-park-1k-1k", "victoria-park-1k")
    return text


def _commands(pages=None) -> list[str]:
    """Every ``dbnslam`` command line of the README and the pages (continuations joined; the
    usage synopsis with its brackets is not a command), and the set-up lines left out (they
    make venvs); of ``pages`` only, when given."""
    out = []
    for block in _blocks("sh", pages) + _blocks("", pages):
        joined = block.replace("\\\n", " ")
        for line in joined.splitlines():
            line = line.split("#")[0].strip()
            if line.startswith("dbnslam ") and "[" not in line and "|" not in line:
                out.append(line)
    return list(dict.fromkeys(out))  # a command two pages show runs once


def test_the_readme_has_the_commands_this_test_runs():
    commands = _commands()
    assert any(c.startswith("dbnslam estimate") for c in commands)
    assert any(c.startswith("dbnslam consistency") for c in commands)
    assert len(_blocks("python")) >= 3


@pytest.mark.slow
@pytest.mark.parametrize("page", [p for p in PAGES if _commands([p])], ids=lambda p: p.name)
def test_every_command_of_the_readme_runs_as_written(tmp_path, page):
    # page by page (each in a folder of its own, its commands in order): the pages run side
    # by side on the suite's workers
    env = {**os.environ, "MPLBACKEND": "Agg"}
    for command in _commands([page]):
        args = shlex.split(_shorter(command))
        args[0:1] = [sys.executable, "-m", "dbnslam"]
        done = subprocess.run(args, cwd=tmp_path, env=env, capture_output=True, text=True)
        assert done.returncode == 0, f"{command}\n{done.stderr[-1500:]}"


_PLACEHOLDERS = """
import dbnslam as ds
_r = ds.ekf.run(data).estimate()  # the dataset of the blocks before
P_mean, P_cov = _r.pose_mean, _r.pose_cov
ids, M, C, F = _r.landmark_ids, _r.landmark_mean, _r.landmark_cov, _r.final_cov


def my_filter(d):
    return ds.ekf.run(d).estimate("mine")
"""


@pytest.mark.slow
def test_every_python_block_of_the_readme_runs(tmp_path, monkeypatch):
    # the blocks run in order in one namespace, as a reader pastes them into one notebook; the
    # schema example's placeholders (P_mean, ... , my_filter) are what the text says they are
    monkeypatch.chdir(tmp_path)
    import matplotlib.pyplot as plt

    namespace: dict = {"__name__": "readme"}
    request_close = plt.close  # the blocks' figures (cmp.figures()) are the reader's to close
    for block in _blocks("python"):
        code = _shorter(block)
        if "P_mean" in code:  # the schema example: its arrays are your filter's
            exec(_PLACEHOLDERS, namespace)  # noqa: S102 - the README's own examples
        if "my_filter" in code:  # worker processes cannot import a function defined here
            code = code.replace('"mine": my_filter}', '"mine": my_filter}, executor="serial"')
        exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102
    for fig in namespace.get("figs", {}).values():
        request_close(fig)
