"""End to end, as a user runs them, each in a fresh process: ``dbnslam compare --dataset
victoria-park`` and ``--dataset city-trees-10k`` (goal: each under 30 s on an idle 2-core
machine), with the split the command prints (each estimator, references and metrics, figures,
tables and pages), and the docs' 4-noise consistency sweep (goal: under 2 minutes).

``python benchmarks/end_to_end.py [compare] [sweep]`` (default both).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: The sweep of docs/consistency.md: 8 estimators, 50 runs, 4 heading noises.
SWEEP = [
    "consistency",
    "--world",
    "esde",
    "--sensor",
    "range-bearing",
    "--measurement-sigma",
    "0.0872665",
    "0.05",
    "--odometry-sigma",
    "0.025",
    "0.01",
    "0.0872665",
    "--runs",
    "50",
    "--seed",
    "2026",
    "--sweep",
    "heading-sigma=1,2,5,10",
]


def timed(args: list[str], out: Path) -> tuple[float, str]:
    """Wall seconds of ``dbnslam ARGS --out OUT --no-progress`` and its ``time:`` line."""
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "dbnslam", *args, "--out", str(out), "--no-progress"],
        capture_output=True,
        text=True,
        check=False,
    )
    wall = time.perf_counter() - t0
    if done.returncode:
        raise SystemExit(f"dbnslam {' '.join(args)} failed: {done.stderr.strip()[-300:]}")
    split = [ln for ln in done.stdout.splitlines() if ln.startswith("time: ")]
    return wall, (split[0] if split else "")


def main(parts) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        if "compare" in parts:
            for name in ("victoria-park", "city-trees-10k"):
                load = os.getloadavg()[0]
                wall, split = timed(["compare", "--dataset", name], Path(tmp) / name)
                print(
                    f"dbnslam compare --dataset {name}: {wall:.1f} s wall (goal 30 s; load "
                    f"{load:.2f} before); {split}"
                )
        if "sweep" in parts:
            load = os.getloadavg()[0]
            wall, _ = timed(SWEEP, Path(tmp) / "sweep")
            print(
                f"dbnslam consistency, 4-noise sweep (8 estimators x 50 runs x 4): {wall:.1f} s "
                f"wall (goal 120 s; load {load:.2f} before)"
            )


if __name__ == "__main__":
    main(sys.argv[1:] or ("compare", "sweep"))
