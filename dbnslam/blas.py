"""One BLAS thread where the toolkit's own mid-size LAPACK calls run (the comparison's tables
and verdicts, an estimate's validation, Monte Carlo runs in this process): measured on Victoria
Park's tables (eigenvalues and Cholesky factors of 305 x 305 joints, benchmarks/blas_load.py),
OpenBLAS's own threads made them 3.6x slower under a load of busy processes and 1.2x slower
even on an idle machine, against 1.4x under the same load at one thread.  The estimators keep
the caller's setting (a large EKF's update is a BLAS product worth its threads)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from threadpoolctl import ThreadpoolController

__all__ = ["one_thread"]

_CONTROLLER: list[ThreadpoolController] = []  # made on first use: it looks up the libraries


@contextmanager
def one_thread() -> Iterator[None]:
    """BLAS and OpenMP at one thread inside the block, the caller's setting restored after
    (17 us a use)."""
    if not _CONTROLLER:
        _CONTROLLER.append(ThreadpoolController())
    with _CONTROLLER[0].limit(limits=1):
        yield
