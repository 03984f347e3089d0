"""The graph contract of the ABS stack: topic names, QoS profiles and exact stamp conversions.

Installed by the ``abs_msgs`` package next to the generated ``abs_msgs.msg`` module, so every
node -- including a pluggable controller that may depend on nothing but ``abs_msgs`` -- uses the
same names and QoS (see DESIGN.md section 6).

Topic names are relative (resolved in the node's namespace), except ``/clock``, which is global.

Time: stamps are exact integer nanoseconds, ``t_k = k * T_s``; convert with ``stamp_to_ns`` /
``ns_to_stamp`` (integer arithmetic only) and pair messages by stamp equality, never by float
comparison.
"""

import operator

from builtin_interfaces.msg import Time
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = [
    'WHEEL_STATE', 'ROAD_ESTIMATE', 'SLIP_REFERENCE', 'BRAKE_COMMAND', 'PLANT_STATE',
    'RUN_STATUS', 'CLOCK', 'GRAPH_QOS_DEPTH', 'graph_qos', 'recorder_qos',
    'stamp_to_ns', 'ns_to_stamp', 'STAMP_NS_MIN', 'STAMP_NS_MAX',
]

# --- topic names -------------------------------------------------------------------------------
WHEEL_STATE = 'wheel_state'        # abs_msgs/WheelState, plant -> estimator, mapping, controller
ROAD_ESTIMATE = 'road_estimate'    # abs_msgs/RoadEstimate, estimator -> mapping
SLIP_REFERENCE = 'slip_reference'  # abs_msgs/SlipReference, mapping -> controller
BRAKE_COMMAND = 'brake_command'    # abs_msgs/BrakeCommand, controller -> plant
PLANT_STATE = 'plant_state'        # abs_msgs/PlantState, plant ground truth (recording only)
RUN_STATUS = 'run_status'          # abs_msgs/RunStatus, plant, once at the end of a run
CLOCK = '/clock'                   # rosgraph_msgs/Clock, plant (sim time)

# --- QoS -----------------------------------------------------------------------------------------
#: History depth of every graph topic (DESIGN.md section 6 asks for >= 10).  The writers keep
#: 1000 samples because a reliable keep-last writer drops a sample its slowest reader has not yet
#: acknowledged once the history is full: the recorder (keep-all, outside the lockstep) may lag
#: the graph by up to this many steps (1 s at T_s = 1 ms) without losing anything (with 10, a
#: loaded machine lost 23 consecutive steps of a recording).
GRAPH_QOS_DEPTH = 1000

_NS_PER_S = 1_000_000_000
#: Range of ns_to_stamp: Time.sec is int32, Time.nanosec in [0, 1e9).
STAMP_NS_MIN = -(2**31) * _NS_PER_S
STAMP_NS_MAX = (2**31 - 1) * _NS_PER_S + _NS_PER_S - 1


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


# --- time ----------------------------------------------------------------------------------------
def stamp_to_ns(stamp) -> int:
    """Exact integer nanoseconds of a ``builtin_interfaces/Time`` (anything with sec, nanosec)."""
    return int(stamp.sec) * _NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    """``builtin_interfaces/Time`` for integer nanoseconds ``ns``, exactly (no float on the way).

    Accepts any integer type (int, numpy integers); floats are rejected.  ``Time.sec`` is an
    int32, so the representable range is ``STAMP_NS_MIN <= ns <= STAMP_NS_MAX`` (about +-68
    years); outside it a ValueError is raised.  ``nanosec`` is always in ``[0, 10**9)``.
    """
    if isinstance(ns, bool):
        raise TypeError('ns_to_stamp needs an integer number of nanoseconds, got bool')
    ns = operator.index(ns)  # TypeError for float and other non-integers
    if not STAMP_NS_MIN <= ns <= STAMP_NS_MAX:
        raise ValueError(f'{ns} ns is outside the range of builtin_interfaces/Time')
    sec, nanosec = divmod(ns, _NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)
