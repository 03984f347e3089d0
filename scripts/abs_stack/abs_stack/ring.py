"""Bare ring of rclpy processes passing one small message around: the transport's limit.

One lockstep step's critical path is four hops (plant -> estimator -> mapping -> controller ->
plant); this ring has the same four hops with no work in them, same QoS and executor, so
steps/s of the graph divided by laps/s of the ring says how much of a step is the transport.

    python -m abs_stack.ring --hops 4 --laps 3000 [--raw] [--cpu-wakeup-latency-us {US|off}]
                             [--realtime-priority {1-99|off}]               (prints laps/s)

By default each hop takes and publishes a typed BrakeCommand (rclpy builds the Python message and
reads it back); ``--raw`` passes the serialised bytes on untouched, the way the graph's nodes do
their I/O (:mod:`abs_graph.wire`), which leaves the transport alone.  The wake-up latency
request is run_stack.sh's (:mod:`abs_stack.cpu_latency`, same default), and so is the
scheduling: every process of the ring under SCHED_FIFO at run_stack's priority where permitted
(:mod:`abs_stack.realtime`), so a ring and a graph run compare under the same policies.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import rclpy
from rclpy.serialization import serialize_message
from rclpy.task import Future

from abs_graph.gating import steady_clock, subscribe_when_matched
from abs_graph.qos import graph_qos
from abs_graph.spin import run_node
from abs_msgs.msg import BrakeCommand
from abs_stack.cpu_latency import DEFAULT_MAX_LATENCY_US, cpu_wakeup_latency, describe, \
    request_argument
from abs_stack.realtime import DEFAULT_PRIORITY, describe as describe_scheduling, policy_of, \
    priority_argument, request_fifo


def relay(index: int, hops: int, raw: bool) -> int:
    """Hop ``index``: answer every message of ring_<index> on ring_<index+1>."""
    def create():
        node = rclpy.create_node(f"ring_{index}")
        qos = graph_qos()
        publisher = node.create_publisher(BrakeCommand, f"ring_{(index + 1) % hops}", qos)
        # Like the graph's nodes: listen only once the next hop is matched, so the lead's
        # first match means the whole ring is (no first message lost).
        subscribe_when_matched(node, [(publisher, 1)], lambda: node.create_subscription(
            BrakeCommand, f"ring_{index}", publisher.publish, qos, raw=raw))
        node.done = Future()  # never: a relay runs until it is stopped
        return node
    return run_node(create, name=f"ring_{index}")


def lead(hops: int, laps: int, raw: bool) -> float:
    """Hop 0: wait until the ring is matched, send one message around ``laps`` times;
    returns laps/s.
    """
    state = {"laps": 0, "start": 0.0, "elapsed": None}

    def create():
        node = rclpy.create_node("ring_0")
        qos = graph_qos()
        publisher = node.create_publisher(BrakeCommand, "ring_1", qos)
        node.done = Future()

        def on_lap(msg):
            state["laps"] += 1
            if state["laps"] >= laps:
                state["elapsed"] = time.perf_counter() - state["start"]
                node.done.set_result(0)
            else:
                publisher.publish(msg)

        node.create_subscription(BrakeCommand, "ring_0", on_lap, qos, raw=raw)
        first = serialize_message(BrakeCommand()) if raw else BrakeCommand()

        def start():
            if publisher.get_subscription_count() >= 1:
                node.destroy_timer(timer)
                state["start"] = time.perf_counter()
                publisher.publish(first)

        timer = node.create_timer(0.005, start, clock=steady_clock())
        return node

    run_node(create, name="ring_0")
    if state["elapsed"] is None:
        raise RuntimeError("the ring was stopped before it finished")
    return laps / state["elapsed"]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hops", type=int, default=4)
    parser.add_argument("--laps", type=int, default=3000)
    parser.add_argument("--cpu-wakeup-latency-us", type=request_argument,
                        default=DEFAULT_MAX_LATENCY_US, metavar="{US|off}",
                        help="PM QoS wake-up latency request while the ring runs (as run_stack.sh)")
    parser.add_argument("--realtime-priority", type=priority_argument, default=DEFAULT_PRIORITY,
                        metavar="{1-99|off}",
                        help="SCHED_FIFO priority of the ring's processes (as run_stack.sh's "
                        "nodes); 'off': the normal policy")
    parser.add_argument("--raw", action="store_true",
                        help="pass serialised bytes (no rclpy message objects), as the graph does")
    parser.add_argument("--relay", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.relay is not None:
        return relay(args.relay, args.hops, args.raw)
    # This process first: the relays inherit its policy.
    request_fifo(args.realtime_priority)
    policies = {"ring_0": policy_of()}
    with cpu_wakeup_latency(args.cpu_wakeup_latency_us) as latency:
        relays = [subprocess.Popen([sys.executable, "-m", "abs_stack.ring", "--hops",
                                    str(args.hops), "--relay", str(i)]
                                   + (["--raw"] if args.raw else []))
                  for i in range(1, args.hops)]
        policies.update({f"ring_{i + 1}": policy_of(p.pid) for i, p in enumerate(relays)})
        try:
            laps_per_s = lead(args.hops, args.laps, args.raw)
        finally:
            for process in relays:
                process.terminate()
            for process in relays:
                process.wait(10)
    print(f"ring of {args.hops} processes ({'raw bytes' if args.raw else 'typed messages'}): "
          f"{laps_per_s:.0f} laps/s ({describe(latency)}; "
          f"{describe_scheduling(args.realtime_priority, policies)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
