"""The live graph is the graph description: abs_graph.topology against a running run_stack.sh.

While a run goes on, every topic of the description has exactly the publishers and subscribers
(by node name) the description lists, nothing else on those topics; the bag then holds exactly
the recorded topics, /diagnostics from every node that publishes it.  The start-up wiring run_stack hands the nodes is the description's count
of readers and writers (a unit check, below).
"""

from __future__ import annotations

import json

import pytest
import yaml

from abs_graph import topology
from support.ros_harness import REPO

RUN_STACK = REPO / "scripts" / "run_stack.sh"


def resolved(name: str) -> str:
    """A topic name of the description in the root namespace."""
    return name if name.startswith("/") else "/" + name


@pytest.mark.graph
def test_live_graph_has_exactly_the_described_endpoints_and_bag(ros_graph, tmp_path):
    out = tmp_path / "run"
    # ice stops after about 20 s of sim time: long enough to look at the graph while it runs.
    run = ros_graph.start(RUN_STACK, ["ice", "--out", str(out), "--no-plots"], name="run_stack")
    probe = ros_graph.node.get_name()
    expected = {resolved(t.name): (set(topology.publishers_of(t.name)),
                                   set(topology.subscribers_of(t.name))) for t in topology.TOPICS}

    def seen() -> dict[str, tuple[set, set]]:
        node = ros_graph.node
        names = {}
        for topic in expected:
            publishers = {i.node_name for i in node.get_publishers_info_by_topic(topic)}
            subscribers = {i.node_name for i in node.get_subscriptions_info_by_topic(topic)}
            names[topic] = (publishers - {probe}, subscribers - {probe})
        return names

    def endpoint_counts() -> dict[str, tuple[int, int]]:
        node = ros_graph.node
        return {topic: (len(node.get_publishers_info_by_topic(topic)),
                        len(node.get_subscriptions_info_by_topic(topic))) for topic in expected}

    ros_graph.spin_until(lambda: seen() == expected, timeout=60.0,
                         what=lambda: f"the described endpoints; seen {seen()}")
    # Exactly: one endpoint per described node and topic (no node has two on one topic).
    assert endpoint_counts() == {topic: (len(pubs), len(subs))
                                 for topic, (pubs, subs) in expected.items()}
    assert run.wait(timeout=120.0) == 0, run.logs()

    metadata = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())
    recorded = {entry["topic_metadata"]["name"]: entry["message_count"]
                for entry in metadata["rosbag2_bagfile_information"]["topics_with_message_count"]}
    assert set(recorded) == {resolved(t.name) for t in topology.recorded_topics()}
    steps = json.loads((out / "summary.json").read_text())["steps"]
    for topic in topology.per_step_topics():
        assert recorded[resolved(topic.name)] == steps, topic.name

    # /diagnostics from every node that publishes it: a window each 0.1 s of sim time, and the
    # last one at the end of the run, with the same keys in every message of a node.
    from rosbags.highlevel import AnyReader
    statuses: dict[str, list] = {}
    with AnyReader([out / "bag"]) as reader:
        connections = [c for c in reader.connections if c.topic == topology.DIAGNOSTICS.name]
        for connection, _, raw in reader.messages(connections=connections):
            for status in reader.deserialize(raw, connection.msgtype).status:
                statuses.setdefault(status.name.split(":")[0], []).append(status)
    assert set(statuses) == set(topology.publishers_of(topology.DIAGNOSTICS.name))
    windows = steps // 100  # 1 ms steps, 0.1 s windows
    for name, received in statuses.items():
        assert windows <= len(received) <= windows + 2, (name, len(received))
        assert len({tuple(kv.key for kv in s.values) for s in received}) == 1, name


@pytest.mark.unit
def test_start_up_wiring_counts_the_described_readers_and_writers():
    wiring = topology.start_up_wiring()
    assert wiring["plant"] == {
        "expected_clock_subscribers": 1,            # the recorder
        "expected_wheel_state_subscribers": 4,      # estimator, mapping, controller, recorder
        "expected_plant_state_subscribers": 1,      # the recorder
        "expected_imu_subscribers": 2,              # estimator, recorder
        "expected_run_status_subscribers": 4,       # estimator, mapping, controller, recorder
        "expected_diagnostics_subscribers": 1,      # the recorder
        "expected_command_publishers": 1}           # the controller
    assert wiring["estimator"] == {"expected_subscribers": 2,
                                   "expected_diagnostics_subscribers": 1}
    assert wiring["mapping"] == {"expected_subscribers": 2,
                                 "expected_diagnostics_subscribers": 1}
    assert wiring["controller"] == {"expected_subscribers": 2,
                                    "expected_diagnostics_subscribers": 1}
    assert wiring["recorder"] == {}
    # Without the plant (a re-simulation) only the recorder reads brake_command.
    resim = topology.start_up_wiring(topology.RESIM_CHAIN + (topology.RECORDER,))
    assert resim["controller"] == {"expected_subscribers": 1,
                                   "expected_diagnostics_subscribers": 1}


@pytest.mark.unit
def test_every_node_parameter_the_description_names_is_a_shipped_parameter():
    for node in topology.NODES:
        shipped = yaml.safe_load((REPO / ("scripts/abs_stack" if node.package == "abs_stack"
                                          else node.package) / node.config).read_text())
        parameters = shipped[node.name]["ros__parameters"]
        for parameter in [*node.publishes.values(), *node.subscribes.values()]:
            if parameter is not None:
                assert parameter in parameters, (node.name, parameter)
