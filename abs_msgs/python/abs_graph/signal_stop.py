"""SIGINT/SIGTERM as a flag, for every process of the project that must clean up after a signal:
the nodes (abs_graph.spin.run_node), run_stack.sh and replay.sh.  No rclpy import, so the
supervisors that start no node of their own pay nothing for it.
"""

from __future__ import annotations

import os
import select
import signal


class StopFlag:
    """A latched flag that a signal handler may set: ``set``, ``is_set`` and ``wait`` as in
    threading.Event, without its lock.

    A Python signal handler runs in the main thread, between two bytecodes of whatever that thread
    is doing.  If it is inside ``Event.wait`` -- whose Condition holds a non-reentrant lock around
    its timed wait, the main thread's supervision loops spend their time there -- the handler's
    ``Event.set`` blocks on that lock forever, and the process ignores the signal.  Here ``set``
    writes one byte to a pipe and ``wait``
    selects on its read end: neither takes a lock, and a wait in any thread wakes up at once.
    """

    def __init__(self) -> None:
        self._read_fd, self._write_fd = os.pipe()
        self._set = False

    def set(self) -> None:
        if self._set:
            return  # the pipe already holds its byte (and never holds more: it cannot fill up)
        self._set = True
        os.write(self._write_fd, b"\0")

    def is_set(self) -> bool:
        return self._set

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the flag is set or ``timeout`` wall seconds passed; the flag."""
        if not self._set:
            select.select([self._read_fd], [], [], timeout)
        return self._set

    def close(self) -> None:
        os.close(self._read_fd)
        os.close(self._write_fd)


class SignalStop:
    """While active (a context manager), SIGINT and SIGTERM set ``event`` (a :class:`StopFlag`) and
    record the signal in ``signum`` instead of raising, so the caller's clean-up always runs.

    Only the first signal does anything: a later one, a second Ctrl-C included, is ignored and
    ``signum`` stays the first.  Signals come in bursts: a process started under a parent-death
    signal (setpriv --pdeathsig) gets one each time a thread of its dying parent exits, because
    the kernel reparents it to the parent's next live thread and signals it again.  (With a
    threading.Event, a handler nested in the first one's ``set`` would block on its lock; the
    StopFlag takes no lock at all.)
    """

    def __init__(self) -> None:
        self.event = StopFlag()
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
        self.event.close()
