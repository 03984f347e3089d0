"""A scripted answering node for plant tests: answers every wheel_state with a brake_command of
the same stamp, computed only from that sample (ramp the pressure to 40 bar, then hold), and
exits on run_status.  Deterministic, so two lockstep runs must give identical plant states."""

import sys

from rclpy.node import Node
from rclpy.task import Future

from abs_graph import topology
from abs_graph.qos import graph_qos
from abs_graph.spin import run_node
from abs_msgs.msg import BrakeCommand, RunStatus, WheelState


class ScriptedController(Node):
    def __init__(self):
        super().__init__("controller")
        qos = graph_qos()
        self.publisher = self.create_publisher(BrakeCommand, topology.BRAKE_COMMAND.name, qos)
        self.create_subscription(WheelState, topology.WHEEL_STATE.name, self.on_wheel, qos)
        self.create_subscription(RunStatus, topology.RUN_STATUS.name, self.on_status, qos)
        self.done = Future()  # result: the exit code

    def on_wheel(self, msg):
        command = BrakeCommand()
        command.header.stamp = msg.header.stamp
        command.pressure_rate = 2000.0 if msg.brake_pressure < 40.0 else 0.0
        self.publisher.publish(command)

    def on_status(self, msg):
        self.done.set_result(0)


def main():
    return run_node(ScriptedController, name="scripted_controller")


if __name__ == "__main__":
    sys.exit(main())
