"""Many independent runs: on local processes, in this process, or on any executor a user gives
(a ``concurrent.futures`` executor, a Dask ``distributed.Client`` or scheduler address, a
submitit executor - SLURM job arrays - or anything with ``submit``) - and a run that dies,
hangs or raises is a failed run, never a hang or the end of the others.

Local processes (the default) are the toolkit's own pool: each worker takes one task at a time
over a pipe, so the parent always knows which task a worker holds.  A worker that exits
(``sys.exit``, ``os._exit``) or is killed (SIGKILL: what the OOM killer sends) fails its task
with the reason, and a fresh worker takes the next; a task that runs past ``timeout`` seconds is
ended by killing its worker.  The workers ignore SIGINT (a Ctrl-C in a terminal goes to the
whole process group: only the parent acts on it) and take SIGTERM's default action; on the
first KeyboardInterrupt, SIGTERM or any error in the parent every worker is killed at once and
the exception goes on, further Ctrl-C ignored while that cleanup runs.

On another executor the futures are waited on as they finish (``done()`` where they have it);
a ``timeout`` there ends the wait when no task has finished for that long: the unfinished
tasks fail as timed out and are cancelled.  A Dask scheduler that is lost (its client closed,
or reconnecting for :data:`SCHEDULER_LOST_S`) fails every unfinished task at once as
``cancelled``, with the scheduler's address in the reason: never a hang.

Every task's outcome is either its result or a :class:`TaskFailure`; the results are the same,
bit for bit, wherever the tasks ran (they are deterministic functions of their arguments).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import wait

from threadpoolctl import threadpool_limits

from .blas import one_thread
from .errors import DbnslamError
from .progress import progress_bar

__all__ = [
    "CALL_TIMEOUT_S",
    "Background",
    "ExecutorError",
    "TaskFailure",
    "describe_executor",
    "iter_tasks",
    "run_tasks",
]

#: The default limit (s) on one call of a user's function in a worker process (``check``,
#: ``validate``) and on one Monte Carlo run on local processes (``monte_carlo``,
#: ``consistency``): a call that never returns ends with a clear error instead of a hang.
CALL_TIMEOUT_S = 600.0
#: How often (s) the wait on an executor's futures looks at them.
POLL_S = 0.05
#: How long (s) a Dask client may try to reconnect to its scheduler before its unfinished tasks
#: fail as lost (``cancelled``: rerun them, ``monte_carlo(run_range=...)``, and merge).
SCHEDULER_LOST_S = 30.0
#: No outcome yet (a task's result may be ``None``).
_NOTHING = object()


class ExecutorError(DbnslamError, RuntimeError):
    """An executor that cannot be used (not an executor, a scheduler that does not answer)."""


@dataclass(frozen=True)
class TaskFailure:
    """A task that gave no result: ``index`` in the task list, ``kind`` (``"raised"``,
    ``"died"``, ``"timeout"``, ``"cancelled"``), ``reason`` (one line) and ``traceback`` (where
    it raised, when it did)."""

    index: int
    kind: str
    reason: str
    traceback: str = ""


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# ------------------------------------------------------------------------- local workers


def _worker_signals() -> None:
    """A worker's signals: SIGINT ignored (the parent decides), SIGTERM kills it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _worker(conn, fn: Callable) -> None:
    """A local worker: one task at a time from ``conn``, its result (or its exception) back."""
    _worker_signals()
    threadpool_limits(1)  # one BLAS thread per worker: the workers are the parallelism
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        index, task = message
        try:
            out = ("ok", fn(task))
        except Exception as exc:  # noqa: BLE001 - any exception is the task's failure
            out = ("raised", (_one_line(exc), "".join(traceback.format_exception(exc))))
        try:
            conn.send((index, *out))
        except Exception as exc:  # noqa: BLE001 - a result that does not pickle
            conn.send((index, "raised", (f"its result cannot be sent back: {_one_line(exc)}", "")))


def _exit_reason(code: int | None) -> str:
    if code is None:
        return "the worker running it stopped"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        hint = " (what the out-of-memory killer sends)" if -code == signal.SIGKILL else ""
        return f"the worker running it was killed by {name}{hint}"
    return f"the worker running it exited with status {code}"


class _Shielded:
    """SIGINT ignored in the main thread while the work is torn down (a second Ctrl-C must not
    interrupt the killing of the workers)."""

    def __enter__(self):
        self.previous = None
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        return self

    def __exit__(self, *exc):
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
        return False


class _Slot:
    """One local worker process and the task it holds."""

    def __init__(self, context, fn):
        parent, child = context.Pipe()
        self.process = context.Process(target=_worker, args=(child, fn), daemon=True)
        self.process.start()
        child.close()
        self.conn = parent
        self.index: int | None = None
        self.deadline = float("inf")

    def give(self, index: int, task, timeout: float | None) -> None:
        self.index = index
        self.deadline = time.monotonic() + timeout if timeout else float("inf")
        self.conn.send((index, task))

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()
        self.process.join(5)
        self.conn.close()


def _local(fn, tasks, workers: int, timeout: float | None) -> Iterator[tuple[int, object]]:
    context = multiprocessing.get_context()
    todo = list(range(len(tasks)))[::-1]  # popped from the end: in order
    slots: list[_Slot] = []
    try:
        for _ in range(min(workers, len(tasks))):
            slots.append(_Slot(context, fn))
        for slot in slots:
            if todo:
                i = todo.pop()
                slot.give(i, tasks[i], timeout)
        while any(s.index is not None for s in slots):
            busy = [s for s in slots if s.index is not None]
            deadline = min(s.deadline for s in busy)
            wait_s = None if deadline == float("inf") else max(0.0, deadline - time.monotonic())
            ready = wait([s.conn for s in busy] + [s.process.sentinel for s in busy], wait_s)
            now = time.monotonic()
            for s in list(busy):
                outcome = _NOTHING
                if s.conn in ready:
                    try:
                        index, kind, value = s.conn.recv()
                        outcome = value if kind == "ok" else TaskFailure(index, kind, *value)
                    except (EOFError, OSError):  # it died before its answer got through
                        s.process.join(5)
                        outcome = TaskFailure(s.index, "died", _exit_reason(s.process.exitcode))
                elif s.process.sentinel in ready:
                    s.process.join(5)
                    outcome = TaskFailure(s.index, "died", _exit_reason(s.process.exitcode))
                elif now >= s.deadline:
                    outcome = TaskFailure(
                        s.index, "timeout", f"it ran past the timeout of {timeout:g} s"
                    )
                if outcome is _NOTHING:
                    continue
                index = s.index
                s.index, s.deadline = None, float("inf")
                if isinstance(outcome, TaskFailure) and outcome.kind in ("died", "timeout"):
                    s.kill()  # the worker is gone or stuck: a fresh one takes the next task
                    slots.remove(s)
                    if todo:
                        s = _Slot(context, fn)
                        slots.append(s)
                if todo and s in slots:
                    i = todo.pop()
                    s.give(i, tasks[i], timeout)
                yield index, outcome
        for s in slots:
            try:
                s.conn.send(None)
            except OSError:
                pass
    except BaseException:
        with _Shielded():
            for s in slots:
                s.kill()
        raise
    finally:
        for s in slots:
            s.process.join(5)
            if s.process.is_alive():
                s.kill()


class Background:
    """``fn(task)`` in one local worker process while this process goes on (``compare`` runs
    iSAM2 beside the EKF and batch this way): the toolkit's own worker (module docstring), so a
    worker that dies gives a :class:`TaskFailure` and an exception or Ctrl-C here ends it.
    ``fn`` is inherited by the worker where processes fork (nothing of it is pickled), ``task``
    and the result are sent over the pipe.  Use as a context manager; :meth:`result` waits."""

    def __init__(self, fn: Callable, task, timeout: float | None = None):
        self._slot = _Slot(multiprocessing.get_context(), fn)
        self._slot.give(0, task, timeout)
        self._timeout = timeout
        self._outcome = _NOTHING

    def __enter__(self) -> Background:
        return self

    def __exit__(self, *exc) -> bool:
        with _Shielded():
            self.close()
        return False

    def result(self):
        """The task's result, or its :class:`TaskFailure` (it raised, its worker died, or it ran
        past the timeout)."""
        if self._outcome is _NOTHING:
            s = self._slot
            left = None if s.deadline == float("inf") else max(0.0, s.deadline - time.monotonic())
            ready = wait([s.conn, s.process.sentinel], left)
            outcome = None
            if s.conn in ready:
                try:
                    index, kind, value = s.conn.recv()
                    outcome = value if kind == "ok" else TaskFailure(index, kind, *value)
                except (EOFError, OSError):
                    pass
            if outcome is None and (s.conn in ready or s.process.sentinel in ready):
                s.process.join(5)
                outcome = TaskFailure(0, "died", _exit_reason(s.process.exitcode))
            elif outcome is None:
                reason = f"it ran past the timeout of {self._timeout:g} s"
                outcome = TaskFailure(0, "timeout", reason)
            self._outcome = outcome
            self.close()
        return self._outcome

    def close(self) -> None:
        """End the worker (at once when the task is still running)."""
        s = self._slot
        if self._outcome is not _NOTHING and s.process.is_alive():
            try:
                s.conn.send(None)
                s.process.join(5)
            except OSError:
                pass
        s.kill()


# ------------------------------------------------------------------------- other executors


def describe_executor(executor) -> str:
    """What kind of executor ``executor`` is: ``"local"``, ``"serial"``, ``"dask"``,
    ``"submitit"`` or ``"futures"`` (anything with ``submit``); :class:`ExecutorError`
    otherwise."""
    if executor is None:
        return "local"
    if isinstance(executor, str):
        if executor == "serial":
            return "serial"
        raise ExecutorError(
            f"executor {executor!r}: give None (local processes), 'serial', an executor object, "
            "or use dask_client(address) for a scheduler address"
        )
    if hasattr(executor, "map_array") and hasattr(executor, "submit"):
        return "submitit"
    if hasattr(executor, "gather") and hasattr(executor, "submit"):
        return "dask"
    if hasattr(executor, "submit"):
        return "futures"
    raise ExecutorError(
        f"executor must be None, 'serial', a concurrent.futures Executor, a Dask Client, a "
        f"submitit executor or anything with submit(), not {type(executor).__name__}"
    )


def _submit(executor, kind: str, fn, tasks):
    if kind == "submitit":
        return list(executor.map_array(fn, list(tasks)))  # one job array (SLURM)
    if kind == "dask":
        return [executor.submit(fn, t, pure=False) for t in tasks]
    return [executor.submit(fn, t) for t in tasks]


def _outcome(index: int, future):
    try:
        return future.result()
    except Exception as exc:  # noqa: BLE001 - the task's failure, as it came back
        if "cancel" in type(exc).__name__.lower():
            return TaskFailure(index, "cancelled", "the executor cancelled it")
        return TaskFailure(
            index, "raised", _one_line(exc), "".join(traceback.format_exception(exc))
        )
    except BaseException as exc:  # asyncio's CancelledError: a future its executor dropped
        if "cancel" not in type(exc).__name__.lower():
            raise
        return TaskFailure(index, "cancelled", "the executor cancelled it")


def _scheduler_lost(executor, kind: str, since: list, cancelled: bool = False) -> str | None:
    """Why a Dask client's scheduler is gone (its connection closed, it has been reconnecting
    for :data:`SCHEDULER_LOST_S`, or it cancelled a task while not connected), else ``None``;
    ``since`` holds when it was first seen not running."""
    if kind != "dask":
        return None
    status = str(getattr(executor, "status", "running"))
    if status == "running":
        since.clear()
        return None
    if not since:
        since.append(time.monotonic())
    waited = time.monotonic() - since[0]
    if cancelled or status in ("closed", "closing", "failed") or waited > SCHEDULER_LOST_S:
        address = getattr(getattr(executor, "scheduler", None), "address", "") or "?"
        return (
            f"the Dask scheduler at {address} was lost (its client is {status} after "
            f"{waited:.0f} s)"
        )
    return None


def _cancel(futures) -> None:
    for f in futures:
        try:
            f.cancel()
        except Exception:  # noqa: BLE001, S110 - cancelling is best effort
            pass


def _futures(executor, kind, fn, tasks, timeout) -> Iterator[tuple[int, object]]:
    futures = _submit(executor, kind, fn, tasks)
    pending = dict(enumerate(futures))
    try:
        if not all(hasattr(f, "done") for f in futures):  # no way to ask: in order
            for i, f in pending.items():
                yield i, _outcome(i, f)
            return
        last, since = time.monotonic(), []
        while pending:
            lost = _scheduler_lost(executor, kind, since)
            if lost is not None:  # every unfinished task fails at once, with the reason
                for i in sorted(pending):
                    yield i, TaskFailure(i, "cancelled", lost)
                _cancel(pending.values())
                return
            finished = [i for i, f in pending.items() if f.done()]
            for i in finished:
                outcome = _outcome(i, pending.pop(i))
                if isinstance(outcome, TaskFailure) and outcome.kind == "cancelled":
                    why = _scheduler_lost(executor, kind, since, cancelled=True)
                    if why is not None:
                        outcome = TaskFailure(i, "cancelled", why)
                yield i, outcome
            if finished:
                last = time.monotonic()
                continue
            if timeout and time.monotonic() - last > timeout:
                for i in sorted(pending):
                    yield i, TaskFailure(
                        i, "timeout", f"no task finished for {timeout:g} s (the executor or its "
                        "scheduler may be gone)",
                    )  # fmt: skip
                _cancel(pending.values())
                return
            time.sleep(POLL_S)
    except BaseException:
        with _Shielded():
            _cancel(pending.values())
        raise


# ------------------------------------------------------------------------- the entry points


def iter_tasks(
    fn: Callable,
    tasks: Sequence,
    executor=None,
    progress: bool | None = None,
    description: str = "runs",
    timeout: float | None = None,
    workers: int | None = None,
) -> Iterator[tuple[int, object]]:
    """``(index, fn(tasks[index]) or TaskFailure)`` as the tasks finish, on ``executor``
    (module docstring; :func:`describe_executor`).  ``fn`` and the tasks must be picklable
    except in serial.  ``timeout``: seconds per task (local processes) or without any task
    finishing (other executors); ``None`` waits as long as it takes.  ``progress``: one bar over
    the tasks, counting each as it finishes, wherever it runs (default: as the output can show
    it, :mod:`dbnslam.progress`)."""
    kind = describe_executor(executor)
    if timeout is not None and (not isinstance(timeout, int | float) or timeout <= 0):
        raise ExecutorError(f"timeout must be a positive number of seconds, got {timeout!r}")
    with progress_bar(len(tasks), description, progress, unit="run") as bar:
        if kind == "serial":
            source = _in_this_process(fn, tasks)
        elif kind == "local":
            n = workers or max(1, min(len(tasks), os.cpu_count() or 1))
            source = _local(fn, tasks, n, timeout)
        else:
            source = _futures(executor, kind, fn, tasks, timeout)
        for item in source:
            bar.update()
            yield item


def _in_this_process(fn, tasks) -> Iterator[tuple[int, object]]:
    """The tasks one after another here, on one BLAS thread while each runs (as in a worker:
    the runs' matrices are small, and OpenBLAS's threads only contend for the cores; the
    8-estimator esde table ran 25 % slower with them at load 1), the caller's setting restored
    between tasks and after."""
    for i, task in enumerate(tasks):
        with one_thread():
            out = _serial(fn, i, task)
        yield i, out


def _serial(fn, index, task):
    try:
        return fn(task)
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - the task's failure, as in a worker
        return TaskFailure(
            index, "raised", _one_line(exc), "".join(traceback.format_exception(exc))
        )


def run_tasks(
    fn: Callable,
    tasks: Sequence,
    executor=None,
    progress: bool | None = None,
    description: str = "runs",
    timeout: float | None = None,
    workers: int | None = None,
) -> list:
    """``[fn(t) or TaskFailure for t in tasks]``, in order (:func:`iter_tasks`)."""
    out: list = [None] * len(tasks)
    for i, value in iter_tasks(fn, tasks, executor, progress, description, timeout, workers):
        out[i] = value
    return out
