"""BLAS threads on a busy machine (issue 40, part 3): a Victoria Park comparison's tables and
estimate validation, timed on an idle machine and under a load this script starts itself (busy
processes, one per core and more), with OpenBLAS's default threads and with one.

The comparison is computed once (its estimators are not what is timed); what is timed is
``compare``'s tabulation from those estimates (the summary, per-step and landmark tables, the
verdicts with their joint tests: mid-size LAPACK calls on the 305 x 305 final joints) and a
``dataclasses.replace`` of every estimate (its validation).  Prints each time and the ratio of
loaded to idle (goal: within 1.3x at one thread).  ``python benchmarks/blas_load.py [busy]``
(default: 4 busy processes on this machine's cores).
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import sys
import time

from threadpoolctl import threadpool_info, threadpool_limits

from dbnslam import compare, datasets
from dbnslam.compare.core import _tables, _tabulate


def _busy(stop) -> None:
    x = 0
    while not stop.is_set():
        x = (x * 1103515245 + 12345) % 2**31  # pure interpreter work: a core kept busy


def _work(cmp, tables) -> float:
    t0 = time.perf_counter()
    tables(cmp.data, cmp.estimates, cmp.references, cmp.association, cmp.results, cmp.seconds)
    for est in cmp.estimates.values():
        dataclasses.replace(est, final_cov=None if est.final_cov is None else est.final_cov.copy())
    return time.perf_counter() - t0


def _best(cmp, threads, repeats=5) -> float:
    """``threads``: OpenBLAS's own (the tables unlimited, as before dbnslam.blas) or ``1`` (the
    toolkit's tables as they run now, on one thread)."""
    tables = _tables if threads != 1 else _tabulate
    with threadpool_limits(threads):
        return min(_work(cmp, tables) for _ in range(repeats))


def main() -> None:
    busy = int(sys.argv[1]) if len(sys.argv) > 1 else 4
    data = datasets.load("victoria-park")
    cmp = compare.compare(data, progress=False, jobs=1)
    default = max((i.get("num_threads", 1) for i in threadpool_info()), default=1)
    idle = {t: _best(cmp, t) for t in (default, 1)}
    stop = multiprocessing.Event()
    load = [multiprocessing.Process(target=_busy, args=(stop,)) for _ in range(busy)]
    for p in load:
        p.start()
    time.sleep(2)
    try:
        loaded = {t: _best(cmp, t) for t in (default, 1)}
        during = os.getloadavg()[0]
    finally:
        stop.set()
        for p in load:
            p.join()
    for t in (default, 1):
        print(
            f"BLAS threads {t}: idle {idle[t]:.2f} s, with {busy} busy processes "
            f"{loaded[t]:.2f} s ({loaded[t] / idle[t]:.2f}x; goal <= 1.3x at one thread)"
        )
    print(f"load average during the loaded runs {during:.2f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
