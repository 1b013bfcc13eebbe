"""Many independent runs, on local processes, in this process, on any executor or on a Dask
cluster - and stopped promptly, leaving no process behind, when the user interrupts.

The local pool's workers ignore SIGINT (a Ctrl-C in a terminal goes to the whole process group:
only the parent acts on it) and take SIGTERM's default action; on the first KeyboardInterrupt,
SIGTERM or any error in the parent, pending runs are dropped and running workers terminated
(``multiprocessing.Pool.terminate``) before the exception goes on, with further Ctrl-C ignored
while that cleanup runs.  On a Dask cluster or another executor the futures are cancelled.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Sequence

from .progress import progress_bar

__all__ = ["run_tasks"]


def _worker_signals() -> None:
    """A worker's signals: SIGINT ignored (the parent decides), SIGTERM kills it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


class _Shielded:
    """SIGINT ignored in the main thread while the work is torn down (a second Ctrl-C must not
    interrupt the termination of the workers)."""

    def __enter__(self):
        self.previous = None
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        return self

    def __exit__(self, *exc):
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
        return False


def _local(fn: Callable, tasks: Sequence, workers: int, bar) -> list:
    pool = multiprocessing.get_context().Pool(workers, initializer=_worker_signals)
    try:
        results = []
        for result in pool.imap(fn, tasks, chunksize=1):  # in order, as they finish
            results.append(result)
            bar.update()
        pool.close()
        return results
    except BaseException:
        with _Shielded():
            pool.terminate()  # SIGTERM to every worker, pending tasks dropped
            pool.join()
        raise
    finally:
        pool.join()


def _futures(executor, fn: Callable, tasks: Sequence, dask: bool, bar) -> list:
    if dask:
        futures = executor.map(fn, tasks, pure=False)
    else:
        futures = [executor.submit(fn, t) for t in tasks]
    try:
        if dask:
            from distributed import as_completed  # dask is optional: imported only to use it
        else:
            from concurrent.futures import as_completed
        for _ in as_completed(futures):
            bar.update()
        return executor.gather(futures) if dask else [f.result() for f in futures]
    except BaseException:
        with _Shielded():
            if dask:
                executor.cancel(futures)
            else:
                for f in futures:
                    f.cancel()
        raise


def run_tasks(
    fn: Callable,
    tasks: Sequence,
    executor=None,
    progress: bool | None = None,
    description: str = "runs",
) -> list:
    """``[fn(t) for t in tasks]``, in order, on ``executor``: ``None`` (local processes, as
    many as cores or tasks), ``"serial"`` (this process), a ``concurrent.futures`` executor
    (anything with ``submit``), or a Dask ``distributed.Client``.  ``fn`` and the tasks must be
    picklable except in serial.  ``progress``: one bar over the tasks, counting each as it
    finishes, wherever it runs (default: only on a terminal).  Interrupted, it stops the work
    (module docstring) and re-raises."""
    dask = hasattr(executor, "gather") and hasattr(executor, "map")
    if executor not in (None, "serial") and not dask and not hasattr(executor, "submit"):
        raise TypeError(f"not an executor: {type(executor).__name__}")
    with progress_bar(len(tasks), description, progress, unit="run") as bar:
        if executor == "serial":
            results = []
            for t in tasks:
                results.append(fn(t))
                bar.update()
            return results
        if executor is None:
            return _local(fn, tasks, max(1, min(len(tasks), os.cpu_count() or 1)), bar)
        return _futures(executor, fn, tasks, dask, bar)
