"""Pages generated at build time (mkdocs-gen-files): the command-line reference from the
argparse parser, the design document, the notebooks (executed by mkdocs-jupyter), and the
examples, run here with their output.  ``DBNSLAM_QUICK=1`` (set by the test suite under CI)
shortens the notebooks and the examples, as it does in the tests."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import mkdocs_gen_files

from dbnslam import cli

ROOT = Path(__file__).resolve().parents[1]


def _cli_reference() -> str:
    os.environ["COLUMNS"] = "100"  # argparse wraps to the terminal; the page is fixed width
    parser = cli.build_parser()
    lines = [
        "# Command line",
        "",
        "Generated from the `dbnslam` command's own parser (`dbnslam.cliargs`) when the site is",
        "built. Every error is one line on stderr and exit code 1.",
        "",
        "```text",
        parser.format_help().rstrip(),
        "```",
        "",
    ]
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, command in sub.choices.items():
        lines += [f"## dbnslam {name}", "", "```text", command.format_help().rstrip(), "```", ""]
    return "\n".join(lines)


def _design() -> str:
    return (ROOT / "DESIGN.md").read_text(encoding="utf-8")


def _examples() -> str:
    lines = [
        "# Examples",
        "",
        "Each example runs when the site is built; its output is below it.",
        "",
    ]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    for path in sorted((ROOT / "examples").glob("*.py")):
        done = subprocess.run(
            [sys.executable, str(path)], cwd=ROOT, env=env, capture_output=True, text=True
        )
        if done.returncode != 0:
            raise RuntimeError(f"{path.name} failed while building the site:\n{done.stderr}")
        source = path.read_text(encoding="utf-8")
        lines += [
            f"## {path.name}",
            "",
            f"`python examples/{path.name}`",
            "",
            "```python",
            source.rstrip(),
            "```",
            "",
            "Its output:",
            "",
            "```text",
            done.stdout.rstrip(),
            "```",
            "",
        ]
    return "\n".join(lines)


with mkdocs_gen_files.open("cli.md", "w") as f:
    f.write(_cli_reference())
with mkdocs_gen_files.open("design.md", "w") as f:
    f.write(_design())
with mkdocs_gen_files.open("examples.md", "w") as f:
    f.write(_examples())
for notebook in sorted((ROOT / "notebooks").glob("*.ipynb")):
    with mkdocs_gen_files.open(f"notebooks/{notebook.name}", "wb") as f:
        f.write(notebook.read_bytes())
