"""SIGINT/SIGTERM as a flag, for every process of the project that must clean up after a signal:
the nodes (abs_graph.spin.run_node), run_stack.sh and replay.sh.  No rclpy import, so the
supervisors that start no node of their own pay nothing for it."""

from __future__ import annotations

import signal
import threading


class SignalStop:
    """While active (a context manager), SIGINT and SIGTERM set ``event`` and record the signal
    in ``signum`` instead of raising, so the caller's clean-up always runs.

    Only the first signal does anything: a later one, a second Ctrl-C included, is ignored.  This
    is also what keeps the handler from deadlocking.  ``Event.set`` holds a non-reentrant lock,
    and signals come in bursts: a process started under a parent-death signal (setpriv
    --pdeathsig) gets one each time a thread of its dying parent exits, because the kernel
    reparents it to the parent's next live thread and signals it again.  A handler that ran while
    an earlier one held the lock blocked forever; a resim node was left behind that way (CI,
    2026-12-14).  The first handler marks ``signum`` before it touches the lock, so a nested one
    returns at once.
    """

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signum: int | None = None

    def _handler(self, signum: int, _frame) -> None:
        if self.signum is not None:
            return
        self.signum = signum
        self.event.set()

    def __enter__(self) -> "SignalStop":
        self._previous = {sig: signal.signal(sig, self._handler)
                          for sig in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc_info) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
