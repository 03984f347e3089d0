"""The recorder's drain after run_status (abs_stack.recorder).

A node may publish after run_status on its way out (the controller's last /diagnostics): the
recorder keeps the bag open until the graph's writers have left, not only until the per-step
topics are complete.  A fresh-clone CI run once had that last /diagnostics in one of two
identical runs only."""

from __future__ import annotations

import sys
import time

import pytest

pytestmark = pytest.mark.graph

STEPS = 3
PERIOD_NS = 1_000_000


def test_a_message_published_after_run_status_is_recorded_until_the_writers_leave(ros_graph,
                                                                                  tmp_path):
    from abs_graph import stamps, topology
    from abs_msgs.msg import (BrakeCommand, PlantState, RoadEstimate, RunStatus, SlipReference,
                              WheelState)
    from abs_stack.bag_reader import read_run
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.duration import Duration
    from rosgraph_msgs.msg import Clock

    bag = tmp_path / "bag"
    recorder = ros_graph.start(sys.executable, ["-m", "abs_stack.recorder", bag], name="recorder")
    recorder.expected_exit = True
    topics = {topology.CLOCK.name: Clock, topology.WHEEL_STATE.name: WheelState,
              topology.PLANT_STATE.name: PlantState, topology.ROAD_ESTIMATE.name: RoadEstimate,
              topology.SLIP_REFERENCE.name: SlipReference,
              topology.BRAKE_COMMAND.name: BrakeCommand,
              topology.RUN_STATUS.name: RunStatus, "/diagnostics": DiagnosticArray}
    publishers = {topic: ros_graph.publisher(kind, topic) for topic, kind in topics.items()}
    for publisher in publishers.values():
        ros_graph.wait_for_subscribers(publisher, 1, timeout=30.0)
    for k in range(STEPS):
        stamp = stamps.ns_to_stamp(k * PERIOD_NS)
        for topic, kind in topics.items():
            if topic == topology.CLOCK.name:
                publishers[topic].publish(Clock(clock=stamp))
            elif topic not in (topology.RUN_STATUS.name, "/diagnostics"):
                message = kind()
                message.header.stamp = stamp
                publishers[topic].publish(message)
    status = RunStatus(steps=STEPS, reason=RunStatus.REASON_STOPPED, detail="stopped")
    status.header.stamp = stamps.ns_to_stamp((STEPS - 1) * PERIOD_NS)
    publishers[topology.RUN_STATUS.name].publish(status)
    # Every per-step topic is complete now; the writers are still there.
    time.sleep(0.5)
    assert recorder.alive(), recorder.logs()
    last = DiagnosticArray()
    last.header.stamp = status.header.stamp
    publishers["/diagnostics"].publish(last)
    for publisher in publishers.values():
        assert publisher.wait_for_all_acked(Duration(seconds=5.0))
        ros_graph.node.destroy_publisher(publisher)
    assert recorder.wait(timeout=15.0) == 0
    run = read_run(bag)
    assert run.topic_counts["/diagnostics"] == 1
    assert run.run_end.steps == STEPS and len(run.wheel_state) == STEPS
