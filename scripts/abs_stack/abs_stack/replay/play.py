"""Replay: a bag's messages published at their recorded sim times, paced on the wall clock."""

from __future__ import annotations

import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosbags.highlevel import AnyReader

from abs_graph.qos import graph_qos
from abs_graph.signal_stop import StopFlag
from abs_graph.spin import wait_for_acknowledgements
from abs_stack.parameter_file import UsageError
from abs_stack.recorder import message_class
from abs_stack.replay.bag import select_connections

EXIT_OK, EXIT_FAILED = 0, 1
#: Longest sleep of the pacing loop, s: a signal is noticed within it.
PACING_SLICE_S = 0.05
#: Wall time to let reliable subscribers take the last messages before the replay exits, s.
FLUSH_TIMEOUT_S = 5.0
#: History depth of the replay's publishers (graph QoS otherwise).  Paced on the wall clock, the
#: replay runs ahead of its readers; with the graph's depth of 10 a reader whose process stalls
#: for 10 messages (a loaded machine, 10 ms at 1 kHz) would lose the samples a reliable writer
#: must re-send.  Depth only sizes the writer's buffer: every graph reader still matches.
REPLAY_HISTORY_DEPTH = 1000


def wait_for_subscribers(publishers: dict, count: int, timeout_s: float,
                         stop: StopFlag) -> bool:
    """Wait until every publisher has >= count matched subscriptions.  False if ``stop`` was set
    first; RuntimeError naming the topics short of subscribers after timeout_s.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        short = {topic: matched for topic, publisher in publishers.items()
                 if (matched := publisher.get_subscription_count()) < count}
        if not short:
            return True
        if time.monotonic() > deadline:
            raise RuntimeError(f"no {count} matched subscriber(s) within {timeout_s:g} s on: " +
                               ", ".join(f"{topic} ({n} matched)" for topic, n in short.items()))
        if stop.wait(0.01):
            return False


def sleep_until(wall_due_s: float, stop: StopFlag) -> bool:
    """Sleep until time.monotonic() reaches wall_due_s; False if ``stop`` was set first."""
    while not stop.is_set():
        remaining = wall_due_s - time.monotonic()
        if remaining <= 0.0:
            return True
        stop.wait(min(remaining, PACING_SLICE_S))
    return False


def play(reader: AnyReader, args, ros_argv: list[str], stop: StopFlag) -> int:
    """Publish the chosen topics of the bag at their sim times / rate (see the module doc)."""
    connections = select_connections(reader, args.topics)
    topics = sorted({connection.topic for connection in connections})
    start_ns = reader.start_time + round(args.start_offset * 1e9)
    if not connections or next(reader.messages(connections, start=start_ns), None) is None:
        raise UsageError(f"nothing to replay: no message of {', '.join(topics)} at or after "
                         f"{args.start_offset:g} s into the bag")
    rclpy.init(args=ros_argv, signal_handler_options=SignalHandlerOptions.NO)
    node = Node("replay")
    try:
        qos = graph_qos()
        qos.depth = REPLAY_HISTORY_DEPTH
        publishers = dict.fromkeys(topics)
        for connection in connections:
            if publishers[connection.topic] is None:
                publishers[connection.topic] = node.create_publisher(
                    message_class(connection.msgtype), connection.topic, qos)
        try:
            if not wait_for_subscribers(publishers, args.wait_for_subscribers,
                                        args.start_timeout, stop):
                return EXIT_OK
        except RuntimeError as error:
            print(f"replay: {error}", file=sys.stderr)
            return EXIT_FAILED
        published, passes = 0, 0
        wall_start_s = pass_start_s = time.monotonic()
        # Sim time of one pass in wall seconds: the next pass starts where this one ended.
        pass_wall_s = (reader.end_time - start_ns) * 1e-9 / args.rate
        while not stop.is_set():
            for connection, log_time_ns, data in reader.messages(connections, start=start_ns):
                if not sleep_until(pass_start_s + (log_time_ns - start_ns) * 1e-9 / args.rate,
                                   stop):
                    break
                publishers[connection.topic].publish(data)
                published += 1
            else:
                passes += 1
                pass_start_s += pass_wall_s
                if not args.loop:
                    break
        wall_s = time.monotonic() - wall_start_s
        wait_for_acknowledgements(node, FLUSH_TIMEOUT_S)
        print(f"replay: published {published} messages of {', '.join(topics)} in {wall_s:.3f} "
              f"s wall ({published / wall_s if wall_s > 0 else 0.0:.0f} messages/s), {passes} "
              f"complete pass(es) at rate {args.rate:g}", flush=True)
        return EXIT_OK
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
