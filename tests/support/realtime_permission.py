"""SCHED_FIFO for children: whether this machine permits it, and a preexec_fn that forbids it.

Shared by tests/test_realtime.py, tests/test_ring.py and tests/test_run_stack.py."""

from __future__ import annotations

import ctypes
import resource
import subprocess

from abs_stack.realtime import DEFAULT_PRIORITY, request_fifo

PR_CAPBSET_DROP, CAP_SYS_NICE = 24, 23


def without_realtime_permission() -> None:
    """preexec_fn: no CAP_SYS_NICE after exec (dropped from the bounding set, where this runs
    as root; without CAP_SETPCAP the call fails and nothing needs dropping) and RLIMIT_RTPRIO 0:
    SCHED_FIFO is refused to the child and to everything it starts."""
    ctypes.CDLL(None, use_errno=True).prctl(PR_CAPBSET_DROP, CAP_SYS_NICE, 0, 0, 0)
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))


def fifo_permitted() -> bool:
    """Whether this machine lets a child of this process have SCHED_FIFO (root, CAP_SYS_NICE
    or RLIMIT_RTPRIO): asked of a short-lived child, as run_stack asks of its nodes."""
    with subprocess.Popen(["sleep", "10"]) as child:
        try:
            return request_fifo(DEFAULT_PRIORITY, child.pid) == ""
        finally:
            child.kill()
