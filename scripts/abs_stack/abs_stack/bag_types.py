"""Message types of the graph for rosbags: the ROS 2 Jazzy store plus abs_msgs from its .msg files.

The bag embeds each type's ros2msg definition, so readers (rosbags AnyReader, mcap-ros2-support)
decode it without registering anything.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from rosbags.typesys import Stores, get_typestore, get_types_from_msg


def abs_msgs_folder() -> Path:
    """share/abs_msgs/msg of the first prefix in AMENT_PREFIX_PATH that has it."""
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        folder = Path(prefix) / "share" / "abs_msgs" / "msg"
        if folder.is_dir():
            return folder
    raise FileNotFoundError("abs_msgs is not on AMENT_PREFIX_PATH: source scripts/env.sh first")


@lru_cache(maxsize=1)
def graph_typestore():
    """A rosbags Typestore that knows every type the graph publishes."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted(abs_msgs_folder().glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"abs_msgs/msg/{path.stem}"))
    typestore.register(types)
    return typestore
