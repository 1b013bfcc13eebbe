"""The documentation site builds in strict mode (a warning fails it), with the notebooks (from
their sources: tests/test_notebooks.py executes them) and the examples executed (shortened
under CI, as the notebook tests are), and its generated pages hold what they are generated
from."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from dbnslam import cli

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_site_builds_strict_with_the_notebooks(tmp_path):
    # the notebooks are executed once in the suite, by tests/test_notebooks.py; here the site is
    # built from their sources (the published build executes them: mkdocs.yml)
    env = {**os.environ, "MPLBACKEND": "Agg", "DBNSLAM_DOCS_EXECUTE": "false"}
    if os.environ.get("CI"):
        env["DBNSLAM_QUICK"] = "1"
    site = tmp_path / "site"
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert not (ROOT / "site").exists() or (ROOT / "site") != site  # the output stays in tmp
    pages = {p.relative_to(site).as_posix() for p in site.rglob("index.html")}
    for page in ("index.html", "cli/index.html", "api/index.html", "results/index.html"):
        assert page in pages, sorted(pages)
    reference = (site / "cli" / "index.html").read_text(encoding="utf-8")
    sub = next(a for a in cli.build_parser()._actions if hasattr(a, "choices") and a.choices)
    for command in sub.choices:  # every command of the parser has its section
        assert f"dbnslam {command}" in reference
    notebook = (site / "notebooks" / "02_dbn_walkthrough" / "index.html").read_text()
    assert "jp-CodeCell" in notebook and "import dbnslam" in notebook  # its cells, rendered
    api = (site / "api" / "index.html").read_text(encoding="utf-8")
    assert "dbnslam.exports.write_tum" in api or "write_tum" in api
    examples = (site / "examples" / "index.html").read_text(encoding="utf-8")
    assert "filterpy_ekf_slam.py" in examples and "Its output" in examples
