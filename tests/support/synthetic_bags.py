"""A synthetic braking run with known metrics, and bags of it written the way the recorder writes.

The trajectory is made up (v = 20 - 8 t, a road change at 10 m, a locked stretch, a theta_hat
that settles at known samples), so every metric of abs_stack.runs.metrics has an answer known from
the construction.  The bags are rosbag2 v9, MCAP, zstd chunks, written with rosbags.

Shared by tests/test_run_summary.py and tests/test_run_figures.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from abs_plant.road import RoadSegment, Scenario
from abs_stack.bag_types import graph_typestore
from abs_stack.runs.data import PER_STEP_SERIES
from abs_graph.topology import RUN_STATUS

PERIOD_NS = 1_000_000
WHEEL_RADIUS_M = 0.25

# The synthetic run: v = 20 - 8 t (m/s), x = 20 t - 4 t^2, samples k = 0 .. 2438 (1 ms).  v <= 0.5
# first at k = 2438 (v = 0.496); v > 3 m/s for k <= 2124; x >= 10 m (road change) from k = 564.
V0_M_S, DECELERATION_M_S2 = 20.0, 8.0
STEPS = 2439
LAST_FAST_K = 2124
ROAD_CHANGE_K = 564
SCENARIO = Scenario(name="synthetic", road=(RoadSegment(0.0, 0.425), RoadSegment(10.0, 8.0)),
                    initial_speed_m_s=V0_M_S)
SLIP_REFERENCE = 0.1
SLIP_RIPPLE = 0.02      # lambda = lambda_d +- this, alternating, where nothing else is set
LOCKED_K = range(1000, 1200)  # lambda = 1 (a locked wheel at v > 3 m/s: 0.2 s)


def synthetic_run() -> dict[str, np.ndarray]:
    """Arrays of one made-up braking run, one entry per sample k; tests edit them before
    writing.  Keys name the message fields: topic.field."""
    k = np.arange(STEPS)
    t = k * 1e-3
    v = V0_M_S - DECELERATION_M_S2 * t
    x = V0_M_S * t - 0.5 * DECELERATION_M_S2 * t ** 2
    slip = SLIP_REFERENCE + np.where(k % 2 == 0, SLIP_RIPPLE, -SLIP_RIPPLE)
    slip[k < 200] = 0.5                   # the first 0.2 s of braking: not judged
    slip[list(LOCKED_K)] = 1.0
    slip[k > LAST_FAST_K] = 1.0           # locked below 3 m/s: neither locked time nor RMS
    theta = np.where(x < 10.0, 0.425, 8.0)
    assert np.flatnonzero(theta == 8.0)[0] == ROAD_CHANGE_K
    theta_hat = np.empty(STEPS)
    theta_hat[:100] = 0.425 * 1.5
    theta_hat[100:ROAD_CHANGE_K] = 0.425 * 1.03   # inside the 5 % band ...
    theta_hat[150] = 0.425 * 1.06                 # ... but for one sample: settled from k = 151
    theta_hat[ROAD_CHANGE_K:ROAD_CHANGE_K + 300] = 0.425   # still the dry value on ice
    theta_hat[ROAD_CHANGE_K + 300:] = 8.0 * 0.97           # settled 0.3 s after the change
    theta_hat[k > LAST_FAST_K] = 1.0                        # off, but below 3 m/s: not judged
    pressure = np.minimum(2.0 * k, 150.0)
    return {
        "stamp_ns": k * PERIOD_NS,
        "plant_state.vehicle_speed": v,
        "plant_state.omega": (1.0 - slip) * v / WHEEL_RADIUS_M,
        "plant_state.slip_ratio": slip,
        "plant_state.bristle_deflection": -1e-3 * slip,
        "plant_state.brake_pressure": pressure,
        "plant_state.theta": theta,
        "plant_state.friction_coefficient": 0.8 * np.sin(np.pi * np.minimum(slip, 0.5)),
        "plant_state.distance": x,
        "wheel_state.omega": (1.0 - slip) * v / WHEEL_RADIUS_M,
        "wheel_state.brake_pressure": pressure,
        "wheel_state.vehicle_speed": v,
        # The accelerometer: the true -8 m/s^2 plus a 0.1 m/s^2 bias, noise variance 0.0025.
        "imu.linear_acceleration.x": np.full(STEPS, -DECELERATION_M_S2 + 0.1),
        "imu.linear_acceleration_covariance[0]": np.full(STEPS, 0.0025),
        "road_estimate.theta_hat": theta_hat,
        "road_estimate.vehicle_speed_hat": v + 0.1,
        "road_estimate.valid": k >= 100,
        "speed_estimate.vehicle_speed": v - 0.2,
        "speed_estimate.vehicle_speed_std": np.full(STEPS, 0.05),
        "speed_estimate.slip_scale": np.ones(STEPS),
        "speed_estimate.valid": k >= 50,
        "slip_reference.slip_ratio": np.full(STEPS, SLIP_REFERENCE),
        "brake_command.pressure_rate": np.where(pressure < 150.0, 2000.0, 0.0),
    }


def _stamp(typestore, ns: int):
    return typestore.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def _header(typestore, ns: int):
    return typestore.types["std_msgs/msg/Header"](stamp=_stamp(typestore, ns), frame_id="")


def _imu(typestore, header, values: dict):
    """A sensor_msgs/Imu as the plant sends it (REP 145: orientation and angular velocity
    unknown) with ``values``' linear_acceleration.x and linear_acceleration_covariance[0].
    """
    types = typestore.types
    unknown = np.array([-1.0] + [0.0] * 8)
    covariance = np.zeros(9)
    covariance[[0, 4, 8]] = values["linear_acceleration_covariance[0]"]
    return types["sensor_msgs/msg/Imu"](
        header=header,
        orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=0.0),
        orientation_covariance=unknown,
        angular_velocity=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
        angular_velocity_covariance=unknown,
        linear_acceleration=types["geometry_msgs/msg/Vector3"](
            x=values["linear_acceleration.x"], y=0.0, z=0.0),
        linear_acceleration_covariance=covariance)


def write_bag(path: Path, messages: dict[str, tuple[str, list[tuple[int, object]]]]) -> Path:
    """A rosbag2 v9 MCAP bag (zstd chunks) of ``{topic: (ros_type, [(log_time_ns, message)])}``."""
    typestore = graph_typestore()
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()
    for topic, (ros_type, items) in messages.items():
        connection = writer.add_connection(topic, ros_type, typestore=typestore)
        for log_time_ns, message in items:
            writer.write(connection, log_time_ns, typestore.serialize_cdr(message, ros_type))
    writer.close()
    return path


def run_messages(arrays: dict[str, np.ndarray], namespace: str = "",
                 topics: tuple[str, ...] = tuple(PER_STEP_SERIES) + (RUN_STATUS.leaf,)):
    """Messages of ``arrays`` (see :func:`synthetic_run`) for :func:`write_bag`: one per sample on
    every per-step topic in ``topics`` (log time = stamp), and a run_status after the last."""
    typestore = graph_typestore()
    stamps = [int(ns) for ns in arrays["stamp_ns"]]
    messages = {}
    for name in topics:
        if name == RUN_STATUS.leaf:
            continue
        ros_type = PER_STEP_SERIES[name][0]
        message_class = typestore.types[ros_type]
        topic = "/clock" if name == "clock" else f"{namespace}/{name}"
        columns = {key[len(name) + 1:]: values for key, values in arrays.items()
                   if key.startswith(name + ".")}
        items = []
        for index, ns in enumerate(stamps):
            values = {field: column[index].item() for field, column in columns.items()}
            if name == "clock":
                message = message_class(clock=_stamp(typestore, ns))
            elif name == "imu":
                message = _imu(typestore, _header(typestore, ns), values)
            else:
                message = message_class(header=_header(typestore, ns), **values)
            items.append((ns, message))
        messages[topic] = (ros_type, items)
    if RUN_STATUS.leaf in topics:
        status = typestore.types[RUN_STATUS.ros_type](
            header=_header(typestore, stamps[-1]), steps=len(stamps),
            reason=0, detail="stopped", sim_time=stamps[-1] * 1e-9)
        messages[f"{namespace}/run_status"] = (RUN_STATUS.ros_type, [(stamps[-1], status)])
    return messages


def write_synthetic_bag(path: Path, arrays: dict[str, np.ndarray] | None = None, **options) -> Path:
    """The synthetic run (or ``arrays``) as a bag at ``path``."""
    return write_bag(path, run_messages(synthetic_run() if arrays is None else arrays, **options))


def write_bag_without_estimator(path: Path) -> Path:
    """The synthetic run as recorded with no estimator running: the recorder has road_estimate
    and slip_reference (it subscribes to every graph topic) but no message on them, because the
    mapping had no theta_hat to map."""
    messages = run_messages(synthetic_run())
    for topic in ("/road_estimate", "/speed_estimate", "/slip_reference"):
        messages[topic] = (messages[topic][0], [])
    return write_bag(path, messages)
