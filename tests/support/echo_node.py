#!/usr/bin/env python3
"""Echo node for the message round-trip test: for every abs_msgs type, subscribe on its graph
topic (abs_graph names, graph QoS) and republish each message unchanged on ``<topic>_echo``.

Before republishing it waits (bounded) until its echo publisher is matched, so a reliable echo
is never lost to discovery.

Ends cleanly (exit 0) on SIGINT/SIGTERM, the harness's stop().  It does not use rclpy's own
signal handler: that one shuts the context down from the handler, and a wait set being built at
that moment raises RCLError ("context is not valid") out of rclpy.spin(), seen here about once
in twenty stops.  Instead abs_graph.signal_stop.SignalStop's handler sets a flag that the spin loop
checks.
"""

import sys
import time

from abs_graph import topology
from abs_graph.qos import graph_qos
from abs_graph.signal_stop import SignalStop
from abs_msgs import msg as abs_msg
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

TOPICS = {
    abs_msg.WheelState: topology.WHEEL_STATE.name,
    abs_msg.RoadEstimate: topology.ROAD_ESTIMATE.name,
    abs_msg.SpeedEstimate: topology.SPEED_ESTIMATE.name,
    abs_msg.SlipReference: topology.SLIP_REFERENCE.name,
    abs_msg.BrakeCommand: topology.BRAKE_COMMAND.name,
    abs_msg.PlantState: topology.PLANT_STATE.name,
    abs_msg.RunStatus: topology.RUN_STATUS.name,
}


class Echo(Node):
    def __init__(self):
        super().__init__('abs_echo')
        self._keep = []
        for msg_type, topic in TOPICS.items():
            pub = self.create_publisher(msg_type, topic + '_echo', graph_qos())
            sub = self.create_subscription(
                msg_type, topic, lambda m, p=pub, t=topic: self._echo(p, t, m),
                graph_qos())
            self._keep.append((pub, sub))
        self.get_logger().info('echoing ' + ', '.join(TOPICS.values()))

    def _echo(self, pub, topic, message):
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.005)
        pub.publish(message)
        self.get_logger().info(f'echoed {topic} ({pub.get_subscription_count()} subscriber(s))')


def main():
    with SignalStop() as stop:
        rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
        node = Echo()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            while not stop.event.is_set():
                executor.spin_once(timeout_sec=0.05)
        finally:
            executor.shutdown()
            node.destroy_node()
            rclpy.try_shutdown()


if __name__ == '__main__':
    main()
