"""scripts/replay.sh feeding nodes on ``use_sim_time:=true`` (docs/design.md §6, wall-time timers).

Play mode: the estimator, the mapping and the controller, each alone on sim time, are fed the
recorded inputs and ``/clock`` of a complete run_stack.sh recording by ``replay.sh BAG --topics
... --wait-for-subscribers 1``.  The replay starts only once the node subscribed its inputs,
which its start-up gating does before any ``/clock``; the node must then answer every fed sample
with one output of the same stamp, equal in decoded values to what the original node published
in the run (the node is deterministic in its inputs).  Its clock is read where rclpy uses it,
the stamp of the parameter event a ``set_parameters`` call publishes: 0 before the replay (no
``/clock`` yet), the bag's last ``/clock`` after it.

Resim mode: ``replay.sh BAG --resim --ros-args-file`` with ``use_sim_time`` true for every node
(``/**``), and replay.sh's own feeder and recorder on it too (``--ros-args``), answers every
sample and records every one, with outputs identical to the recording and to the resim with
``use_sim_time`` false; the nodes' ``/clock`` subscriptions show which clock they ran on.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from support.recorded_runs import PER_STEP_TOPICS, RUN_STEPS, bag_counts, record_full_stack_run
from support.ros_harness import REPO

REPLAY = REPO / "scripts" / "replay.sh"
#: Wall time a node gets to come up and subscribe its inputs, s (a loaded 2-core machine).
START_TIMEOUT_S = 30.0
#: Wall time for the replayed answers to arrive after the replay exited, s.
ANSWER_TIMEOUT_S = 30.0
#: Wall time of a replay.sh run (0.5 s of sim time at PLAY_RATE, or a resim of 501 steps), s.
REPLAY_TIMEOUT_S = 120.0
#: Replay speed of the play tests, sim s per wall s (see the play test).
PLAY_RATE = 0.2
#: The re-simulated nodes, by name.
RESIM_NODE_NAMES = ("estimator", "mapping", "controller")


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    """A complete run_stack.sh recording (dry, 0.5 s, every sample on every per-step topic)."""
    return record_full_stack_run(tmp_path_factory.mktemp("recorded"))


# --- helpers -------------------------------------------------------------------------------------
def start_replay(graph, *args):
    process = graph.start(REPLAY, [str(arg) for arg in args], name="replay")
    process.expected_exit = True
    return process


def wait_for_exit(graph, process, timeout: float = REPLAY_TIMEOUT_S, while_waiting=None) -> int:
    """Spin the probe until ``process`` exited (calling ``while_waiting()`` each slice)."""
    def exited():
        if while_waiting is not None:
            while_waiting()
        return process.returncode is not None

    graph.spin_until(exited, timeout, lambda: f"{process.describe()} to exit\n{process.logs()}")
    return process.returncode


def recorded_messages(bag: Path, topic: str) -> list[tuple[int, bytes]]:
    """(header stamp ns, serialised message) of ``topic`` in the bag, in recorded order."""
    from abs_graph import wire
    from abs_stack.replay.bag import open_bag, topic_messages
    with open_bag(bag) as reader:
        return [(wire.stamp_ns(data), bytes(data)) for _, _, data in topic_messages(reader, topic)]


def decoded(ros_type: str, data: bytes) -> str:
    """The decoded message as text (repr: exact floats, NaN equal to NaN)."""
    from abs_stack.bag_types import graph_typestore
    return repr(graph_typestore().deserialize_cdr(bytes(data), ros_type))


def node_clock_ns(graph, node_name: str, events: list, use_sim_time: bool) -> int:
    """The node's clock now, as rclpy stamps a ParameterEvent with ``node.get_clock().now()``:
    set ``use_sim_time`` to the value it has (nothing changes) through the node's
    set_parameters service, and take the stamp of the event it publishes.  The call is repeated
    until the probe has the event (its reader may not be matched for the first one)."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from abs_graph import stamps
    client = graph.node.create_client(SetParameters, f"/{node_name}/set_parameters")
    try:
        graph.spin_until(client.service_is_ready, START_TIMEOUT_S,
                         f"the set_parameters service of {node_name}")
        request = SetParameters.Request(parameters=[
            Parameter("use_sim_time", Parameter.Type.BOOL, use_sim_time).to_parameter_msg()])
        before = len(events)
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            future = client.call_async(request)
            graph.spin_until(future.done, START_TIMEOUT_S, f"{node_name}'s set_parameters reply")
            assert [r.successful for r in future.result().results] == [True]
            retry_s = time.monotonic() + 1.0
            graph.spin_until(lambda: len(events) > before or time.monotonic() > retry_s,
                             START_TIMEOUT_S, "the parameter event")
            ours = [e for e in events[before:] if e.node == f"/{node_name}"]
            if ours:
                return stamps.stamp_to_ns(ours[-1].stamp)
            if time.monotonic() > deadline:
                raise AssertionError(f"no parameter event of /{node_name} within "
                                     f"{START_TIMEOUT_S:g} s")
    finally:
        graph.node.destroy_client(client)


def collect_parameter_events(graph) -> list:
    from rcl_interfaces.msg import ParameterEvent
    from rclpy.qos import qos_profile_parameter_events
    _, events = graph.collect(ParameterEvent, "/parameter_events", qos_profile_parameter_events)
    return events


# --- play mode -----------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("node_name", RESIM_NODE_NAMES)
def test_replay_feeds_a_node_on_sim_time_every_sample_and_its_clock_follows_the_bag(
        ros_graph, recorded_run, node_name):
    from abs_graph import topology, wire
    from abs_graph.qos import recorder_qos
    from abs_stack.recorder import message_class
    node = topology.NODES_BY_NAME[node_name]
    output = next(t for t in node.publishes if topology.TOPICS_BY_NAME[t].per_step)
    inputs = [t for t in node.subscribes if topology.TOPICS_BY_NAME[t].per_step]
    bag = recorded_run / "bag"
    expected = recorded_messages(bag, "/" + output)
    clock_stamps = [stamp for stamp, _ in recorded_messages(bag, topology.CLOCK.name)]
    assert len(expected) == len(clock_stamps) == RUN_STEPS

    # The probe reads the node's output (raw, keep-all, like the recorder): that opens its gate.
    answers = []
    ros_graph.node.create_subscription(
        message_class(topology.TOPICS_BY_NAME[output].ros_type), output, answers.append,
        recorder_qos(), raw=True)
    events = collect_parameter_events(ros_graph)
    # The run's own parameters (what the recorded node ran with), this test's match counts:
    # the probe reads the per-step output, nobody /diagnostics.
    wiring = [f"{parameter}:={1 if topic == output else 0}"
              for topic, parameter in node.publishes.items() if parameter is not None]
    process = ros_graph.start((node.package, node.executable), [
        "--ros-args", "--params-file", recorded_run / "params.yaml",
        "-p", "use_sim_time:=true", *[arg for value in wiring for arg in ("-p", value)]])
    ros_graph.wait_for_endpoint(topology.CLOCK.name, node_name, "subscription",
                                timeout=START_TIMEOUT_S)
    assert node_clock_ns(ros_graph, node_name, events, True) == 0  # on sim time, no /clock yet

    # One subscriber (the node) on every replayed topic: its inputs, subscribed by the gating
    # before any /clock, and /clock, subscribed by its time source.  At a fifth of real time:
    # play mode does not wait for answers, so a node that stalls for 64 samples (its pairing
    # buffer; 64 ms at rate 1 on a loaded machine) would answer some with its fallback.
    replay = start_replay(ros_graph, bag, "--topics", *inputs, topology.CLOCK.name,
                          "--wait-for-subscribers", 1, "--start-timeout", START_TIMEOUT_S,
                          "--rate", PLAY_RATE)
    assert wait_for_exit(ros_graph, replay) == 0, replay.logs()
    assert f"published {(len(inputs) + 1) * RUN_STEPS} messages" in replay.stdout()
    ros_graph.spin_until(lambda: len(answers) >= RUN_STEPS, ANSWER_TIMEOUT_S,
                         lambda: f"{RUN_STEPS} answers on {output} (have {len(answers)})")
    assert [wire.stamp_ns(data) for data in answers] == [stamp for stamp, _ in expected]
    ros_type = topology.TOPICS_BY_NAME[output].ros_type
    differing = [wire.stamp_ns(data) for data, (_, original) in zip(answers, expected)
                 if decoded(ros_type, data) != decoded(ros_type, original)]
    assert differing == [], f"{len(differing)} answers differ from the recorded run"
    # The node's clock is the bag's: it stands at the last /clock the replay published.
    assert node_clock_ns(ros_graph, node_name, events, True) == clock_stamps[-1]
    assert ros_graph.stop(process) == 0


# --- resim mode ----------------------------------------------------------------------------------
def resim(graph, bag: Path, out: Path, parameter_file: Path, *ros_args: str
          ) -> tuple[dict, set[str]]:
    """replay.sh --resim with ``parameter_file`` (and ``ros_args`` for replay.sh's own nodes);
    (its report, the names of the nodes seen with a /clock subscription while it ran)."""
    from abs_graph import topology
    clock_readers: set[str] = set()

    def look():
        clock_readers.update(info.node_name for info in
                             graph.node.get_subscriptions_info_by_topic(topology.CLOCK.name))

    replay = start_replay(graph, bag, "--resim", "--out", out, "--ros-args-file", parameter_file,
                          *ros_args)
    assert wait_for_exit(graph, replay, while_waiting=look) == 0, replay.logs()
    return json.loads((out / "resim_report.json").read_text()), clock_readers


def assert_identical(topics: dict) -> None:
    """Every compared topic of a resim report: every stamp on both sides, every field equal."""
    for topic, result in topics.items():
        assert result["compared"] == RUN_STEPS, (topic, result)
        assert result["missing_in_resim"] == result["missing_in_original"] == 0, (topic, result)
        assert result["max_abs_difference"] and \
            set(result["max_abs_difference"].values()) == {0.0}, (topic, result)
        assert set(result["mismatches"].values()) <= {0}, (topic, result)


@pytest.mark.slow
def test_resim_on_sim_time_gives_the_outputs_of_the_resim_on_wall_time(ros_graph, recorded_run,
                                                                       tmp_path):
    from abs_stack.replay.bag import open_bag
    from abs_stack.replay.compare import compare_bags
    results = {}
    for use_sim_time in (True, False):
        name = "sim_time" if use_sim_time else "wall_time"
        value = "true" if use_sim_time else "false"
        parameters = tmp_path / f"{name}.yaml"
        parameters.write_text(f"/**:\n  ros__parameters:\n    use_sim_time: {value}\n")
        out = tmp_path / name
        # replay.sh's own feeder and recorder on the same clock as the nodes.
        report, clock_readers = resim(ros_graph, recorded_run / "bag", out, parameters,
                                      "--ros-args", "-p", f"use_sim_time:={value}")
        assert report["ok"] and report["answered"] == report["samples"] == RUN_STEPS, report
        assert report["unexpected_answers"] == 0
        assert_identical(report["topics"])  # against the recorded run
        counts = bag_counts(out / "bag")
        assert {topic: counts[topic] for topic in PER_STEP_TOPICS} == dict.fromkeys(
            PER_STEP_TOPICS, RUN_STEPS)
        assert counts["/run_status"] == 1
        results[use_sim_time] = (out / "bag", clock_readers)
    # Which clock the nodes ran on: on sim time each read /clock, on wall time none did.
    assert set(RESIM_NODE_NAMES) <= results[True][1]
    assert set(RESIM_NODE_NAMES).isdisjoint(results[False][1])
    with open_bag(results[True][0]) as on_sim_time, open_bag(results[False][0]) as on_wall_time:
        assert_identical(compare_bags(on_wall_time, on_sim_time))
