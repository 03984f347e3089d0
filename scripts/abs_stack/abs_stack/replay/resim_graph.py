"""The re-simulated part of the graph, derived from :mod:`abs_graph.topology`: the lockstep
nodes after the plant, each answering every wheel_state on its per-step output, and the
recorder.
"""

from __future__ import annotations

from dataclasses import dataclass

from abs_graph import topology

#: The nodes of a re-simulation: no plant, so the recorder alone reads brake_command.
RESIM_GRAPH = topology.RESIM_CHAIN + (topology.RECORDER,)


@dataclass(frozen=True)
class ResimNode:
    """A re-simulated node, the per-step topic that answers each wheel_state sample, and that
    topic's readers in a re-simulation (what its ``expected_subscribers`` waits for).
    """

    node: topology.Node
    output_topic: str
    output_readers: tuple[str, ...]

    @property
    def name(self) -> str:
        return self.node.name


def _resim_node(node: topology.Node) -> ResimNode:
    output = next(t for t in node.publishes if topology.TOPICS_BY_NAME[t].per_step)
    return ResimNode(node, output, topology.subscribers_of(output, RESIM_GRAPH))


#: The chain in the order one wheel_state's answer travels.
RESIM_NODES = tuple(_resim_node(node) for node in topology.RESIM_CHAIN)
ANSWER_TOPICS = tuple(node.output_topic for node in RESIM_NODES)
#: Topics the resim report compares with the original bag (the fed one checks the feed): every
#: per-step topic the re-simulated nodes publish.
COMPARED_TOPICS = ("/" + topology.WHEEL_STATE.name,) + tuple(
    "/" + topic for node in topology.RESIM_CHAIN for topic in node.publishes
    if topology.TOPICS_BY_NAME[topic].per_step)
#: Readers of wheel_state and run_status in a re-simulation: the three nodes and the recorder.
RESIM_READERS = topology.subscribers_of(topology.WHEEL_STATE.name, RESIM_GRAPH)
