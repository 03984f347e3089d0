"""Spinning a node until it says it is done, with the EventsExecutor.

The EventsExecutor dispatches callbacks from C++ and costs about half as much per message as the
default executor, which matters when one lockstep step crosses four processes.  Its
``spin_until_future_complete`` without a timeout never returns and ignores SIGINT/SIGTERM in the
rclpy 7.1.6 wheels (measured), so this spins in bounded slices and checks the context between
them: Ctrl-C and SIGTERM end the loop within one slice.
"""

from __future__ import annotations

from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.task import Future

#: Longest a signal waits to be noticed, s.
SPIN_SLICE_S = 0.1


def spin_until_done(node, done: Future) -> None:
    """Spin ``node`` until ``done`` completes.

    Raises:
        ExternalShutdownException: the context was shut down (SIGINT/SIGTERM via rclpy's signal
            handlers, or rclpy.shutdown()) before ``done`` completed.
    """
    executor = EventsExecutor(context=node.context)
    executor.add_node(node)
    try:
        while not done.done():
            if not node.context.ok():
                raise ExternalShutdownException()
            try:
                executor.spin_until_future_complete(done, timeout_sec=SPIN_SLICE_S)
            except _rclpy.RCLError:
                # rclpy's signal handler invalidates the context asynchronously; a spin caught
                # in between fails with "context is not valid": that is the shutdown too.
                if node.context.ok():
                    raise
                raise ExternalShutdownException() from None
    finally:
        executor.shutdown()
