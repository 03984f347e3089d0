"""Running a node process: spin with the EventsExecutor until the node is done or a signal.

Every node of the graph ends the same way -- its ``done`` future completes with an exit code
(0 after run_status), SIGINT/SIGTERM stop it cleanly with 0, a bad parameter or input file at
start-up exits 2 -- so every ``main`` is ``run_node(NodeClass, ...)``.

Why not ``rclpy.spin``: the EventsExecutor dispatches callbacks from C++ and costs about half as
much per message as the default executor, which matters when one lockstep step crosses four
processes; but its ``spin_until_future_complete`` without a timeout never returns and ignores
signals (rclpy 7.1.6 wheels, measured).  And rclpy's own signal handler shuts the context down
asynchronously, which makes a spin or ``try_shutdown`` caught in between fail ("context is not
valid", "rcl_shutdown already called").  So rclpy gets no signal handler, a Python handler sets
a flag (:class:`abs_graph.signal_stop.SignalStop`), and the executor spins in bounded slices
that check it.

A node stopped by a signal may still have messages that its DDS readers took (and so
acknowledged) but that no callback has seen yet.  A node that must not lose them (the recorder:
the bag) sets ``signal_drain_s`` and a ``received()`` counter; ``run_node`` then keeps spinning
until a short slice passes without a new message, at most that long, before the teardown.

When the node ends by itself (not by a signal), ``run_node`` waits (bounded) until every
reliable subscriber has acknowledged every message the node published: a node that exits on
``run_status`` right after its last publish would otherwise take that message with it from a
subscriber that lags (the recorder would lose a run's last ``slip_reference`` and
``brake_command``).

Before tearing down, every thread of the process leaves SCHED_FIFO (run_stack starts the
lockstep nodes under it, and their DDS threads inherit it): the run no longer needs it, and
three nodes tear down at once at the end of a run.  A DDS thread that busy-waits in the
teardown for another thread of its process would, at real-time priority, keep that thread off
the two cores for as long as the kernel's real-time throttling allows (a ``destroy_node`` that
did not return for 10 s, seen once in CI).

Tearing down is bounded too: rclpy's ``destroy_node`` can fail to return (inside
``destroy_when_not_in_use``, holding the GIL).  Two watchdogs that need no GIL then act:
``faulthandler`` writes the traceback of the stuck teardown to stderr after
``TEARDOWN_TIMEOUT_S``, and :class:`abs_graph.exit_timer.ExitTimer` ends the process
``DUMP_TO_EXIT_S`` later with the exit code the run had before its teardown.  By then the run is
over and its messages acknowledged, so a hung teardown does not turn a good run into a failed
one; the dump in the node's log says that it happened.
"""

from __future__ import annotations

import faulthandler
import os
import sys
import time
from typing import Callable

import rclpy
from rclpy.duration import Duration
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from abs_graph.exit_timer import ExitTimer
from abs_graph.signal_stop import SignalStop, StopFlag

#: Longest a signal waits to be noticed, s.
SPIN_SLICE_S = 0.1
#: Longest a node waits at exit for its subscribers to acknowledge what it published, s (all
#: publishers together; a subscriber that died is only unmatched after its lease expires).
ACK_TIMEOUT_S = 2.0
#: The same for a node that ends because a peer went silent (it sets ``exit_ack_timeout_s``):
#: the silent side's readers will never acknowledge, and the live ones (a recorder on the same
#: host) need milliseconds, s.
LOST_PEER_ACK_TIMEOUT_S = 0.5
#: A signal's drain (``signal_drain_s``) ends after a slice this long without a new message, s.
DRAIN_QUIET_S = 0.05
#: Longest destroy_node + rclpy shutdown may take before its traceback is dumped, s.
TEARDOWN_TIMEOUT_S = 10.0
#: From that dump to the end of the process, s.
DUMP_TO_EXIT_S = 0.5

#: Exit codes: a good run (or a stop by signal), an uncaught exception, bad parameters or files.
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def spin_until_done(node, done: Future, stop: StopFlag | None = None) -> None:
    """Spin ``node`` with an EventsExecutor until ``done`` completes, ``stop`` is set or the
    node's context is shut down.
    """
    executor = EventsExecutor(context=node.context)
    executor.add_node(node)
    try:
        while not (done.done() or (stop is not None and stop.is_set())) and node.context.ok():
            executor.spin_until_future_complete(done, timeout_sec=SPIN_SLICE_S)
    finally:
        executor.remove_node(node)
        executor.shutdown()


def drain_after_signal(node, budget_s: float, quiet_s: float = DRAIN_QUIET_S) -> None:
    """Spin ``node`` until a slice of ``quiet_s`` passes without ``node.received()`` growing, at
    most ``budget_s`` wall seconds in all (the signal's stop flag is already set: this ignores it).
    """
    executor = EventsExecutor(context=node.context)
    executor.add_node(node)
    never = Future()
    deadline = time.monotonic() + budget_s
    try:
        while node.context.ok() and time.monotonic() < deadline:
            before = node.received()
            executor.spin_until_future_complete(never, timeout_sec=quiet_s)
            if node.received() == before:
                break
    finally:
        executor.remove_node(node)
        executor.shutdown()


def wait_for_acknowledgements(node, timeout_s: float = ACK_TIMEOUT_S) -> bool:
    """Wait until the matched reliable subscribers of every publisher of ``node`` acknowledged
    all its messages, at most ``timeout_s`` wall seconds in all; True if they all did.
    """
    deadline = time.monotonic() + timeout_s
    acknowledged = True
    for publisher in node.publishers:
        remaining_s = max(0.0, deadline - time.monotonic())
        acknowledged &= publisher.wait_for_all_acked(Duration(seconds=remaining_s))
    return acknowledged


def leave_real_time() -> int:
    """Put every thread of this process that runs under SCHED_FIFO or SCHED_RR back to
    SCHED_OTHER (lowering a policy needs no privilege); the number of threads moved.
    """
    moved = 0
    for task in os.listdir("/proc/self/task"):
        thread_id = int(task)
        try:
            if os.sched_getscheduler(thread_id) in (os.SCHED_FIFO, os.SCHED_RR):
                os.sched_setscheduler(thread_id, os.SCHED_OTHER, os.sched_param(0))
                moved += 1
        except ProcessLookupError:
            continue  # the thread ended in between
    return moved


def run_node(create_node: Callable[[], object], args=None, name: str = "node",
             bad_input: tuple[type[BaseException], ...] = (ValueError,)) -> int:
    """Create the node, spin it until ``node.done`` completes or SIGINT/SIGTERM; exit code.

    Args:
        create_node: builds the node (after rclpy.init); the node has a ``done`` Future whose
            result is the process exit code, and may set ``exit_ack_timeout_s`` (default
            ACK_TIMEOUT_S) for how long its readers get to acknowledge at the end.
        args: argv for rclpy.init (``--ros-args ...``).
        name: prefix of the one-line error printed for bad input.
        bad_input: exceptions of create_node that mean bad parameters or files: printed in one
            line, exit code 2 (no traceback).
    """
    with SignalStop() as stop:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        node = None
        exit_code = EXIT_FAILED  # what an exception that escapes below leaves
        try:
            node = create_node()
            spin_until_done(node, node.done, stop.event)
            if not node.done.done():
                # Stopped by a signal: the run is torn down, nobody waits for it; only what the
                # readers already hold is taken (a node that asks for it).
                if getattr(node, "signal_drain_s", 0.0) > 0.0:
                    drain_after_signal(node, node.signal_drain_s)
                exit_code = EXIT_OK
            else:
                # An orderly end: a reader that lags may still lack the last messages.
                wait_for_acknowledgements(node,
                                          getattr(node, "exit_ack_timeout_s", ACK_TIMEOUT_S))
                exit_code = int(node.done.result())
        except bad_input as error:
            print(f"{name}: {error}", file=sys.stderr)
            exit_code = EXIT_BAD_INPUT
        finally:
            leave_real_time()
            tear_down(node, exit_code)
        return exit_code


def tear_down(node, exit_code: int) -> None:
    """Destroy ``node`` (None: none was created) and shut rclpy down, bounded: if that takes
    longer than ``TEARDOWN_TIMEOUT_S``, its traceback goes to stderr and the process ends
    ``DUMP_TO_EXIT_S`` later with ``exit_code`` (with code 1 at once where the system has no
    POSIX timer).
    """
    # _exit flushes nothing: what the node printed must be out before the teardown.
    sys.stdout.flush()
    sys.stderr.flush()
    exit_timer = ExitTimer(TEARDOWN_TIMEOUT_S + DUMP_TO_EXIT_S, exit_code)
    try:
        exit_timer.arm()
        faulthandler.dump_traceback_later(TEARDOWN_TIMEOUT_S, exit=False)
    except OSError as error:
        # No POSIX timer on this system: the dump's own exit (code 1) bounds the teardown.
        print(f"teardown watchdog: {error}; a hung teardown exits with code 1", file=sys.stderr)
        faulthandler.dump_traceback_later(TEARDOWN_TIMEOUT_S, exit=True)
    try:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    finally:
        faulthandler.cancel_dump_traceback_later()
        exit_timer.cancel()
