"""What ``validate`` costs (issue: under 60 s for the loop world with a 20-run Monte Carlo; the
probes and the noise calibration under 20 % of a plain ``compare`` of the same data).

Times, in one process, on ``DATASET`` (default ``victoria-park``):

* ``compare``: ``compare(data, ("ekf", "isam2", "batch"), external={"mine": filter})``, the
  toolkit's own EKF as the outside filter ``mine``;
* the probes: ``validate``'s six probe worlds, the filter's calls in worker processes;
* the noise calibration from that comparison's batch optimum (two solves, as ``validate``);

and prints the ratio (probes + calibration) / compare; then ``dbnslam validate`` on the loop
world with 20 runs, end to end in a fresh process.  ``python benchmarks/validate.py
[DATASET]``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import dbnslam as ds
from dbnslam.compare import validation


def mine(data):
    return ds.ekf.run(data).estimate("mine")


def main() -> None:
    name = sys.argv[1] if len(sys.argv) > 1 else "victoria-park"
    data = ds.datasets.load(name)
    t0 = time.perf_counter()
    cmp = ds.compare.compare(data, external={"mine": mine}, progress=False)
    t_compare = time.perf_counter() - t0
    t0 = time.perf_counter()
    sensor, R, Q, P0 = validation._noise_template(data, "loop")
    validation._probes("mine", mine, sensor, R, Q, P0, False, 600.0, None)
    t_probes = time.perf_counter() - t0
    t0 = time.perf_counter()
    validation._noise(data, cmp, validation.NOISE_ITERATIONS)
    t_noise = time.perf_counter() - t0
    ratio = (t_probes + t_noise) / t_compare
    print(f"{name}: compare {t_compare:.1f} s; probes {t_probes:.1f} s, noise calibration "
          f"{t_noise:.1f} s: {ratio:.0%} of the comparison (goal under 20 %)")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        Path(tmp, "mine_filter.py").write_text(
            "import dbnslam as ds\n\n\ndef mine(data):\n    return ds.ekf.run(data).estimate('m')\n"
        )
        t0 = time.perf_counter()
        done = subprocess.run(
            [sys.executable, "-m", "dbnslam", "validate", "--estimate", "m=mine_filter:mine",
             "--dataset", "loop", "--runs", "20", "--no-progress", "--out", "v"],
            cwd=tmp, capture_output=True, text=True, env={**os.environ, "MPLBACKEND": "Agg"},
        )  # fmt: skip
        t_cli = time.perf_counter() - t0
    print(f"dbnslam validate --dataset loop --runs 20: {t_cli:.1f} s end to end, exit "
          f"{done.returncode} (goal under 60 s)")  # fmt: skip


if __name__ == "__main__":
    main()
