"""The notebooks run top to bottom on the installed toolkit (CI shrinks their run lengths
through the CI / DBNSLAM_QUICK environment variable), and are committed without outputs."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_all_six_notebooks_are_there():
    assert [p.stem[:2] for p in NOTEBOOKS] == ["01", "02", "03", "04", "05", "06"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_committed_without_outputs(path):
    book = nbformat.read(path, as_version=4)
    for cell in book.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, path.name


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
@pytest.mark.slow
def test_notebook_runs_top_to_bottom(path, tmp_path, monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")  # headless
    monkeypatch.setenv("JUPYTER_PLATFORM_DIRS", "1")
    if os.environ.get("CI"):
        monkeypatch.setenv("DBNSLAM_QUICK", "1")
    book = nbformat.read(path, as_version=4)
    client = NotebookClient(
        book, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    images = sum(
        "image/png" in out.get("data", {})
        for cell in book.cells
        if cell.cell_type == "code"
        for out in cell.outputs
    )
    assert images >= 1, f"{path.name} drew no figure"
    # no cell ends in a stray matplotlib object (an "<Axes: ...>" or "Text(...)" printed)
    stray = re.compile(r"^(<(Axes|matplotlib|Figure)|Text\(|\[<matplotlib)")
    for cell in book.cells:
        for out in cell.get("outputs", []):
            text = out.get("data", {}).get("text/plain", "")
            if "image/png" not in out.get("data", {}):
                assert not stray.match(text), f"{path.name}: stray output {text[:60]!r}"
            # nor numpy scalar reprs or raw dataclass reprs in printed text
            printed = text + out.get("text", "")
            for raw in ("np.float64(", "np.int64(", "AssociationRecord(step=", "<Decision."):
                assert raw not in printed, f"{path.name}: raw repr {raw!r} in {printed[:80]!r}"


@pytest.mark.slow
def test_the_explorer_notebook_runs_as_a_plain_script(tmp_path):
    # its code cells, concatenated, run in a Python without a notebook front end
    book = nbformat.read(NOTEBOOKS[-1], as_version=4)
    script = tmp_path / "explorer.py"
    script.write_text("\n\n".join(c.source for c in book.cells if c.cell_type == "code"))
    env = {**os.environ, "MPLBACKEND": "Agg", "DBNSLAM_QUICK": "1"}
    done = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "largest gap to ekf.run of the prefix: 0.0" in done.stdout


def test_the_notebooks_prose_states_no_number_of_a_run():
    # what a run measured is printed by the run (true in the quick mode and at full length
    # alike); the prose keeps to what holds either way: no measured values, bands or ranges
    import json

    measured = re.compile(
        r"about \d+\.\d+|\[\d+\.\d+, \d+\.\d+\]|\d+(\.\d+)?\s*[–-]\s*\d+(\.\d+)?\s*%"
        r"|slope of \d|\d+(\.\d+)?\s*times (cheaper|faster|slower)"
    )
    for path in NOTEBOOKS:
        for cell in json.loads(path.read_text(encoding="utf-8"))["cells"]:
            if cell["cell_type"] == "markdown":
                text = "".join(cell["source"])
                found = measured.search(text)
                assert found is None, f"{path.name}: {text[max(0, found.start() - 60) :][:120]!r}"
