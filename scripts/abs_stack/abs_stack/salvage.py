"""Rebuild a readable bag from the .mcap of a recorder that died before closing it.

A recorder killed with SIGKILL leaves an .mcap without summary or footer and no metadata.yaml.
Every chunk it had written is intact: this reads the file as a stream up to the first incomplete
record and writes those messages into a new, complete rosbag2 bag: same topics and types, the
offered QoS profiles of each channel's ``offered_qos_profiles`` metadata, and rosidl's type hashes
(rosbags does not put them in the MCAP channel; abs_stack.bag_types).  Messages still in the
recorder's memory (its open chunk, at most ``flush_period_s`` of them) are gone.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from abs_stack.bag_types import connection_definition, qos_from_yaml


def salvage_bag(bag_dir: Path) -> int:
    """Rewrite ``bag_dir`` from the intact part of its .mcap; returns the messages kept.

    The broken file is kept next to the bag as ``<name>.broken.mcap``.
    """
    bag_dir = Path(bag_dir)
    (mcap_path,) = bag_dir.glob("*.mcap")
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    with open(mcap_path, "rb") as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
        except McapError:
            pass  # the truncated tail (mcap.exceptions.EndOfFile): everything before it is read
    broken = bag_dir.parent / f"{bag_dir.name}.broken.mcap"
    shutil.move(mcap_path, broken)
    shutil.rmtree(bag_dir)
    writer = Writer(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()
    connections = {}
    for channel_id, channel in channels.items():
        ros_type = schemas[channel.schema_id].name
        connections[channel_id] = writer.add_connection(
            channel.topic, ros_type, serialization_format=channel.message_encoding,
            offered_qos_profiles=qos_from_yaml(channel.metadata.get("offered_qos_profiles", "")),
            **connection_definition(ros_type))
    for message in sorted(messages, key=lambda m: m.log_time):
        writer.write(connections[message.channel_id], message.log_time, message.data)
    writer.close()
    return len(messages)
