"""Where a large comparison's time goes: each estimator, the rest of ``compare`` (marginals,
references, metrics), and the report folder (tables, each figure, writing), measured in one
run.  Prints the report's share of the comparison (goal: under 15 %).

``python benchmarks/report_split.py [DATASET]`` (default victoria-park; city-trees-10k is the
other large one).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from dbnslam import compare, datasets  # noqa: E402
from dbnslam.compare.report import FIGURES  # noqa: E402
from dbnslam.graph.elimination import _LAST as structure_cache  # noqa: E402
from dbnslam.plotting import save_png  # noqa: E402


def main(name: str) -> None:
    print(f"load average {os.getloadavg()[0]:.2f}; {name}")
    data = datasets.load(name)
    t0 = time.perf_counter()
    cmp = compare.compare(data, progress=False)
    t_compare = time.perf_counter() - t0
    estimators = {n: e.runtime_s for n, e in cmp.estimates.items()}
    rest = t_compare - sum(estimators.values())
    print(
        "compare "
        + ", ".join(f"{n} {t:.2f} s" for n, t in estimators.items())
        + f", marginals/references/metrics {rest:.2f} s: {t_compare:.2f} s"
    )
    figures = {}
    with tempfile.TemporaryDirectory() as tmp:
        for figure in FIGURES:  # drawn and saved as the report does
            t0 = time.perf_counter()
            for shown, fig in cmp.figures([figure]).items():
                save_png(fig, Path(tmp) / f"{shown}.png")
                plt.close(fig)
            figures[figure] = time.perf_counter() - t0
        structure_cache.clear()  # the report computes its symbolic structure itself
        t0 = time.perf_counter()
        compare.write_report(cmp, Path(tmp) / "report", progress=False)
        t_report = time.perf_counter() - t0
    print("figures " + ", ".join(f"{n} {t:.2f} s" for n, t in figures.items()))
    print(
        f"report folder {t_report:.2f} s (figures {sum(figures.values()):.2f} s of it): "
        f"ratio {t_report / t_compare:.3f} of the comparison (goal < 0.15)"
    )


if __name__ == "__main__":
    with threadpool_limits(1):
        main(sys.argv[1] if len(sys.argv) > 1 else "victoria-park")
