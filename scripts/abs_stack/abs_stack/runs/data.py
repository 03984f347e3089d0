"""A run as arrays: one series per per-step topic of the graph, the run's end, its topics.

The series and their fields follow the messages of :mod:`abs_graph.topology`'s per-step topics
(a test holds every series field to its message's fields).  Stamps are exact integer ns.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from abs_graph import topology
from abs_graph.timebase import NS_PER_S

#: RunStatus.reason values (abs_msgs/msg/RunStatus.msg) and their names in the summary.
END_REASONS = {0: "stopped", 1: "time_limit", 2: "error"}


def _array(message_field: str, dtype=float):
    """A dataclass field holding one message field per sample (a path into the message:
    ``omega``, ``linear_acceleration.x``, ``linear_acceleration_covariance[0]``).
    """
    return field(metadata={"message_field": message_field, "dtype": dtype})


def message_value(message, path: str):
    """The value at ``path`` (see :func:`_array`) of a decoded message."""
    value = message
    for part in path.split("."):
        name, _, index = part.partition("[")
        value = getattr(value, name)
        if index:
            value = value[int(index.rstrip("]"))]
    return value


@dataclass(frozen=True)
class Series:
    """Messages of one per-step topic in stamp order.

    Attributes:
        stamp_ns: header stamps, integer ns, strictly increasing, shape (n,).
    """

    stamp_ns: np.ndarray

    @property
    def time_s(self) -> np.ndarray:
        """Stamps in s, shape (n,)."""
        return self.stamp_ns / NS_PER_S

    def __len__(self) -> int:
        return int(self.stamp_ns.size)


@dataclass(frozen=True)
class WheelStateSeries(Series):
    """``wheel_state`` (measured): omega rad/s, brake pressure bar, vehicle speed m/s."""

    omega_rad_s: np.ndarray = _array("omega")
    brake_pressure_bar: np.ndarray = _array("brake_pressure")
    vehicle_speed_m_s: np.ndarray = _array("vehicle_speed")


@dataclass(frozen=True)
class PlantStateSeries(Series):
    """``plant_state`` (ground truth): v m/s, omega rad/s, slip ratio, bristle deflection z m,
    brake pressure bar, road theta, friction coefficient mu, travelled distance m.
    """

    vehicle_speed_m_s: np.ndarray = _array("vehicle_speed")
    omega_rad_s: np.ndarray = _array("omega")
    slip_ratio: np.ndarray = _array("slip_ratio")
    bristle_deflection_m: np.ndarray = _array("bristle_deflection")
    brake_pressure_bar: np.ndarray = _array("brake_pressure")
    theta: np.ndarray = _array("theta")
    friction_coefficient: np.ndarray = _array("friction_coefficient")
    distance_m: np.ndarray = _array("distance")


@dataclass(frozen=True)
class ImuSeries(Series):
    """``imu`` (the longitudinal accelerometer, REP 145): a_x m/s^2 (NaN without an
    accelerometer) and the message's covariance[0], its noise variance m^2/s^4 (-1: no data).
    """

    acceleration_m_s2: np.ndarray = _array("linear_acceleration.x")
    variance_m2_s4: np.ndarray = _array("linear_acceleration_covariance[0]")


@dataclass(frozen=True)
class RoadEstimateSeries(Series):
    """``road_estimate``: theta_hat, observer's vehicle speed m/s, valid flag."""

    theta_hat: np.ndarray = _array("theta_hat")
    vehicle_speed_hat_m_s: np.ndarray = _array("vehicle_speed_hat")
    valid: np.ndarray = _array("valid", bool)


@dataclass(frozen=True)
class SpeedEstimateSeries(Series):
    """``speed_estimate``: v_hat m/s, its standard deviation m/s, the slip scale of a speed
    probe (1: none), valid flag.
    """

    vehicle_speed_m_s: np.ndarray = _array("vehicle_speed")
    vehicle_speed_std_m_s: np.ndarray = _array("vehicle_speed_std")
    slip_scale: np.ndarray = _array("slip_scale")
    valid: np.ndarray = _array("valid", bool)


@dataclass(frozen=True)
class SlipReferenceSeries(Series):
    """``slip_reference``: desired slip ratio lambda_d."""

    slip_ratio: np.ndarray = _array("slip_ratio")


@dataclass(frozen=True)
class BrakeCommandSeries(Series):
    """``brake_command``: commanded pressure rate u, bar/s."""

    pressure_rate_bar_s: np.ndarray = _array("pressure_rate")


@dataclass(frozen=True)
class RunEnd:
    """The ``run_status`` message: steps simulated, reason (``END_REASONS`` name), free-text
    detail, sim time at the end (s) and its stamp (ns).
    """

    steps: int
    reason: str
    detail: str
    sim_time_s: float
    stamp_ns: int


#: The graph's per-step topics by the last component of their name, with the message type and
#: the series each becomes (topic names and types from :mod:`abs_graph.topology`).
_SERIES_CLASSES = {"clock": Series, "wheel_state": WheelStateSeries,
                   "plant_state": PlantStateSeries, "imu": ImuSeries,
                   "road_estimate": RoadEstimateSeries, "speed_estimate": SpeedEstimateSeries,
                   "slip_reference": SlipReferenceSeries, "brake_command": BrakeCommandSeries}
#: Per-step series that are None in a RunData whose bag has no such topic (bags recorded
#: before the topic existed); every other series is empty then.
OPTIONAL_SERIES = frozenset({"imu"})
PER_STEP_SERIES = {topic.leaf: (topic.ros_type, _SERIES_CLASSES[topic.leaf])
                   for topic in topology.per_step_topics()}
#: graph name -> (series attribute, message field, dtype) of every field but the stamp.
MESSAGE_FIELDS = {name: [(f.name, f.metadata["message_field"], f.metadata["dtype"])
                         for f in fields(series_class) if f.name != "stamp_ns"]
                  for name, (_, series_class) in PER_STEP_SERIES.items()}


@dataclass(frozen=True)
class RunData:
    """A recorded run as arrays, one :class:`Series` per per-step topic (empty when the topic
    is missing from the bag or has no messages; ``imu`` is None when the bag has no imu topic,
    e.g. one recorded before the accelerometer existed).

    Attributes:
        bag_dir: the bag directory read.
        topics: graph name (``"wheel_state"``, ...) -> topic name found in the bag.
        topic_counts: every topic in the bag -> number of messages.
        run_end: the ``run_status`` message, or None if the bag has none.
    """

    bag_dir: Path
    clock: Series
    wheel_state: WheelStateSeries
    plant_state: PlantStateSeries
    imu: ImuSeries | None
    road_estimate: RoadEstimateSeries
    speed_estimate: SpeedEstimateSeries
    slip_reference: SlipReferenceSeries
    brake_command: BrakeCommandSeries
    run_end: RunEnd | None
    topics: dict[str, str]
    topic_counts: dict[str, int]


def paired_indices(stamps_a: np.ndarray, stamps_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices (ia, ib) of the samples of two series with equal stamps, in stamp order."""
    _, index_a, index_b = np.intersect1d(stamps_a, stamps_b, assume_unique=True,
                                         return_indices=True)
    return index_a, index_b
