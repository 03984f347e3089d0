"""The node graph of the ABS stack, declared once: its topics, its nodes, who reads what.

Everything that depends on the graph's shape derives from this module: the start-up match
counts that run_stack hands each node, the recorder's topic set, the re-simulation's node chain
and the run reader's "one message per step" checks.  Adding a topic means adding it here and in
the nodes that publish and read it, nothing else.

Pure Python (no rclpy, no vehicle model), so every node -- the model-free controller included --
and every ROS-free tool may import it.  Topic names are relative (resolved in a node's
namespace), except ``/clock``, which is global.  docs/design.md §6 has the timing contract.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Iterable, Mapping


@dataclass(frozen=True)
class Topic:
    """A topic of the graph.

    Attributes:
        name: topic name, relative except ``/clock``.
        ros_type: message type, ``package/msg/Name``.
        per_step: True when the run has exactly one message per lockstep step on it.
        recorded: True when the recorder writes it to the bag.
    """

    name: str
    ros_type: str
    per_step: bool
    recorded: bool = True

    @property
    def leaf(self) -> str:
        """The last component of the name (``"wheel_state"``, ``"clock"``): what a bag reader
        matches, so a graph under a namespace reads the same.
        """
        return self.name.rpartition("/")[2]


CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", per_step=True)
WHEEL_STATE = Topic("wheel_state", "abs_msgs/msg/WheelState", per_step=True)
PLANT_STATE = Topic("plant_state", "abs_msgs/msg/PlantState", per_step=True)
#: The longitudinal accelerometer (REP 145); every step, marked "no data" on a car without one.
IMU = Topic("imu", "sensor_msgs/msg/Imu", per_step=True)
ROAD_ESTIMATE = Topic("road_estimate", "abs_msgs/msg/RoadEstimate", per_step=True)
SPEED_ESTIMATE = Topic("speed_estimate", "abs_msgs/msg/SpeedEstimate", per_step=True)
SLIP_REFERENCE = Topic("slip_reference", "abs_msgs/msg/SlipReference", per_step=True)
BRAKE_COMMAND = Topic("brake_command", "abs_msgs/msg/BrakeCommand", per_step=True)
RUN_STATUS = Topic("run_status", "abs_msgs/msg/RunStatus", per_step=False)
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", per_step=False)

#: Every topic, in the order a bag lists them.
TOPICS: tuple[Topic, ...] = (CLOCK, WHEEL_STATE, PLANT_STATE, IMU, ROAD_ESTIMATE, SPEED_ESTIMATE,
                             SLIP_REFERENCE, BRAKE_COMMAND, RUN_STATUS, DIAGNOSTICS)
TOPICS_BY_NAME: Mapping[str, Topic] = MappingProxyType({t.name: t for t in TOPICS})


@dataclass(frozen=True)
class Node:
    """A node of the graph, one process each.

    Attributes:
        name: node name (also its section in a run's parameter file).
        package: the ROS package that installs it.
        executable: its console script in ``lib/<package>/``.
        config: the shipped parameter file, relative to the package's share directory.
        publishes: topic name -> the node's integer parameter holding how many subscribers it
            waits for on that topic before it starts (None: it does not wait on that topic).
        subscribes: topic name -> the node's parameter holding how many publishers it waits
            for (None: it does not wait).
        lockstep: True for the nodes that step together on every sample (the recorder is
            outside the lockstep and may lag).
    """

    name: str
    package: str
    executable: str
    config: str
    publishes: Mapping[str, str | None] = field(default_factory=dict)
    subscribes: Mapping[str, str | None] = field(default_factory=dict)
    lockstep: bool = True


PLANT = Node(
    "plant", "abs_plant", "plant_node", "config/plant.yaml",
    publishes={CLOCK.name: "expected_clock_subscribers",
               WHEEL_STATE.name: "expected_wheel_state_subscribers",
               PLANT_STATE.name: "expected_plant_state_subscribers",
               IMU.name: "expected_imu_subscribers",
               RUN_STATUS.name: "expected_run_status_subscribers",
               DIAGNOSTICS.name: "expected_diagnostics_subscribers"},
    subscribes={BRAKE_COMMAND.name: "expected_command_publishers"})
ESTIMATOR = Node(
    "estimator", "abs_estimator", "estimator_node", "config/estimator.yaml",
    publishes={ROAD_ESTIMATE.name: "expected_subscribers",
               SPEED_ESTIMATE.name: "expected_speed_estimate_subscribers",
               DIAGNOSTICS.name: "expected_diagnostics_subscribers"},
    subscribes={WHEEL_STATE.name: None, IMU.name: "expected_imu_publishers",
                RUN_STATUS.name: None})
MAPPING = Node(
    "mapping", "abs_mapping", "mapping_node", "config/mapping.yaml",
    publishes={SLIP_REFERENCE.name: "expected_subscribers",
               DIAGNOSTICS.name: "expected_diagnostics_subscribers"},
    subscribes={ROAD_ESTIMATE.name: None, WHEEL_STATE.name: None, RUN_STATUS.name: None})
CONTROLLER = Node(
    "controller", "abs_controller", "controller_node", "config/controller.yaml",
    publishes={BRAKE_COMMAND.name: "expected_subscribers",
               DIAGNOSTICS.name: "expected_diagnostics_subscribers"},
    subscribes={WHEEL_STATE.name: None, SLIP_REFERENCE.name: None,
                SPEED_ESTIMATE.name: "expected_speed_estimate_publishers",
                RUN_STATUS.name: None})
RECORDER = Node(
    "recorder", "abs_stack", "recorder", "config/recorder.yaml",
    subscribes={t.name: None for t in TOPICS if t.recorded}, lockstep=False)

#: Every node in start order: the recorder first (it must see the first message), then the
#: chain from the controller back to the plant, which starts the clock last.
NODES: tuple[Node, ...] = (RECORDER, CONTROLLER, MAPPING, ESTIMATOR, PLANT)
NODES_BY_NAME: Mapping[str, Node] = MappingProxyType({n.name: n for n in NODES})
#: The nodes a re-simulation starts: every lockstep node that reads wheel_state and is not the
#: plant, in the order the answer to one wheel_state travels.
RESIM_CHAIN: tuple[Node, ...] = (ESTIMATOR, MAPPING, CONTROLLER)


def per_step_topics() -> tuple[Topic, ...]:
    """The topics with exactly one message per step, in :data:`TOPICS` order."""
    return tuple(t for t in TOPICS if t.per_step)


def recorded_topics() -> tuple[Topic, ...]:
    """The topics the recorder writes, in :data:`TOPICS` order."""
    return tuple(t for t in TOPICS if t.recorded)


def publishers_of(topic: str, nodes: Iterable[Node] = NODES) -> tuple[str, ...]:
    """Names of the ``nodes`` that publish ``topic``."""
    return tuple(n.name for n in nodes if topic in n.publishes)


def subscribers_of(topic: str, nodes: Iterable[Node] = NODES) -> tuple[str, ...]:
    """Names of the ``nodes`` that subscribe to ``topic``."""
    return tuple(n.name for n in nodes if topic in n.subscribes)


def start_up_wiring(nodes: Iterable[Node] = NODES) -> dict[str, dict[str, int]]:
    """Each node's start-up match counts in a graph made of ``nodes``.

    Returns ``{node name: {parameter: count}}``: for every topic a node publishes, the number of
    the other nodes that subscribe to it, and for every topic it waits on as a reader, the number
    of the other nodes that publish it.  A node of ``nodes`` may run on another host: it still
    counts (DDS matches it over the network).
    """
    nodes = tuple(nodes)
    wiring: dict[str, dict[str, int]] = {}
    for node in nodes:
        others = [n for n in nodes if n is not node]
        values = {}
        for topic, parameter in node.publishes.items():
            if parameter is not None:
                values[parameter] = len(subscribers_of(topic, others))
        for topic, parameter in node.subscribes.items():
            if parameter is not None:
                values[parameter] = len(publishers_of(topic, others))
        wiring[node.name] = values
    return wiring
