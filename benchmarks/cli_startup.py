"""How long the command takes to answer what needs no computation: ``dbnslam --help``,
``--version`` and ``datasets`` against ``python -c "import dbnslam"`` (the interpreter and the
package's own import), best of five each, as ratios measured in this one run."""

from __future__ import annotations

import os
import subprocess
import sys
import time


def best(args: list[str], repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(args, check=True, capture_output=True, env={**os.environ})
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    base = best([sys.executable, "-c", "import dbnslam"])
    print(f"python -c 'import dbnslam'   {base:6.3f} s")
    for argv in (["--help"], ["--version"], ["datasets"]):
        t = best([sys.executable, "-m", "dbnslam", *argv])
        print(f"dbnslam {' '.join(argv):20s} {t:6.3f} s  ({t / base:.2f}x the import)")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
