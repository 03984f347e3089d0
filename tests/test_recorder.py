"""The recorder's drain after run_status (scripts/abs_stack/recorder.py).

A node may publish after run_status on its way out (the controller's last /diagnostics): the
recorder keeps the bag open until the graph's writers have left, not only until the per-step
topics are complete.  A fresh-clone CI run once had that last /diagnostics in one of two
identical runs only."""

from __future__ import annotations

import os
import sys
import time

from ros_harness import REPO

STEPS = 3
PERIOD_NS = 1_000_000


def test_a_message_published_after_run_status_is_recorded_until_the_writers_leave(ros_graph,
                                                                                  tmp_path):
    import abs_graph
    from abs_msgs.msg import (BrakeCommand, PlantState, RoadEstimate, RunStatus, SlipReference,
                              WheelState)
    from abs_stack.summary import read_run
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.duration import Duration
    from rosgraph_msgs.msg import Clock

    bag = tmp_path / "bag"
    pythonpath = os.pathsep.join([str(REPO / "scripts"), os.environ.get("PYTHONPATH", "")])
    recorder = ros_graph.start(sys.executable, ["-m", "abs_stack.recorder", bag],
                               name="recorder", env={"PYTHONPATH": pythonpath})
    recorder.expected_exit = True
    topics = {abs_graph.CLOCK: Clock, abs_graph.WHEEL_STATE: WheelState,
              abs_graph.PLANT_STATE: PlantState, abs_graph.ROAD_ESTIMATE: RoadEstimate,
              abs_graph.SLIP_REFERENCE: SlipReference, abs_graph.BRAKE_COMMAND: BrakeCommand,
              abs_graph.RUN_STATUS: RunStatus, "/diagnostics": DiagnosticArray}
    publishers = {topic: ros_graph.publisher(kind, topic) for topic, kind in topics.items()}
    for publisher in publishers.values():
        ros_graph.wait_for_subscribers(publisher, 1, timeout=30.0)
    for k in range(STEPS):
        stamp = abs_graph.ns_to_stamp(k * PERIOD_NS)
        for topic, kind in topics.items():
            if topic == abs_graph.CLOCK:
                publishers[topic].publish(Clock(clock=stamp))
            elif topic not in (abs_graph.RUN_STATUS, "/diagnostics"):
                message = kind()
                message.header.stamp = stamp
                publishers[topic].publish(message)
    status = RunStatus(steps=STEPS, reason=RunStatus.REASON_STOPPED, detail="stopped")
    status.header.stamp = abs_graph.ns_to_stamp((STEPS - 1) * PERIOD_NS)
    publishers[abs_graph.RUN_STATUS].publish(status)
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
