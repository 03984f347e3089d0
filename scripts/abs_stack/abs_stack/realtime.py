"""Real-time scheduling of the lockstep nodes: SCHED_FIFO at a low priority, where permitted.

Why: one lockstep step wakes a sleeping process at each of its four hops (plant -> estimator ->
mapping -> controller -> plant), and inside each process the DDS receive thread wakes the
executor thread.  Under the normal policy (SCHED_OTHER) a woken thread can wait behind whatever
else runs on the two cores: the recorder, which writes every message of the step, and the
DDS threads of the other nodes.  Under SCHED_FIFO it runs at once, ahead of every normal thread
(bench_graph_speed.py measures both policies side by side; docs/performance.md).

What: the node processes are started with SCHED_FIFO at ``priority`` (default 10), inherited by
every thread they create (the DDS threads too).  10 is below the kernel's threaded interrupt
handlers (50), and the kernel's real-time throttling (``/proc/sys/kernel/sched_rt_runtime_us``,
95 % of each second by default) leaves normal threads CPU even if a node were to spin.

The recorder runs one priority below the nodes (:func:`recorder_priority`): it never delays a
node, but no normal thread delays it.  At the normal policy it can lose messages whenever other
work takes the CPU the nodes leave: a reader the writers' transport cannot deliver to in time is
repaired only after the writers have dropped the samples (docs/performance.md).

Setting SCHED_FIFO needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO of at least the priority.
Without, the nodes run at the normal policy; the run reads back what each process got
(:func:`policy_of`) and says so in summary.json (``realtime_priority``).
"""

from __future__ import annotations

import argparse
import functools
import os
from typing import Callable

#: Default SCHED_FIFO priority of run_stack.sh's lockstep nodes and of the ring (1-99).
DEFAULT_PRIORITY = 10
#: SCHED_FIFO's priority range on Linux.
MIN_PRIORITY, MAX_PRIORITY = 1, 99


def parse_priority(text: str) -> int | None:
    """``--realtime-priority`` value: an integer in [1, 99], or ``off`` (None: the normal
    policy).  Raises ValueError otherwise.
    """
    if text.strip().lower() == "off":
        return None
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"'{text}' is neither a whole number nor 'off'") from None
    if not MIN_PRIORITY <= value <= MAX_PRIORITY:
        raise ValueError(f"priority {value} is outside [{MIN_PRIORITY}, {MAX_PRIORITY}]")
    return value


def priority_argument(text: str) -> int | None:
    """argparse ``type`` of ``--realtime-priority`` (parse_priority, argparse's error)."""
    try:
        return parse_priority(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def recorder_priority(node_priority: int | None) -> int | None:
    """SCHED_FIFO priority of the recorder for nodes at ``node_priority``: one below, so that a
    node is never kept waiting by it (None, the normal policy, with nodes at None or 1).
    """
    if node_priority is None or node_priority <= MIN_PRIORITY:
        return None
    return node_priority - 1


def request_fifo(priority: int | None, pid: int = 0) -> str:
    """Put process ``pid`` (0: this one) under SCHED_FIFO at ``priority`` (None: leave it).

    Returns "" on success (or when nothing was asked), else why not ("Operation not
    permitted").  Threads the process creates afterwards inherit the policy.
    """
    if priority is None:
        return ""
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as error:
        return error.strerror or str(error)
    return ""


def fifo_in_child(priority: int | None) -> Callable[[], str] | None:
    """A ``subprocess.Popen`` ``preexec_fn`` that requests SCHED_FIFO in the child before it
    runs the node (None when nothing is asked).  A refusal is not an error there: the child
    runs at the normal policy, and the parent reads what it got with :func:`policy_of`.
    """
    return None if priority is None else functools.partial(request_fifo, priority)


def policy_of(pid: int = 0) -> str:
    """'SCHED_FIFO 10', 'SCHED_OTHER', ... of process ``pid`` (0: this one); '' when it is
    gone.
    """
    try:
        policy = os.sched_getscheduler(pid)
        priority = os.sched_getparam(pid).sched_priority
    except (ProcessLookupError, PermissionError):
        return ""
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR",
             os.SCHED_BATCH: "SCHED_BATCH", os.SCHED_IDLE: "SCHED_IDLE"}
    name = names.get(policy, f"policy {policy}")
    return f"{name} {priority}" if policy in (os.SCHED_FIFO, os.SCHED_RR) else name


def missed(priority: int, policies: dict[str, str]) -> list[str]:
    """The names in ``policies`` ({name: policy_of(...)}) not at SCHED_FIFO ``priority``, sorted."""
    return sorted(name for name, policy in policies.items()
                  if policy != f"SCHED_FIFO {priority}")


def describe(priority: int | None, policies: dict[str, str]) -> str:
    """One phrase for logs: 'nodes at SCHED_FIFO 10', or which did not get it and why."""
    if priority is None:
        return "nodes at the normal scheduling policy (--realtime-priority off)"
    names = missed(priority, policies)
    if not names:
        return f"nodes at SCHED_FIFO {priority}"
    return (f"{', '.join(names)} not at SCHED_FIFO {priority} (needs root, CAP_SYS_NICE or "
            f"RLIMIT_RTPRIO >= {priority}): normal scheduling policy")
