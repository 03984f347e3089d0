"""QoS profiles of the graph's topics (docs/design.md §6)."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: History depth of every graph topic (docs/design.md §6 asks for >= 10).  The writers keep
#: 1000 samples because a reliable keep-last writer drops a sample its slowest reader has not yet
#: acknowledged once the history is full: the recorder (keep-all, outside the lockstep) may lag
#: the graph by up to this many steps (1 s at T_s = 1 ms) without losing anything (with 10, a
#: loaded machine lost 23 consecutive steps of a recording).
GRAPH_QOS_DEPTH = 1000


def graph_qos() -> QoSProfile:
    """QoS of every graph topic, /clock included: reliable, volatile, keep-last GRAPH_QOS_DEPTH."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=GRAPH_QOS_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def recorder_qos() -> QoSProfile:
    """QoS of the recorder's subscriptions: reliable, volatile, keep-all (it may lag)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
