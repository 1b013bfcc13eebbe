"""Every speed ratio the project tracks, in one go: runs each benchmark script below in its own
process, one after the other, and prints what each prints (its ratios) with the load average
before and after each (this machine is shared: a ratio measured in one run is comparable, an
absolute time is not).  ``--markdown`` prints them as the rows of the README's speed table.

``python benchmarks/run_all.py [--markdown] [--quick]`` (``--quick``: the small cases only).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: (script, arguments, arguments with --quick)
BENCHMARKS = (
    ("ekf_floor.py", [], ["loop-2000", "esde"]),
    ("compiled_ekf.py", [], None),
    ("report_split.py", ["victoria-park"], ["city-trees-1k"]),
    ("report_split.py", ["city-trees-10k"], None),
    ("isam2_native.py", ["victoria-park", "city-trees-10k"], ["city-trees-1k"]),
    ("long_chain.py", [], ["--steps", "1000"]),
    ("trajectory_nees.py", [], None),
    ("association_scoring.py", [], None),
    ("consistency.py", [], None),
    ("lab.py", ["200"], None),
    ("end_to_end.py", [], None),
)


def run(script: str, args: list[str]) -> list[str]:
    before = os.getloadavg()[0]
    done = subprocess.run(
        [sys.executable, str(HERE / script), *args], capture_output=True, text=True, check=False
    )
    after = os.getloadavg()[0]
    if done.returncode:
        tail = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        return [f"failed (exit {done.returncode}): {tail}"]
    lines = [ln.strip() for ln in done.stdout.splitlines() if ln.strip()]
    return [*lines, f"(load average {before:.2f} before, {after:.2f} after)"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--markdown", action="store_true")
    parser.add_argument("--quick", action="store_true")
    opts = parser.parse_args()
    rows = []
    for script, args, quick in BENCHMARKS:
        if opts.quick and quick is None:
            continue
        use = quick if opts.quick else args
        name = " ".join([script, *use])
        print(f"# {name}", file=sys.stderr, flush=True)
        lines = run(script, use)
        rows.append((name, lines))
        if not opts.markdown:
            print(f"{name}:")
            for line in lines:
                print(f"    {line}")
    if opts.markdown:
        print("| benchmark | result |\n| --- | --- |")
        for name, lines in rows:
            print(f"| `{name}` | {'; '.join(lines)} |")


if __name__ == "__main__":
    main()
