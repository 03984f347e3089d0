"""Sim-time arithmetic of the graph: integer nanoseconds and the one conversion to seconds.

Pure Python (no rclpy): the ROS-free cores, the nodes and the tools all use it.
"""

from __future__ import annotations

#: Nanoseconds per second; stamps are exact integer ns (docs/design.md §6).
NS_PER_S = 1_000_000_000


def interval_s(stamp_ns: int, previous_stamp_ns: int | None) -> float:
    """Time from ``previous_stamp_ns`` to ``stamp_ns``, s; 0.0 when there is no previous stamp.

    Computed as ``difference * 1e-9``, the arithmetic every recorded run was made with (a
    division by ``NS_PER_S`` can differ in the last bit, and the cores' results would with it).
    """
    if previous_stamp_ns is None:
        return 0.0
    return (stamp_ns - previous_stamp_ns) * 1e-9
