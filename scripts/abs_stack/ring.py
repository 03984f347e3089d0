"""Bare ring of rclpy processes passing one small message around: the transport's limit.

One lockstep step's critical path is four hops (plant -> estimator -> mapping -> controller ->
plant); this ring has the same four hops with no work in them, same QoS and executor, so
steps/s of the graph divided by laps/s of the ring says how much of a step is the transport.

    python -m abs_stack.ring --hops 4 --laps 3000      (prints laps/s)
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.task import Future

import abs_graph
from abs_graph.spin import spin_until_done
from abs_msgs.msg import BrakeCommand


def relay(index: int, hops: int) -> int:
    """Hop ``index``: answer every message of ring_<index> on ring_<index+1>."""
    rclpy.init()
    node = rclpy.create_node(f"ring_{index}")
    qos = abs_graph.graph_qos()
    publisher = node.create_publisher(BrakeCommand, f"ring_{(index + 1) % hops}", qos)
    node.create_subscription(BrakeCommand, f"ring_{index}", publisher.publish, qos)
    try:
        spin_until_done(node, Future())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return 0


def lead(hops: int, laps: int) -> float:
    """Hop 0: wait until the ring is matched, send one message around ``laps`` times."""
    rclpy.init()
    node = rclpy.create_node("ring_0")
    qos = abs_graph.graph_qos()
    publisher = node.create_publisher(BrakeCommand, "ring_1", qos)
    done = Future()
    state = {"laps": 0, "start": 0.0}
    message = BrakeCommand()

    def on_lap(msg):
        state["laps"] += 1
        if state["laps"] >= laps:
            done.set_result(time.perf_counter() - state["start"])
        else:
            publisher.publish(msg)

    subscription = node.create_subscription(BrakeCommand, f"ring_0", on_lap, qos)

    def start():
        if publisher.get_subscription_count() >= 1 and subscription.get_publisher_count() >= 1:
            node.destroy_timer(timer)
            # Every hop matched both ways before the first lap: give the inner hops a moment.
            state["start"] = time.perf_counter()
            publisher.publish(message)

    timer = node.create_timer(0.2, start)
    spin_until_done(node, done)
    return laps / done.result()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hops", type=int, default=4)
    parser.add_argument("--laps", type=int, default=3000)
    parser.add_argument("--relay", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.relay is not None:
        return relay(args.relay, args.hops)
    relays = [subprocess.Popen([sys.executable, "-m", "abs_stack.ring", "--hops", str(args.hops),
                                "--relay", str(i)]) for i in range(1, args.hops)]
    try:
        laps_per_s = lead(args.hops, args.laps)
    finally:
        for process in relays:
            process.terminate()
        for process in relays:
            process.wait(10)
    print(f"ring of {args.hops} processes: {laps_per_s:.0f} laps/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
