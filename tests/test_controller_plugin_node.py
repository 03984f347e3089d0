"""The controller node, told only the wheel radius, against another quarter car in another
process (issue 17): the self-tuning DAFC identifies the car and tracks lambda_d.

The car is the one of abs_controller/test/test_controller_plugin.py (its own tyre curves,
R 0.31 m, I 1.2 kg*m^2, K_b 15 N*m/bar, its own limits and integrator) with a 10 ms lag and a
2 ms delay in its brake; here it runs in the test process and exchanges /clock, wheel_state,
slip_reference and brake_command with the controller node (use_sim_time) in lockstep, one
sample per 2 ms of sim time.
"""

from __future__ import annotations

import importlib.util
import math
import sys

import numpy as np
import pytest

from support.ros_harness import REPO

PLAIN = ("abs_controller", "controller_node")
CONFIG = REPO / "abs_controller" / "config" / "controller.yaml"
PERIOD_NS = 2_000_000


def _plugin_module():
    """abs_controller/test/test_controller_plugin.py: the other car and its tyres."""
    path = REPO / "abs_controller" / "test" / "test_controller_plugin.py"
    spec = importlib.util.spec_from_file_location("abs_controller_plugin_car", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module   # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


class NodeAsController:
    """What brake_other_car calls (``step`` and ``diagnostics``), answered by the node: each
    sample goes out as /clock, wheel_state and slip_reference stamped alike, and the node's
    brake_command of that stamp comes back.
    """

    class _Diagnostics:
        adaptation_norm = math.nan

    def __init__(self, graph, radius_m: float):
        from abs_msgs.msg import BrakeCommand, SlipReference, WheelState
        from rosgraph_msgs.msg import Clock
        self.graph, self.radius_m = graph, radius_m
        self.WheelState, self.SlipReference, self.Clock = WheelState, SlipReference, Clock
        self.clock = graph.publisher(Clock, "/clock")
        self.wheel = graph.publisher(WheelState, "wheel_state")
        self.reference = graph.publisher(SlipReference, "slip_reference")
        self.command_sub, self.commands = graph.collect(BrakeCommand, "brake_command")
        self.diagnostics = self._Diagnostics()
        self.stamp_ns = 1_000_000_000

    def wait_connected(self):
        for publisher in (self.wheel, self.reference):
            self.graph.wait_for_subscribers(publisher, 1, timeout=30)
        self.graph.wait_for_publishers(self.command_sub, 1, timeout=30)

    def step(self, slip, reference, speed_m_s, dt_s, pressure_bar):
        from abs_graph.stamps import ns_to_stamp
        if dt_s > 0.0:
            self.stamp_ns += PERIOD_NS
        stamp = ns_to_stamp(self.stamp_ns)
        self.clock.publish(self.Clock(clock=stamp))
        wheel = self.WheelState(omega=(1.0 - slip) * speed_m_s / self.radius_m,
                                brake_pressure=pressure_bar, vehicle_speed=speed_m_s)
        wheel.header.stamp = stamp
        expected = len(self.commands) + 1
        self.wheel.publish(wheel)
        message = self.SlipReference(slip_ratio=reference)
        message.header.stamp = stamp
        self.reference.publish(message)
        self.graph.spin_until(lambda: len(self.commands) >= expected, timeout=30,
                              what=f"the command of stamp {self.stamp_ns}")
        return self.commands[-1].pressure_rate


@pytest.mark.slow
def test_the_node_told_only_the_radius_tracks_another_car_with_a_lagged_brake(ros_graph):
    plugin = _plugin_module()
    car = plugin.LAGGED_CAR
    ros_graph.start(PLAIN, args=["--ros-args", "--params-file", str(CONFIG),
                                 "-p", "use_sim_time:=true",
                                 "-p", f"wheel_radius_m:={car.wheel_radius_m}"])
    controller = NodeAsController(ros_graph, car.wheel_radius_m)
    controller.wait_connected()
    rows = plugin.brake_other_car(controller, plugin.TYRES["burckhardt_dry_asphalt"], car,
                                  PERIOD_NS)
    assert rows[-1, 1] <= car.stop_speed_m_s + 0.5
    tracked = (rows[:, 0] >= 0.3) & (rows[:, 1] > 3.0)
    rms = math.sqrt(float(np.mean((rows[tracked, 2] - plugin.SLIP_REFERENCE) ** 2)))
    assert rms <= 0.01
    assert rows[rows[:, 1] > 3.0, 2].max() < 0.99
