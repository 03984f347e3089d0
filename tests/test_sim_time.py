"""Every node on ``use_sim_time`` true and false: nothing that decides start-up, watchdogs,
re-sends or time-outs waits on ``/clock``.

The stand-in (the test's probe) is a simulator of another vehicle stack: it publishes ``/clock``
only once it sees the node's inputs subscribed -- which the start-up gating (abs_graph.gating)
does only once the probe's reader of the node's output is matched -- and then feeds the first
samples, stamped from t = 0, in lockstep.  A node whose gating (or plant start, watchdog,
re-send, recorder drain) ran on the node's clock would never subscribe, start or end, since
sim time does not move before ``/clock`` ticks (and stops between ticks).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import pytest

from support.ros_harness import REPO

pytestmark = pytest.mark.graph

MS = 1_000_000
SAMPLES = 5
#: Wall time a node gets to come up and subscribe its inputs, s (a 2-core machine under load).
START_TIMEOUT_S = 30.0
#: Wall time each sample gets to be answered, s.
ANSWER_TIMEOUT_S = 10.0


def _wheel_state(stamp_ns):
    from abs_graph.stamps import ns_to_stamp
    from abs_msgs.msg import WheelState
    msg = WheelState(omega=76.0, brake_pressure=10.0, vehicle_speed=20.0)
    msg.header.stamp = ns_to_stamp(stamp_ns)
    return msg


def _slip_reference(stamp_ns):
    from abs_graph.stamps import ns_to_stamp
    from abs_msgs.msg import SlipReference
    msg = SlipReference(slip_ratio=0.1)
    msg.header.stamp = ns_to_stamp(stamp_ns)
    return msg


def _road_estimate(stamp_ns):
    from abs_graph.stamps import ns_to_stamp
    from abs_msgs.msg import RoadEstimate
    msg = RoadEstimate(theta_hat=0.425, vehicle_speed_hat=20.0, valid=True)
    msg.header.stamp = ns_to_stamp(stamp_ns)
    return msg


#: topic -> (message type name in abs_msgs.msg, factory of the message stamped t)
_MESSAGES = {
    "wheel_state": ("WheelState", _wheel_state),
    "slip_reference": ("SlipReference", _slip_reference),
    "road_estimate": ("RoadEstimate", _road_estimate),
    "brake_command": ("BrakeCommand", None),
}


@dataclass(frozen=True)
class GatedNode:
    """A node of the graph as the stand-in sees it: its inputs (in the lockstep's order) and its
    output (the topic whose matched reader opens its gate)."""

    name: str
    executable: tuple[str, str]
    config: str
    inputs: tuple[str, ...]
    output: str


NODES = {
    "controller": GatedNode("controller", ("abs_controller", "controller_node"),
                            "abs_controller/config/controller.yaml",
                            ("wheel_state", "slip_reference"), "brake_command"),
    # The managed variant (autostart: configured and activated at start), same gating.
    "lifecycle_controller": GatedNode("controller", ("abs_controller", "lifecycle_controller_node"),
                                      "abs_controller/config/controller.yaml",
                                      ("wheel_state", "slip_reference"), "brake_command"),
    "estimator": GatedNode("estimator", ("abs_estimator", "estimator_node"),
                           "abs_estimator/config/estimator.yaml",
                           ("wheel_state",), "road_estimate"),
    "mapping": GatedNode("mapping", ("abs_mapping", "mapping_node"),
                         "abs_mapping/config/mapping.yaml",
                         ("wheel_state", "road_estimate"), "slip_reference"),
}


#: The graph's chain behind the plant, each node gated on the next one's reader.
CHAIN = (NODES["estimator"], NODES["mapping"], NODES["controller"])


def _message_type(topic):
    import abs_msgs.msg
    return getattr(abs_msgs.msg, _MESSAGES[topic][0])


def _sim_time_args(use_sim_time: bool) -> list[str]:
    return ["-p", f"use_sim_time:={'true' if use_sim_time else 'false'}"]


def _stamp_ns(msg) -> int:
    from abs_graph.stamps import stamp_to_ns
    return stamp_to_ns(msg.header.stamp)


def _clock_publisher(graph):
    from abs_graph import topology
    from rosgraph_msgs.msg import Clock
    publisher = graph.publisher(Clock, topology.CLOCK.name)

    def tick(stamp_ns):
        from abs_graph.stamps import ns_to_stamp
        publisher.publish(Clock(clock=ns_to_stamp(stamp_ns)))

    return tick


def _wait_for_clock_subscription(graph, node_name):
    """The node runs on sim time: its TimeSource subscribed /clock (before any gating)."""
    from abs_graph import topology
    graph.wait_for_endpoint(topology.CLOCK.name, node_name, "subscription",
                            timeout=START_TIMEOUT_S)


def _feed_in_lockstep(graph, tick, publishers, inputs, answers, what):
    """Samples 0, 1 ms, ...: /clock of the stamp, then the inputs stamped with it, then wait
    for the answer stamped with it (as the plant steps)."""
    for k in range(SAMPLES):
        stamp_ns = k * MS
        tick(stamp_ns)
        for topic in inputs:
            publishers[topic].publish(_MESSAGES[topic][1](stamp_ns))
        graph.spin_until(lambda: len(answers) > k, timeout=ANSWER_TIMEOUT_S,
                         what=lambda: f"the {what} for the sample stamped {stamp_ns} ns "
                                      f"(have {[_stamp_ns(m) for m in answers]})")
    assert [_stamp_ns(m) for m in answers] == [k * MS for k in range(SAMPLES)]


@pytest.mark.parametrize("use_sim_time", [True, False], ids=["sim_time", "wall_time"])
@pytest.mark.parametrize("node_name", sorted(NODES))
def test_node_answers_every_first_sample_of_a_clock_started_after_matching(
        ros_graph, node_name, use_sim_time):
    node = NODES[node_name]
    # The stand-in reads the node's output from the start: it opens the node's gate.
    output_sub, answers = ros_graph.collect(_message_type(node.output), node.output)
    tick = _clock_publisher(ros_graph)
    publishers = {topic: ros_graph.publisher(_message_type(topic), topic) for topic in node.inputs}
    process = ros_graph.start(node.executable, [
        "--ros-args", "--params-file", str(REPO / node.config), *_sim_time_args(use_sim_time),
        "-p", "expected_subscribers:=1"])
    if use_sim_time:
        _wait_for_clock_subscription(ros_graph, node.name)
    # The node subscribes its inputs only once its output is matched (the gating) -- and /clock
    # has not ticked yet.
    for publisher in publishers.values():
        ros_graph.wait_for_subscribers(publisher, 1, timeout=START_TIMEOUT_S)
    ros_graph.wait_for_publishers(output_sub, 1, timeout=START_TIMEOUT_S)
    # Only now does the stand-in start its clock.
    _feed_in_lockstep(ros_graph, tick, publishers, node.inputs, answers, node.output)
    assert ros_graph.stop(process) == 0


def test_the_chain_on_sim_time_starts_when_the_stand_in_starts_its_clock_after_matching(
        ros_graph):
    """estimator -> mapping -> controller, each on sim time and gated on the next one; the
    stand-in plant reads brake_command and starts /clock once all three read wheel_state."""
    from abs_msgs.msg import BrakeCommand
    command_sub, commands = ros_graph.collect(BrakeCommand, "brake_command")
    tick = _clock_publisher(ros_graph)
    wheel = ros_graph.publisher(_message_type("wheel_state"), "wheel_state")
    processes = [ros_graph.start(node.executable, [
        "--ros-args", "--params-file", str(REPO / node.config), *_sim_time_args(True),
        "-p", "expected_subscribers:=1"]) for node in CHAIN]
    ros_graph.wait_for_subscribers(wheel, len(CHAIN), timeout=START_TIMEOUT_S)
    ros_graph.wait_for_publishers(command_sub, 1, timeout=START_TIMEOUT_S)
    _feed_in_lockstep(ros_graph, tick, {"wheel_state": wheel}, ("wheel_state",), commands,
                      "brake_command")
    for process in processes:
        assert ros_graph.stop(process) == 0


@pytest.mark.parametrize("use_sim_time", [True, False], ids=["sim_time", "wall_time"])
def test_plant_on_sim_time_starts_steps_and_re_sends(ros_graph, use_sim_time):
    """The plant is the clock master: on sim time it hears its own /clock, which it publishes
    only after its start-up wait; its start timer, watchdog and re-sends run on a steady
    clock all the same."""
    from abs_graph import stamps
    from abs_graph.qos import recorder_qos
    from abs_msgs.msg import BrakeCommand, RunStatus, WheelState
    command = ros_graph.publisher(BrakeCommand, "brake_command")
    _, samples = ros_graph.collect(WheelState, "wheel_state", recorder_qos())
    _, statuses = ros_graph.collect(RunStatus, "run_status")
    plant = ros_graph.start(("abs_plant", "plant_node"), [
        "--ros-args", "--params-file", str(REPO / "abs_plant" / "config" / "plant.yaml"),
        *_sim_time_args(use_sim_time), "-p", "expected_wheel_state_subscribers:=1",
        "-p", "command_timeout_s:=0.5", "-p", "command_resends:=1"])
    plant.expected_exit = True

    def stamps_seen():
        return [_stamp_ns(m) for m in samples]

    for k in range(SAMPLES):
        ros_graph.spin_until(lambda: k * MS in stamps_seen(), timeout=START_TIMEOUT_S,
                             what=lambda: f"the wheel_state stamped {k * MS} ns (have "
                                          f"{stamps_seen()})")
        answer = BrakeCommand(pressure_rate=100.0)
        answer.header.stamp = stamps.ns_to_stamp(k * MS)
        command.publish(answer)
    # The next sample is not answered: re-sent once after command_timeout_s, then the error.
    ros_graph.spin_until(lambda: bool(statuses), timeout=ANSWER_TIMEOUT_S,
                         what="the run_status after the re-send")
    seen = stamps_seen()
    # (A loaded machine may make the plant re-send an answered sample too: consecutive repeats.)
    assert [s for i, s in enumerate(seen) if i == 0 or s != seen[i - 1]] == \
        [k * MS for k in range(SAMPLES + 1)]
    assert seen.count(SAMPLES * MS) == 2, "the unanswered sample, re-sent once"
    assert statuses[0].reason == RunStatus.REASON_ERROR
    assert plant.wait(10.0) == 1


@pytest.mark.parametrize("use_sim_time", [True, False], ids=["sim_time", "wall_time"])
def test_recorder_on_sim_time_closes_the_bag_after_the_clock_stopped(ros_graph, tmp_path,
                                                                    use_sim_time):
    """After run_status /clock no longer ticks; the recorder's drain timer must still run.  The
    writers stay, so only the drain's idle time-out (a timer: no message comes after the last
    one) can close the bag."""
    from abs_graph import stamps, topology
    from abs_msgs.msg import RunStatus
    from abs_stack.bag_reader import read_run
    from abs_stack.recorder import message_class
    from rclpy.duration import Duration
    from rosgraph_msgs.msg import Clock

    bag = tmp_path / "bag"
    recorder = ros_graph.start(sys.executable, [
        "-m", "abs_stack.recorder", bag, "--ros-args", *_sim_time_args(use_sim_time),
        "-p", "drain_idle_s:=0.5"], name="recorder")
    recorder.expected_exit = True
    topics = {t.name: message_class(t.ros_type) for t in topology.recorded_topics()}
    publishers = {topic: ros_graph.publisher(kind, topic) for topic, kind in topics.items()}
    for publisher in publishers.values():
        ros_graph.wait_for_subscribers(publisher, 1, timeout=START_TIMEOUT_S)
    for k in range(SAMPLES):
        stamp = stamps.ns_to_stamp(k * MS)
        publishers[topology.CLOCK.name].publish(Clock(clock=stamp))
        for topic in topics:  # /diagnostics too: every recorded topic gets messages
            if topic not in (topology.CLOCK.name, topology.RUN_STATUS.name):
                message = topics[topic]()
                message.header.stamp = stamp
                publishers[topic].publish(message)
    status = RunStatus(steps=SAMPLES, reason=RunStatus.REASON_STOPPED, detail="stopped")
    status.header.stamp = stamps.ns_to_stamp((SAMPLES - 1) * MS)
    publishers[topology.RUN_STATUS.name].publish(status)
    for publisher in publishers.values():
        assert publisher.wait_for_all_acked(Duration(seconds=5.0))
    assert recorder.wait(timeout=15.0) == 0
    run = read_run(bag)
    assert run.run_end.steps == SAMPLES and len(run.wheel_state) == SAMPLES
