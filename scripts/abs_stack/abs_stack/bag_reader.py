"""Read a recorded run (rosbag2 MCAP bag) into a :class:`~abs_stack.runs.data.RunData`.

ROS-free (rosbags + numpy, no rclpy): the bag embeds every type's ros2msg definition, so no type
needs registering.  Topics are found by the last component of their name, so a graph under a
namespace (``/car1/wheel_state``) reads the same; ``/clock`` is global.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from abs_graph import topology
from abs_graph.timebase import NS_PER_S
from abs_stack.runs.data import (END_REASONS, MESSAGE_FIELDS, OPTIONAL_SERIES, PER_STEP_SERIES,
                                 RunData, RunEnd, message_value)

#: The graph topics the reader decodes: the per-step ones and run_status, by last name component.
_GRAPH_TYPES = {name: ros_type for name, (ros_type, _) in PER_STEP_SERIES.items()} | {
    topology.RUN_STATUS.leaf: topology.RUN_STATUS.ros_type}


class BagError(Exception):
    """A bag that cannot be read, or whose content breaks the graph's rules; the message names
    the bag path.
    """


def _graph_topic(graph_name: str, ros_type: str, connections, namespace: str | None,
                 bag_dir: Path) -> str | None:
    """The bag's topic of ``graph_name`` (matched by last name component and namespace)."""
    candidates = set()
    for connection in connections:
        prefix, _, last = connection.topic.rpartition("/")
        if last != graph_name or (namespace is not None and prefix not in (namespace, "")):
            continue
        if connection.msgtype != ros_type:
            raise BagError(f"{bag_dir}: topic {connection.topic} has type {connection.msgtype}, "
                           f"expected {ros_type}")
        candidates.add(connection.topic)
    if len(candidates) > 1:
        raise BagError(f"{bag_dir}: several '{graph_name}' topics "
                       f"({', '.join(sorted(candidates))}); pick one with the namespace argument")
    return candidates.pop() if candidates else None


def _stamp_ns(message) -> int:
    stamp = message.clock if hasattr(message, "clock") else message.header.stamp
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def _without_resends(arrays: dict[str, np.ndarray], topic: str,
                     bag_dir: Path) -> dict[str, np.ndarray]:
    """The columns without re-sent samples: the plant re-publishes the sample it waits on when
    no command comes within ``command_timeout_s`` (the same message again), so a stamp equal
    to the previous one with every value equal is a re-send and is dropped.  Equal stamps with
    other values are not, and raise BagError.
    """
    stamps = arrays["stamp_ns"]
    repeats = np.flatnonzero(np.diff(stamps) == 0) + 1
    if not repeats.size:
        return arrays
    for column, values in arrays.items():
        now, before = values[repeats], values[repeats - 1]
        same = now == before
        if values.dtype.kind == "f":
            same |= np.isnan(now) & np.isnan(before)
        if not np.all(same):
            index = int(repeats[np.flatnonzero(~same)[0]])
            raise BagError(
                f"{bag_dir}: stamps of {topic} must be unique and increasing, but message "
                f"{index} (stamp {int(stamps[index])} ns) repeats {int(stamps[index - 1])} ns "
                f"with another {column} -- two runs or a looped replay in one bag?")
    keep = np.ones(stamps.size, dtype=bool)
    keep[repeats] = False
    return {column: values[keep] for column, values in arrays.items()}


def _check_increasing(stamps: np.ndarray, topic: str, bag_dir: Path):
    """Stamps without re-sends (:func:`_without_resends`) must increase."""
    bad = np.flatnonzero(np.diff(stamps) < 0)
    if bad.size:
        index = int(bad[0]) + 1
        raise BagError(
            f"{bag_dir}: stamps of {topic} must be unique and increasing, but message {index} "
            f"(stamp {int(stamps[index])} ns) goes back from {int(stamps[index - 1])} ns -- two "
            "runs or a looped replay in one bag?")


def read_run(bag_dir: str | Path, namespace: str | None = None) -> RunData:
    """Read a rosbag2 directory recorded from the graph.

    Args:
        bag_dir: the bag directory (metadata.yaml + .mcap).
        namespace: namespace of the graph's topics (``"/car1"``), needed only when the bag holds
            the same topic under several namespaces; ``/clock`` is always global.

    Returns:
        :class:`RunData`.

    Raises:
        BagError: missing path, not a directory, no metadata.yaml, unreadable or truncated bag,
            a graph topic of the wrong type, ambiguous topics, or per-step stamps that go
            backwards or repeat with other values.  The message names the path.  (A repeat
            with equal values is the plant re-sending a sample and is dropped; ``topic_counts``
            still counts it.)
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.exists():
        raise BagError(f"{bag_dir}: no such bag directory")
    if not bag_dir.is_dir():
        raise BagError(f"{bag_dir}: not a bag directory (a rosbag2 bag is a directory with "
                       "metadata.yaml and an .mcap file)")
    if not (bag_dir / "metadata.yaml").is_file():
        raise BagError(f"{bag_dir}: not a rosbag2 bag: metadata.yaml is missing")
    if namespace is not None:
        namespace = "/" + namespace.strip("/") if namespace.strip("/") else ""
    topics, messages, counts = _decoded_messages(bag_dir, namespace)
    series = {}
    for name, (_, series_class) in PER_STEP_SERIES.items():
        if name in OPTIONAL_SERIES and topics[name] is None:
            series[name] = None
            continue
        decoded = messages[name]
        arrays = {"stamp_ns": np.array([_stamp_ns(m) for m in decoded], dtype=np.int64)}
        for column, message_field, dtype in MESSAGE_FIELDS[name]:
            arrays[column] = np.array([message_value(m, message_field) for m in decoded],
                                      dtype=dtype)
        arrays = _without_resends(arrays, topics[name], bag_dir)
        _check_increasing(arrays["stamp_ns"], topics[name], bag_dir)
        series[name] = series_class(**arrays)
    run_end = None
    if messages[topology.RUN_STATUS.leaf]:
        last = messages[topology.RUN_STATUS.leaf][-1]
        run_end = RunEnd(steps=int(last.steps),
                         reason=END_REASONS.get(int(last.reason), f"reason {last.reason}"),
                         detail=str(last.detail), sim_time_s=float(last.sim_time),
                         stamp_ns=_stamp_ns(last))
    return RunData(bag_dir=bag_dir, run_end=run_end,
                   topics={name: topic for name, topic in topics.items() if topic is not None},
                   topic_counts=counts, **series)


def _decoded_messages(bag_dir: Path, namespace: str | None):
    """The bag's graph topics decoded, in log-time order.

    Returns:
        (topics, messages, counts): graph name -> topic in the bag (None if missing); graph
        name -> decoded messages; every topic in the bag -> number of messages.
    """
    try:
        with AnyReader([bag_dir]) as reader:
            topics = {name: _graph_topic(name, ros_type, reader.connections, namespace, bag_dir)
                      for name, ros_type in _GRAPH_TYPES.items()}
            graph_name_of = {topic: name for name, topic in topics.items() if topic is not None}
            messages = {name: [] for name in topics}
            counts = {connection.topic: 0 for connection in reader.connections}
            listed = dict.fromkeys(counts, 0)
            for connection in reader.connections:
                listed[connection.topic] += connection.msgcount
            for connection, _, raw in reader.messages():
                counts[connection.topic] += 1
                name = graph_name_of.get(connection.topic)
                if name is not None:
                    messages[name].append(reader.deserialize(raw, connection.msgtype))
    except BagError:
        raise
    except Exception as error:
        # rosbags passes its decoders' errors (zstd, struct, mcap records) through unwrapped;
        # any of them means the bag is damaged or not a bag.
        raise BagError(f"{bag_dir}: cannot read the bag ({type(error).__name__}: {error}); "
                       "truncated, damaged or not a rosbag2 bag?") from error
    differ = {topic: (counts[topic], n) for topic, n in listed.items() if counts[topic] != n}
    if differ:
        raise BagError(f"{bag_dir}: the .mcap holds other message counts than metadata.yaml "
                       f"lists (topic: (read, listed)) {differ}; damaged bag?")
    return topics, messages, counts
