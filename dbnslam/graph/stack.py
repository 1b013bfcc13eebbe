"""GTSAM's elimination on a stack deep enough for long chains.

GTSAM walks its Bayes trees recursively (eliminating, and recovering marginals clique by
clique up to the root), so the C stack it needs grows with the depth of the elimination tree:
for a chain of poses, with about its length.  In the main thread (8 MiB stack) a chain of
1e5 poses without sightings overflowed it inside ``gtsam.Marginals`` - a segmentation fault
that kills the interpreter, a notebook kernel or a Monte Carlo worker with no message; 8e4
still passed (measured, 2-core machine).  :func:`deep_stack` runs the smoothers' GTSAM work
in a thread whose stack is :data:`STACK_BYTES` (reserved, not used: the pages a run touches are
what it costs), 64 times the main thread's, and :func:`check_size` refuses, before GTSAM is
called, a problem beyond what that stack holds with a margin (:data:`MAX_VARIABLES`).
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable

from ..errors import GraphError

__all__ = ["MAX_VARIABLES", "STACK_BYTES", "check_size", "deep_stack"]

#: The stack of the thread the smoothers run in.
STACK_BYTES = 512 * 1024 * 1024

#: The most variables (poses and landmarks) a smoother takes: 8e4 fit the 8 MiB main thread,
#: so :data:`STACK_BYTES` holds about 5e6 in a chain; this keeps a margin of 2.5.
MAX_VARIABLES = 2_000_000

_inside = threading.local()


def check_size(num_variables: int, where: str) -> None:
    """Refuse a problem whose elimination tree could be deeper than the stack holds."""
    if num_variables > MAX_VARIABLES:
        raise GraphError(
            f"{where}: {num_variables:,} variables are more than the smoothers take "
            f"({MAX_VARIABLES:,}): GTSAM's recursive elimination of a chain that long could "
            "overflow the stack; smooth a part of the run (data.prefix(k))"
        )


def deep_stack(fn: Callable) -> Callable:
    """``fn`` run in a thread with a :data:`STACK_BYTES` stack (in the calling thread when it is
    already such a thread); its result returned, its exception raised here."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if getattr(_inside, "deep", False):
            return fn(*args, **kwargs)
        outcome: dict = {}

        def target() -> None:
            _inside.deep = True
            try:
                outcome["value"] = fn(*args, **kwargs)
            except BaseException as exc:  # noqa: BLE001 - handed to the caller as it is
                outcome["error"] = exc

        previous = threading.stack_size(STACK_BYTES)
        try:
            # a daemon: an interrupted caller does not wait for GTSAM to finish at exit
            worker = threading.Thread(target=target, name="dbnslam-gtsam", daemon=True)
            worker.start()
        finally:
            threading.stack_size(previous)
        while worker.is_alive():
            worker.join(0.2)  # short waits: a Ctrl-C in the caller is seen promptly
        if "error" in outcome:
            raise outcome["error"]
        return outcome["value"]

    return wrapper
