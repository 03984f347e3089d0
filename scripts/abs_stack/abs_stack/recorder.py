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

    recorder BAG_DIR [--ros-args ...]     (ros2_ws/install/abs_stack/lib/abs_stack/recorder)
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time

from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from rclpy.task import Future
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from abs_graph import topology

from abs_graph.qos import recorder_qos
from abs_graph.parameters import declare_parameters
from abs_graph import wire
from abs_graph.spin import run_node
from abs_stack.bag_types import graph_typestore

RECORDER_PARAMETERS = [
    ("drain_idle_s", 2.0, "after run_status: close the bag once nothing arrived for this long "
     "even if a per-step topic is short (a node died) or a writer is still there, s",
     (0.1, 600.0)),
    ("flush_period_s", 0.5, "wall time between writing out the open chunk (bounds what a killed "
     "recorder loses), s", (0.05, 60.0)),
]
#: Per-step topics: the drain waits until each holds as many messages as the run had steps.
PER_STEP_TOPICS = tuple(t.name for t in topology.per_step_topics())


def message_class(ros_type: str):
    """The rclpy message class of 'pkg/msg/Name'."""
    package, _, name = ros_type.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class Recorder(Node):
    """Writes every message of the graph's recorded topics (:func:`abs_graph.topology.
    recorded_topics`) to the bag at ``bag_path``."""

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
        self.expected_steps = None
        self.last_message = time.monotonic()
        typestore = graph_typestore()
        qos = recorder_qos()
        self.subscriptions_by_topic = {}
        for topic, ros_type in ((t.name, t.ros_type) for t in topology.recorded_topics()):
            subscription = self.create_subscription(
                message_class(ros_type), topic,
                lambda data, topic=topic: self.on_message(topic, data), qos, raw=True)
            resolved = subscription.topic_name
            connection = self.writer.add_connection(resolved, ros_type, typestore=typestore)
            self.subscriptions_by_topic[topic] = (subscription, connection)
            self.counts[topic] = 0
        self.drain_timer = None
        # rosbags closes a chunk only at 1 MiB (seconds of a run); closing it on a wall timer
        # bounds what a killed recorder loses to flush_period_s of messages.
        self.flush_timer = self.create_timer(flush_period_s, self.flush)

    def flush(self):
        storage = self.writer.storage
        if storage.chunk.bio.tell():
            storage.close_chunk()
            storage.bio.flush()

    def on_message(self, topic: str, data: bytes):
        _, connection = self.subscriptions_by_topic[topic]
        self.writer.write(connection, wire.stamp_ns(data), data)
        self.counts[topic] += 1
        self.last_message = time.monotonic()
        if topic == topology.RUN_STATUS.name and self.expected_steps is None:
            self.expected_steps = self.run_status_steps(data)
            self.drain_timer = self.create_timer(0.01, self.check_drained)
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
