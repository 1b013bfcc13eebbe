"""Ctrl-C, SIGTERM and SIGHUP (the terminal closed) for the command line: raised as exceptions
wherever the program is, so that every writer cleans up, and remembered, so that a signal whose
exception a library swallowed on its way still ends the command (:mod:`dbnslam.cli` turns them
into exit codes 130, 143 and 129)."""

from __future__ import annotations

import signal

__all__ = ["ACTIVE", "EXIT_CODES", "HungUp", "Signals", "Terminated", "check_signals"]


class Terminated(BaseException):
    """SIGTERM, raised where the program is so that every writer cleans up."""


class HungUp(Terminated):
    """SIGHUP (the terminal was closed), handled like SIGTERM."""


#: The exit code of each signal: 128 + its number, as a shell reports it.
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143, signal.SIGHUP: 129}

_RAISED = {signal.SIGTERM: Terminated, signal.SIGHUP: HungUp}


class Signals:
    """SIGINT and SIGTERM raised as exceptions while the command runs, and remembered: a C
    extension interrupted during its import (gtsam, numpy) reports ``ImportError:
    initialization failed`` instead of the KeyboardInterrupt."""

    def __init__(self):
        self.received: int | None = None
        self.previous = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            try:
                self.previous[sig] = signal.signal(sig, self._raise)
            except ValueError:  # not the main thread: leave signals alone
                pass
        return self

    def _raise(self, signum, frame):
        self.received = signum
        raise _RAISED.get(signum, KeyboardInterrupt)

    def check(self) -> None:
        """Raise again a signal that arrived but whose exception was swallowed on its way (a
        library catching the ``ImportError`` of an interrupted C-extension import as a missing
        optional dependency, or an exception raised inside a callback or finalizer)."""
        if self.received is not None:
            raise _RAISED.get(self.received, KeyboardInterrupt)

    def __exit__(self, *exc):
        if self.received is not None:  # ignore a repeated signal while the process exits
            for sig in self.previous:
                signal.signal(sig, signal.SIG_IGN)
        else:
            for sig, handler in self.previous.items():
                signal.signal(sig, handler)
        return False


ACTIVE: list[Signals] = []  # the handler of the running command, for checks after imports


def check_signals() -> None:
    """Called by the commands once their heavy imports are done, before they compute or write."""
    if ACTIVE:
        ACTIVE[-1].check()
