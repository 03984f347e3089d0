"""Opening a recorded bag for replay, and the messages of its topics."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

from rosbags.highlevel import AnyReader, AnyReaderError

from abs_graph import wire
from abs_stack.bag_reader import BagError
from abs_stack.bag_types import graph_typestore
from abs_stack.parameter_file import UsageError


@contextmanager
def open_bag(path: Path):
    """Context manager: an opened rosbags AnyReader of the rosbag2 directory (or single .mcap
    file) at ``path``, closed on exit.

    Raises BagError for a missing path, a directory without metadata.yaml (e.g. a recording
    that never finished), a truncated or corrupt .mcap, or anything else that is not a bag.
    """
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise BagError(f"{path}: a directory without metadata.yaml is not a rosbag2 bag "
                       "(a recording that did not finish?)")
    try:
        reader = AnyReader([path], default_typestore=graph_typestore())
        reader.open()
    except (AnyReaderError, OSError) as error:
        raise BagError(f"{path}: not a readable bag: {error}") from None
    try:
        yield reader
    finally:
        reader.close()


def resolved_topic(name: str) -> str:
    """The bag's (absolute) spelling of a topic name given with or without the leading '/'."""
    return name if name.startswith("/") else "/" + name


def topic_messages(reader: AnyReader, topic: str):
    """(connection, log time ns, serialised data) of ``topic`` in log-time order; nothing when
    the bag lacks the topic (rosbags' messages() without connections reads every topic).
    """
    connections = [c for c in reader.connections if c.topic == topic]
    return reader.messages(connections) if connections else iter(())


def select_connections(reader: AnyReader, topics: list[str] | None) -> list:
    """The bag's connections of ``topics`` (every topic when None) that hold messages;
    UsageError for a topic the bag does not have.
    """
    available = sorted({connection.topic for connection in reader.connections})
    if topics is not None:
        unknown = sorted({resolved_topic(topic) for topic in topics} - set(available))
        if unknown:
            raise UsageError(f"the bag has no topic {', '.join(unknown)}; it has: "
                             f"{', '.join(available)}")
    wanted = set(available) if topics is None else {resolved_topic(topic) for topic in topics}
    return [connection for connection in reader.connections
            if connection.topic in wanted and connection.msgcount > 0]


def messages_by_stamp(reader: AnyReader, topic: str) -> dict[int, object]:
    """Decoded messages of ``topic`` keyed by header stamp (ns); the first of a repeated stamp."""
    result = {}
    for connection, _, data in topic_messages(reader, topic):
        result.setdefault(wire.stamp_ns(data), (connection, data))
    return {stamp: reader.deserialize(data, connection.msgtype)
            for stamp, (connection, data) in result.items()}
