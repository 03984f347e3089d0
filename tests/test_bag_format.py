"""The bag's rosbag2 format (docs/design.md §6, "Bag format"): offered QoS profiles per topic,
rosidl's type hashes, readable by rosbags and by the mcap reader; the rosbags internals the
recorder's periodic flush relies on; salvage keeping QoS and hashes.

The first test runs ``scripts/run_stack.sh dry``, the second a recorder; the others start no
process but live here, so the module is in the graph tier.
"""

from __future__ import annotations

import json
import os
import subprocess
from io import BytesIO
from pathlib import Path

import pytest

pytestmark = pytest.mark.graph

REPO = Path(__file__).resolve().parents[1]
RUN_STACK = REPO / "scripts" / "run_stack.sh"
#: RMW_DURATION_INFINITE as rmw_time_t, what rosbag2 writes for an infinite duration.
INFINITE = {"sec": 9223372036, "nsec": 854775807}


def rosidl_hash(ros_type: str) -> str:
    """rosidl's RIHS01 hash of ``ros_type`` from share/<pkg>/msg/<Name>.json (read here, not
    through abs_stack.bag_types, which the recorder uses)."""
    package, _, name = ros_type.split("/")
    for prefix in os.environ["AMENT_PREFIX_PATH"].split(os.pathsep):
        path = Path(prefix) / "share" / package / "msg" / f"{name}.json"
        if path.is_file():
            hashes = {entry["type_name"]: entry["hash_string"]
                      for entry in json.loads(path.read_text())["type_hashes"]}
            return hashes[ros_type]
    raise AssertionError(f"no share/{package}/msg/{name}.json on AMENT_PREFIX_PATH")


def graph_qos_expected() -> dict:
    """The profile a graph writer offers, as metadata.yaml (version 9) spells it: graph_qos()'s
    reliability, durability, history and depth; the rest as the writer's endpoint info reports
    it (graph_qos() leaves them at the rmw default, which Fast DDS offers as automatic liveliness
    and infinite durations)."""
    from abs_graph.qos import GRAPH_QOS_DEPTH, graph_qos
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    qos = graph_qos()
    assert (qos.reliability, qos.durability, qos.history, qos.depth) == (
        ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, HistoryPolicy.KEEP_LAST,
        GRAPH_QOS_DEPTH)
    return {"history": "keep_last", "depth": GRAPH_QOS_DEPTH, "reliability": "reliable",
            "durability": "volatile", "deadline": INFINITE, "lifespan": INFINITE,
            "liveliness": "automatic", "liveliness_lease_duration": INFINITE,
            "avoid_ros_namespace_conventions": False}


def test_dry_run_bag_has_the_offered_qos_and_rosidl_type_hashes(ros_domain, tmp_path):
    import yaml
    from abs_graph import topology
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability, QosHistory, QosReliability
    from rosbags.rosbag2 import Reader

    out = tmp_path / "run"
    result = subprocess.run([str(RUN_STACK), "dry", "--out", str(out), "--no-plots"],
                            capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stderr
    assert "no writer in the graph view" not in (out / "logs" / "recorder.log").read_text()
    bag = out / "bag"
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    topics = {entry["topic_metadata"]["name"]: entry for entry in info["topics_with_message_count"]}
    recorded = {"/" + t.name.lstrip("/"): t.ros_type for t in topology.recorded_topics()}
    assert {name: entry["topic_metadata"]["type"] for name, entry in topics.items()} == recorded

    # metadata.yaml: one offered profile per writer of the topic (/diagnostics has one per node,
    # the others one), all graph_qos()'s; the type hash is rosidl's.
    expected_qos = graph_qos_expected()

    described = {t.leaf: t.name for t in topology.TOPICS}

    def writers(name: str) -> int:
        return len(topology.publishers_of(described[name.rpartition("/")[2]]))

    assert writers("/diagnostics") == 4 and writers("/wheel_state") == 1
    for name, entry in topics.items():
        metadata = entry["topic_metadata"]
        assert metadata["offered_qos_profiles"] == [expected_qos] * writers(name), name
        assert metadata["type_description_hash"] == rosidl_hash(metadata["type"]), name
        assert entry["message_count"] > 0, name
    abs_types = {f"abs_msgs/msg/{path.stem}" for path in
                 (REPO / "ros2_ws" / "install" / "abs_msgs" / "share" / "abs_msgs" / "msg")
                 .glob("*.json")}
    assert abs_types and abs_types <= set(recorded.values())

    # rosbags: the connections carry the same profiles and hashes; every message decodes.
    with Reader(bag) as reader:
        for connection in reader.connections:
            profiles = connection.ext.offered_qos_profiles
            assert len(profiles) == writers(connection.topic), connection.topic
            for qos in profiles:
                assert (qos.reliability, qos.durability, qos.history, qos.depth) == (
                    QosReliability.RELIABLE, QosDurability.VOLATILE, QosHistory.KEEP_LAST,
                    expected_qos["depth"]), connection.topic
            assert connection.digest == rosidl_hash(connection.msgtype), connection.topic
    counts: dict[str, int] = {}
    with AnyReader([bag]) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    assert counts == {name: entry["message_count"] for name, entry in topics.items()}

    # The mcap reader (mcap-ros2-support decoder): channels and schemas named as in
    # metadata.yaml, the profiles in the channel metadata, every message decodes.
    (mcap_path,) = bag.glob("*.mcap")
    mcap_counts: dict[str, int] = {}
    with open(mcap_path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert schema.name == topics[channel.topic]["topic_metadata"]["type"]
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            assert yaml.safe_load(channel.metadata["offered_qos_profiles"]) == \
                [expected_qos] * writers(channel.topic)
            # rosbags writes no type hash into the channel (rosbag2 does): docs/design.md §6.
            assert "topic_type_hash" not in channel.metadata
        for _, channel, _, decoded in reader.iter_decoded_messages():
            assert decoded is not None
            mcap_counts[channel.topic] = mcap_counts.get(channel.topic, 0) + 1
    assert mcap_counts == counts
    # The other differences docs/design.md §6 lists: file name and ros_distro.
    assert mcap_path.name == "bag.mcap" and info["relative_file_paths"] == ["bag.mcap"]
    assert info["ros_distro"] == "rosbags"


def test_recorder_takes_each_writers_offered_qos_and_lists_silent_topics(ros_graph, tmp_path):
    """Two writers with different QoS on one topic: a profile each, as their endpoint info
    reports it (history from graph_qos(): discovery does not carry it).  A topic without messages
    is listed at close, with graph_qos()."""
    import yaml
    from abs_graph import topology
    from abs_graph.qos import GRAPH_QOS_DEPTH, graph_qos
    from abs_msgs.msg import WheelState
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy

    bag = tmp_path / "bag"
    recorder = ros_graph.start(("abs_stack", "recorder"), [str(bag)], name="recorder")
    latched = graph_qos()
    latched.durability = DurabilityPolicy.TRANSIENT_LOCAL
    latched.deadline = Duration(seconds=1)
    publishers = [ros_graph.publisher(WheelState, topology.WHEEL_STATE.name, qos)
                  for qos in (graph_qos(), latched)]
    for publisher in publishers:
        ros_graph.wait_for_subscribers(publisher, 1, timeout=30.0)
    for k, publisher in enumerate(publishers):
        message = WheelState()
        message.header.stamp.nanosec = k
        publisher.publish(message)
    for publisher in publishers:
        assert publisher.wait_for_all_acked(Duration(seconds=5.0))
    assert ros_graph.stop(recorder) == 0, recorder.logs()
    assert "no writer in the graph view" not in recorder.logs()

    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    topics = {entry["topic_metadata"]["name"]: entry for entry in info["topics_with_message_count"]}
    assert set(topics) == {"/" + t.name.lstrip("/") for t in topology.recorded_topics()}
    wheel = topics["/" + topology.WHEEL_STATE.name]
    assert wheel["message_count"] == 2
    profiles = wheel["topic_metadata"]["offered_qos_profiles"]
    assert sorted((q["durability"], q["deadline"]["sec"], q["deadline"]["nsec"], q["reliability"],
                   q["history"], q["depth"]) for q in profiles) == [
        ("transient_local", 1, 0, "reliable", "keep_last", GRAPH_QOS_DEPTH),
        ("volatile", INFINITE["sec"], INFINITE["nsec"], "reliable", "keep_last", GRAPH_QOS_DEPTH)]
    for name, entry in topics.items():
        if entry is wheel:
            continue
        assert entry["message_count"] == 0, name
        (qos,) = entry["topic_metadata"]["offered_qos_profiles"]
        assert (qos["reliability"], qos["durability"], qos["history"], qos["depth"]) == (
            "reliable", "volatile", "keep_last", GRAPH_QOS_DEPTH), name
        assert entry["topic_metadata"]["type_description_hash"] == rosidl_hash(
            entry["topic_metadata"]["type"]), name


def test_rosbags_type_hashes_of_the_graph_types_equal_rosidls():
    """The schemas the bag embeds are rosbags' definitions of the types: rosbags' own hash of
    each equals rosidl's, so schema and recorded hash describe the same type."""
    from abs_graph import topology
    from abs_stack.bag_types import graph_typestore, rosidl_type_hash

    typestore = graph_typestore()
    for topic in topology.recorded_topics():
        assert typestore.hash_rihs01(topic.ros_type) == rosidl_hash(topic.ros_type), topic
        assert rosidl_type_hash(topic.ros_type) == rosidl_hash(topic.ros_type), topic


def _write(writer, connection, count: int, start_ns: int = 0) -> None:
    from rclpy.serialization import serialize_message
    from abs_msgs.msg import WheelState

    for k in range(count):
        message = WheelState()
        message.header.stamp.nanosec = start_ns + k
        writer.write(connection, start_ns + k, serialize_message(message))


def _stream_messages(path: Path) -> list:
    """Messages of an .mcap read as a stream up to its end or its first incomplete record."""
    from mcap.exceptions import McapError
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    messages = []
    try:
        for record in StreamReader(BytesIO(path.read_bytes())).records:
            if isinstance(record, Message):
                messages.append(record)
    except McapError:
        pass  # a file without footer ends mid-way
    return messages


def test_flush_relies_on_rosbags_mcap_writer_internals(tmp_path):
    """rosbags 0.11.9 has no setting for the chunk size (it closes a chunk past 1 MiB), so
    abs_stack.bag_types.flush_open_chunk uses its McapWriter's internals: this pins their names
    and what the flush needs from them."""
    from mcap.reader import make_reader
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
    from rosbags.rosbag2.storage_mcap import McapWriter

    from abs_stack.bag_types import connection_definition, flush_open_chunk

    writer = Writer(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()
    storage = writer.storage
    assert isinstance(storage, McapWriter)
    assert callable(storage.close_chunk) and hasattr(storage.bio, "flush")
    assert storage.chunk.bio.tell() == 0  # nothing pending yet (schemas come with a connection)
    connection = writer.add_connection("/wheel_state", "abs_msgs/msg/WheelState",
                                       **connection_definition("abs_msgs/msg/WheelState"))
    _write(writer, connection, 3)
    path = tmp_path / "bag" / "bag.mcap"
    assert _stream_messages(path) == []  # still in the open chunk, in memory
    assert flush_open_chunk(writer)
    assert storage.chunk.bio.tell() == 0  # a new, empty chunk
    assert [m.log_time for m in _stream_messages(path)] == [0, 1, 2]  # on disk, writer open
    size = path.stat().st_size
    assert not flush_open_chunk(writer) and path.stat().st_size == size  # nothing to write
    _write(writer, connection, 2, start_ns=3)
    writer.close()
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        assert len(reader.get_summary().chunk_indexes) == 2
        assert [m.log_time for _, _, m in reader.iter_messages()] == [0, 1, 2, 3, 4]


def test_salvage_keeps_each_topics_offered_qos_and_rosidl_hash(tmp_path):
    """A bag whose writer never closed (a killed recorder) rebuilt by salvage: the profiles of
    the channel metadata and rosidl's hash, not defaults."""
    import yaml
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    from abs_stack.bag_types import connection_definition, flush_open_chunk
    from abs_stack.salvage import salvage_bag

    profiles = [Qos(QosHistory.KEEP_LAST, 7, QosReliability.BEST_EFFORT, QosDurability.VOLATILE,
                    QosTime(0, 0), QosTime(1, 5), QosLiveliness.AUTOMATIC, QosTime(2, 0), False),
                Qos(QosHistory.KEEP_ALL, 0, QosReliability.RELIABLE,
                    QosDurability.TRANSIENT_LOCAL, QosTime(0, 0), QosTime(0, 0),
                    QosLiveliness.AUTOMATIC, QosTime(0, 0), False)]
    bag = tmp_path / "bag"
    writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()
    ros_type = "abs_msgs/msg/WheelState"
    connection = writer.add_connection("/wheel_state", ros_type, offered_qos_profiles=profiles,
                                       **connection_definition(ros_type))
    _write(writer, connection, 4)
    flush_open_chunk(writer)
    _write(writer, connection, 2, start_ns=4)  # the open chunk a SIGKILL loses
    try:
        assert salvage_bag(bag) == 4
    finally:
        writer.abort()
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    (entry,) = info["topics_with_message_count"]
    metadata = entry["topic_metadata"]
    assert entry["message_count"] == 4
    assert metadata["type_description_hash"] == rosidl_hash(ros_type)
    assert [(q["history"], q["depth"], q["reliability"], q["durability"], q["lifespan"])
            for q in metadata["offered_qos_profiles"]] == [
        ("keep_last", 7, "best_effort", "volatile", {"sec": 1, "nsec": 5}),
        ("keep_all", 0, "reliable", "transient_local", {"sec": 0, "nsec": 0})]
