"""What the recorder (and salvage) hand rosbags for a bag: types, type hashes, QoS, the flush.

* Message types: the ROS 2 Jazzy store plus abs_msgs from its .msg files.  The bag embeds each
  type's ros2msg definition, so readers (rosbags AnyReader, mcap-ros2-support) decode it without
  registering anything.
* Type hashes: rosidl's own (``share/<pkg>/msg/<Name>.json``), as rosbag2 records them.
* QoS: rclpy profiles and MCAP channel metadata as rosbags ``Qos`` (``offered_qos_profiles``).
* The flush of the open MCAP chunk, through rosbags internals (docs/design.md §6, "Bag format").
"""

from __future__ import annotations

import json
import os
from functools import lru_cache
from pathlib import Path

import yaml
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.typesys import Stores, get_types_from_msg, get_typestore


def msg_folder(package: str) -> Path:
    """share/<package>/msg of the first prefix in AMENT_PREFIX_PATH that has it."""
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        folder = Path(prefix) / "share" / package / "msg"
        if folder.is_dir():
            return folder
    raise FileNotFoundError(f"{package} is not on AMENT_PREFIX_PATH: source scripts/env.sh first")


def abs_msgs_folder() -> Path:
    """share/abs_msgs/msg of the first prefix in AMENT_PREFIX_PATH that has it."""
    return msg_folder("abs_msgs")


@lru_cache(maxsize=1)
def graph_typestore():
    """A rosbags Typestore that knows every type the graph publishes."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted(abs_msgs_folder().glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"abs_msgs/msg/{path.stem}"))
    typestore.register(types)
    return typestore


@lru_cache(maxsize=None)
def rosidl_type_hash(ros_type: str) -> str:
    """The RIHS01 type hash rosidl generated for ``ros_type`` ('pkg/msg/Name'), from
    share/<pkg>/msg/<Name>.json: what a publisher of the type reports in its endpoint info and
    rosbag2 records as ``type_description_hash``.
    """
    package, _, name = ros_type.split("/")
    path = msg_folder(package) / f"{name}.json"
    for entry in json.loads(path.read_text())["type_hashes"]:
        if entry["type_name"] == ros_type:
            return entry["hash_string"]
    raise KeyError(f"{path} has no type hash of {ros_type}")


def connection_definition(ros_type: str) -> dict:
    """``msgdef`` and ``rihs01`` keyword arguments of rosbags' ``Writer.add_connection`` for
    ``ros_type``: the ros2msg definition rosbags generates from :func:`graph_typestore` and
    rosidl's type hash (rosbags' own ``hash_rihs01`` of the same types agrees; a test checks).
    """
    msgdef, _ = graph_typestore().generate_msgdef(ros_type, ros_version=2)
    return {"msgdef": msgdef, "rihs01": rosidl_type_hash(ros_type)}


def _qos_time(duration) -> QosTime:
    """An rclpy Duration as rmw_time_t (sec, nsec), the way rosbag2 writes it (Infinite is
    9223372036 s 854775807 ns, RMW_DURATION_INFINITE).
    """
    sec, nsec = divmod(int(duration.nanoseconds), 10**9)
    return QosTime(sec, nsec)


def offered_qos(profile, unknown_history_from=None) -> Qos:
    """An rclpy QoSProfile (e.g. a publisher's ``TopicEndpointInfo.qos_profile``) as rosbags Qos.

    DDS discovery does not carry a writer's history: rmw reports a remote publisher's history as
    UNKNOWN with depth 0.  With ``unknown_history_from`` (a QoSProfile), such a profile takes that
    profile's history and depth instead; every other policy is the one reported.
    """
    history, depth = profile.history, profile.depth
    if unknown_history_from is not None and QosHistory(int(history)) == QosHistory.UNKNOWN:
        history, depth = unknown_history_from.history, unknown_history_from.depth
    # rosbags' Qos enums have rmw's values (rmw/types.h), as do rclpy's policies.
    return Qos(
        history=QosHistory(int(history)),
        depth=int(depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=_qos_time(profile.deadline),
        lifespan=_qos_time(profile.lifespan),
        liveliness=QosLiveliness(int(profile.liveliness)),
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def _policy(enum, value):
    """A policy written by name (metadata version 9) or by number (version 8)."""
    return enum(value) if isinstance(value, int) else enum[str(value).upper()]


def qos_from_yaml(text: str) -> list[Qos]:
    """The profiles of an ``offered_qos_profiles`` YAML text (an MCAP channel's metadata entry,
    as rosbags and rosbag2 write it) as rosbags Qos; [] for an empty text.
    """
    profiles = yaml.safe_load(text) if text else None
    return [Qos(
        history=_policy(QosHistory, item["history"]),
        depth=int(item["depth"]),
        reliability=_policy(QosReliability, item["reliability"]),
        durability=_policy(QosDurability, item["durability"]),
        deadline=QosTime(item["deadline"]["sec"], item["deadline"]["nsec"]),
        lifespan=QosTime(item["lifespan"]["sec"], item["lifespan"]["nsec"]),
        liveliness=_policy(QosLiveliness, item["liveliness"]),
        liveliness_lease_duration=QosTime(item["liveliness_lease_duration"]["sec"],
                                          item["liveliness_lease_duration"]["nsec"]),
        avoid_ros_namespace_conventions=bool(item["avoid_ros_namespace_conventions"]),
    ) for item in profiles or ()]


def flush_open_chunk(writer) -> bool:
    """Write the open MCAP chunk of an open rosbags ``Writer`` (MCAP storage) to the file now;
    False when it holds nothing.

    rosbags (0.11.9) closes a chunk only once it exceeds 1 MiB and has no setting for that (no
    chunk size, no writer options), so this uses its storage internals: ``writer.storage`` (the
    McapWriter), its pending ``chunk.bio`` (a BytesIO), ``close_chunk()`` (writes the chunk and
    its message indexes, starts a new chunk) and ``bio`` (the file).  tests/test_bag_format.py
    pins them.
    """
    storage = writer.storage
    if not storage.chunk.bio.tell():
        return False
    storage.close_chunk()
    storage.bio.flush()
    return True
