"""Recorder node: every graph topic, serialised as received, into a rosbag2 MCAP bag.

Raw (serialised) subscriptions, reliable and keep-all: the recorder is outside the lockstep and
may lag, but it loses nothing.  Each message's log time is its header stamp (sim time), so a
replay follows sim time.  The bag is a rosbag2 directory (metadata.yaml version 9, one .mcap with
zstd-compressed chunks and the ros2msg schemas embedded), written with rosbags.

After ``run_status`` the recorder drains: it keeps writing until every per-step topic holds as
many messages as the run had steps and every writer of the graph's topics has left (the nodes
exit after ``run_status``, and what they publish on the way out -- the controller's last
``/diagnostics`` -- is acknowledged before they go), or until nothing arrives for
``drain_idle_s``; then it closes the bag and exits 0.  SIGINT/SIGTERM close the bag too; the
open chunk is written out every ``flush_period_s``, so a recorder killed outright loses at most
that much (see salvage.py).

Each topic's connection (MCAP channel, metadata.yaml entry) is added when its first message
arrives, with the QoS profiles its writers offered (one per publisher, from the recorder's graph
view, as ``ros2 bag record`` does) -- the recorder subscribes before any writer exists -- and
rosidl's type hash; a topic without messages gets one when the bag closes.  docs/design.md §6
("Bag format") has what the bag holds and how it differs from rosbag2's own writer.

    recorder BAG_DIR [--ros-args ...]     (ros2_ws/install/abs_stack/lib/abs_stack/recorder)
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

from rclpy.node import Node
from rclpy.task import Future
from rclpy.utilities import remove_ros_args
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from abs_graph import topology, wire
from abs_graph.gating import steady_clock
from abs_graph.parameters import declare_parameters
from abs_graph.qos import graph_qos, recorder_qos
from abs_graph.spin import run_node
from abs_graph.timebase import NS_PER_S
from abs_msgs.msg import PlantState
from abs_stack.bag_types import (connection_definition, flush_open_chunk, graph_typestore,
                                 offered_qos)
from abs_stack.progress import write_progress

RECORDER_PARAMETERS = [
    ("drain_idle_s", 2.0, "after run_status: close the bag once nothing arrived for this long "
     "even if a per-step topic is short (a node died) or a writer is still there, s",
     (0.1, 600.0)),
    ("flush_period_s", 0.5, "wall time between writing out the open chunk (bounds what a killed "
     "recorder loses), s", (0.05, 60.0)),
    ("progress_file", "", "JSON file rewritten with the run's latest plant_state (sim time, speed, "
     "distance, steps; abs_stack.progress) while the run goes on; empty: none", None),
    ("progress_period_s", 0.5, "wall time between rewrites of progress_file, s", (0.05, 60.0)),
]
_PLANT_STATE = wire.codec_for(PlantState)
#: Per-step topics: the drain waits until each holds as many messages as the run had steps.
PER_STEP_TOPICS = tuple(t.name for t in topology.per_step_topics())
#: How long the first message of a topic waits for its writer to show in the recorder's graph
#: view (discovery data, which comes with the match that delivered the message), s.
WRITER_INFO_WAIT_S = 0.5


def message_class(ros_type: str):
    """The rclpy message class of 'pkg/msg/Name'."""
    package, _, name = ros_type.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class Recorder(Node):
    """Writes every message of the graph's recorded topics (:func:`abs_graph.topology.
    recorded_topics`) to the bag at ``bag_path``.
    """

    def __init__(self, bag_path: str):
        super().__init__("recorder")
        values = declare_parameters(self, RECORDER_PARAMETERS)
        self.drain_idle_s = values["drain_idle_s"]
        flush_period_s = values["flush_period_s"]
        self.writer = Writer(bag_path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self.writer.open()
        self.done = Future()
        self.counts: dict[str, int] = {}
        #: On SIGINT/SIGTERM, what the readers hold is still written (abs_graph.spin), s.
        self.signal_drain_s = 0.5
        self.expected_steps = None
        self.last_message = time.monotonic()
        qos = recorder_qos()
        #: topic -> (subscription, its bag connection; None until the topic's first message)
        self.subscriptions_by_topic = {}
        self.definitions = {}
        for topic, ros_type in ((t.name, t.ros_type) for t in topology.recorded_topics()):
            subscription = self.create_subscription(
                message_class(ros_type), topic,
                lambda data, topic=topic: self.on_message(topic, data), qos, raw=True)
            # Resolved name, definition and rosidl's type hash now: a missing type fails the
            # start, and close() may come after the node is destroyed.
            self.definitions[topic] = (subscription.topic_name, ros_type,
                                       connection_definition(ros_type))
            self.subscriptions_by_topic[topic] = (subscription, None)
            self.counts[topic] = 0
        self.drain_timer = None
        # rosbags closes a chunk only at 1 MiB (seconds of a run); closing it on a wall timer
        # bounds what a killed recorder loses to flush_period_s of messages.  Both timers are on
        # a steady clock: with use_sim_time, /clock stops with the run (and before the drain).
        self.flush_timer = self.create_timer(flush_period_s, self.flush, clock=steady_clock())
        # The latest ground truth, decoded only when the progress file is rewritten.
        self.latest_plant_state: bytes | None = None
        self.progress_file = Path(values["progress_file"]) if values["progress_file"] else None
        if self.progress_file is not None:
            self.create_timer(values["progress_period_s"], self.write_progress,
                              clock=steady_clock())

    def write_progress(self):
        if self.latest_plant_state is None:
            return
        truth = _PLANT_STATE.decode(self.latest_plant_state)
        write_progress(self.progress_file, truth.stamp_ns / NS_PER_S, truth.vehicle_speed,
                       truth.distance, self.counts[topology.PLANT_STATE.name])

    def flush(self):
        flush_open_chunk(self.writer)

    def offered_qos_profiles(self, topic: str, wait_s: float) -> list:
        """The QoS profiles the writers of ``topic`` (resolved name) offer, one per publisher.

        The graph view lacks a writer's history (DDS discovery does not carry it: rmw reports
        UNKNOWN, depth 0); that part is graph_qos()'s, the QoS every writer of the graph uses.
        Without any writer in view after ``wait_s``, graph_qos() itself, with a warning.
        """
        deadline = time.monotonic() + wait_s
        while not (infos := self.get_publishers_info_by_topic(topic)) \
                and time.monotonic() < deadline:
            time.sleep(0.002)
        if not infos:
            self.get_logger().warning(f"{topic}: no writer in the graph view; its bag entry "
                                      "gets graph_qos() as the offered QoS")
            return [offered_qos(graph_qos())]
        return [offered_qos(info.qos_profile, unknown_history_from=graph_qos()) for info in infos]

    def add_connection(self, topic: str, profiles: list | None = None):
        """Add ``topic``'s connection to the bag, with ``profiles`` as its offered QoS (None: its
        writers' offered QoS, :meth:`offered_qos_profiles`).
        """
        subscription, _ = self.subscriptions_by_topic[topic]
        resolved, ros_type, definition = self.definitions[topic]
        if profiles is None:
            profiles = self.offered_qos_profiles(resolved, WRITER_INFO_WAIT_S)
        connection = self.writer.add_connection(resolved, ros_type,
                                                offered_qos_profiles=profiles, **definition)
        self.subscriptions_by_topic[topic] = (subscription, connection)
        return connection

    def received(self) -> int:
        """Messages received so far, every topic (abs_graph.spin's drain after a signal)."""
        return sum(self.counts.values())

    def on_message(self, topic: str, data: bytes):
        _, connection = self.subscriptions_by_topic[topic]
        if connection is None:
            connection = self.add_connection(topic)
        self.writer.write(connection, wire.stamp_ns(data), data)
        self.counts[topic] += 1
        self.last_message = time.monotonic()
        if topic == topology.PLANT_STATE.name:
            self.latest_plant_state = data
        if topic == topology.RUN_STATUS.name and self.expected_steps is None:
            self.expected_steps = self.run_status_steps(data)
            self.drain_timer = self.create_timer(0.01, self.check_drained,
                                                 clock=steady_clock())
        if self.expected_steps is not None:
            self.check_drained()

    @staticmethod
    def run_status_steps(data: bytes) -> int:
        message = graph_typestore().deserialize_cdr(data, "abs_msgs/msg/RunStatus")
        return int(message.steps)

    def check_drained(self):
        if self.done.done():
            return
        complete = all(self.counts[t] >= self.expected_steps for t in PER_STEP_TOPICS)
        writers_left = all(subscription.get_publisher_count() == 0
                           for subscription, _ in self.subscriptions_by_topic.values())
        idle = time.monotonic() - self.last_message > self.drain_idle_s
        if (complete and writers_left) or idle:
            if not complete:
                short = {t: self.counts[t] for t in PER_STEP_TOPICS
                         if self.counts[t] < self.expected_steps}
                self.get_logger().warning(
                    f"closing after {self.drain_idle_s} s without messages; run had "
                    f"{self.expected_steps} steps but these topics are short: {short}")
            self.done.set_result(0)

    def close(self):
        for topic, (_, connection) in list(self.subscriptions_by_topic.items()):
            if connection is None:
                # No message: listed all the same, with 0 messages and graph_qos() (the node
                # may be destroyed already, and its writers are gone by now anyway).
                self.add_connection(topic, profiles=[offered_qos(graph_qos())])
        self.writer.close()
        self.get_logger().info("bag closed: " + ", ".join(
            f"{topic} {count}" for topic, count in self.counts.items()))


def main(argv=None) -> int:
    argv = sys.argv if argv is None else argv
    parser = argparse.ArgumentParser(description="Record the ABS graph to a rosbag2 MCAP bag.")
    parser.add_argument("bag", help="bag directory to create (must not exist)")
    args = parser.parse_args(remove_ros_args(argv)[1:])
    recorder = None

    def create():
        nonlocal recorder
        recorder = Recorder(args.bag)
        return recorder

    try:
        return run_node(create, argv, name="recorder")
    finally:
        if recorder is not None:
            recorder.close()


if __name__ == "__main__":
    sys.exit(main())
