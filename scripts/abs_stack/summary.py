"""Run summary: read a recorded run (rosbag2 MCAP bag) into arrays and compute its metrics.

    python -m abs_stack.summary BAG_DIR --scenario NAME_OR_PATH [--json OUT] [--namespace NS]
                                [--wall-s S]

prints one line (:func:`summary_line`) and, with ``--json``, writes the summary dictionary.
Exit status 2 for a bag that cannot be read or a scenario that cannot be loaded.

ROS-free (rosbags + numpy, no rclpy): the bag embeds every type's ros2msg definition, so no type
needs registering.  Topics are found by the last component of their name, so a graph under a
namespace (``/car1/wheel_state``) reads the same; ``/clock`` is global.

Definitions used by :func:`summarize` (DESIGN.md §2, §6; issue 7):

- braking onset: the first stamp with ``brake_command.pressure_rate > 0`` or true
  ``plant_state.brake_pressure > 0`` (t = 0 in every shipped scenario);
- ``slip_rms_error``: RMS of lambda - lambda_d over the plant_state samples paired by stamp with
  slip_reference, from 0.2 s after the onset, while the true v > 3 m/s;
- ``theta_hat_settling_s``: per road segment (a run of equal true theta in plant_state, in the
  order driven), the time from entering the segment to the first judged sample after which
  |theta_hat - theta| / theta <= 5 % holds at every judged sample of the segment; judged samples
  are those with v > 3 m/s and a road_estimate of the same stamp.  ``None`` when the last judged
  sample is outside the band, or when the segment has no judged sample.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from abs_plant.metrics import LOCK_CHECK_MIN_SPEED_M_S, ideal_stop, stop_metrics
from abs_plant.quarter_car import VehicleParameters
from abs_plant.road import Scenario, load_scenario

NS_PER_S = 1_000_000_000
#: lambda - lambda_d is not judged during the first 0.2 s of braking (the pressure build-up).
SLIP_RMS_SKIP_NS = 200_000_000
#: theta_hat counts as settled within this relative error.
THETA_SETTLING_TOLERANCE = 0.05
#: RunStatus.reason values (abs_msgs/msg/RunStatus.msg) and their names in the summary.
END_REASONS = {0: "stopped", 1: "time_limit", 2: "error"}


class BagError(Exception):
    """A bag that cannot be read, or whose content breaks the graph's rules; the message names
    the bag path."""


def _array(message_field: str, dtype=float):
    """A dataclass field holding one message field per sample."""
    return field(metadata={"message_field": message_field, "dtype": dtype})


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
    brake pressure bar, road theta, friction coefficient mu, travelled distance m."""

    vehicle_speed_m_s: np.ndarray = _array("vehicle_speed")
    omega_rad_s: np.ndarray = _array("omega")
    slip_ratio: np.ndarray = _array("slip_ratio")
    bristle_deflection_m: np.ndarray = _array("bristle_deflection")
    brake_pressure_bar: np.ndarray = _array("brake_pressure")
    theta: np.ndarray = _array("theta")
    friction_coefficient: np.ndarray = _array("friction_coefficient")
    distance_m: np.ndarray = _array("distance")


@dataclass(frozen=True)
class RoadEstimateSeries(Series):
    """``road_estimate``: theta_hat, observer's vehicle speed m/s, valid flag."""

    theta_hat: np.ndarray = _array("theta_hat")
    vehicle_speed_hat_m_s: np.ndarray = _array("vehicle_speed_hat")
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
    detail, sim time at the end (s) and its stamp (ns)."""

    steps: int
    reason: str
    detail: str
    sim_time_s: float
    stamp_ns: int


#: The graph's per-step topics by the last component of their name, with the message type and
#: the series each becomes.  The names and types are abs_graph's and the recorder's (not imported:
#: both need rclpy); tests/test_run_summary.py checks that they agree.
PER_STEP_SERIES = {
    "clock": ("rosgraph_msgs/msg/Clock", Series),
    "wheel_state": ("abs_msgs/msg/WheelState", WheelStateSeries),
    "plant_state": ("abs_msgs/msg/PlantState", PlantStateSeries),
    "road_estimate": ("abs_msgs/msg/RoadEstimate", RoadEstimateSeries),
    "slip_reference": ("abs_msgs/msg/SlipReference", SlipReferenceSeries),
    "brake_command": ("abs_msgs/msg/BrakeCommand", BrakeCommandSeries),
}
RUN_STATUS = ("run_status", "abs_msgs/msg/RunStatus")
_GRAPH_TYPES = {name: ros_type for name, (ros_type, _) in PER_STEP_SERIES.items()} | dict(
    [RUN_STATUS])
#: graph name -> (series attribute, message field, dtype) of every field but the stamp.
_MESSAGE_FIELDS = {name: [(f.name, f.metadata["message_field"], f.metadata["dtype"])
                          for f in fields(series_class) if f.name != "stamp_ns"]
                   for name, (_, series_class) in PER_STEP_SERIES.items()}


@dataclass(frozen=True)
class RunData:
    """A recorded run as arrays, one :class:`Series` per per-step topic (empty when the topic
    is missing from the bag or has no messages).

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
    road_estimate: RoadEstimateSeries
    slip_reference: SlipReferenceSeries
    brake_command: BrakeCommandSeries
    run_end: RunEnd | None
    topics: dict[str, str]
    topic_counts: dict[str, int]


def _graph_topic(graph_name: str, ros_type: str, connections, namespace: str | None,
                 bag_dir: Path) -> str | None:
    """The bag's topic of ``graph_name`` (matched by last name component and namespace)."""
    candidates = set()
    for connection in connections:
        prefix, _, last = connection.topic.rpartition("/")
        if last != graph_name or (namespace is not None and prefix not in (namespace, "")):
            continue
        if connection.msgtype != ros_type:
            raise BagError(f"{bag_dir}: topic {connection.topic} has type {connection.msgtype}, "
                           f"expected {ros_type}")
        candidates.add(connection.topic)
    if len(candidates) > 1:
        raise BagError(f"{bag_dir}: several '{graph_name}' topics "
                       f"({', '.join(sorted(candidates))}); pick one with the namespace argument")
    return candidates.pop() if candidates else None


def _stamp_ns(message) -> int:
    stamp = message.clock if hasattr(message, "clock") else message.header.stamp
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def _without_resends(arrays: dict[str, np.ndarray], topic: str,
                     bag_dir: Path) -> dict[str, np.ndarray]:
    """The columns without re-sent samples: the plant re-publishes the sample it waits on when
    no command comes within ``command_timeout_s`` (the same message again), so a stamp equal
    to the previous one with every value equal is a re-send and is dropped.  Equal stamps with
    other values are not, and raise BagError."""
    stamps = arrays["stamp_ns"]
    repeats = np.flatnonzero(np.diff(stamps) == 0) + 1
    if not repeats.size:
        return arrays
    for column, values in arrays.items():
        now, before = values[repeats], values[repeats - 1]
        same = now == before
        if values.dtype.kind == "f":
            same |= np.isnan(now) & np.isnan(before)
        if not np.all(same):
            index = int(repeats[np.flatnonzero(~same)[0]])
            raise BagError(
                f"{bag_dir}: stamps of {topic} must be unique and increasing, but message "
                f"{index} (stamp {int(stamps[index])} ns) repeats {int(stamps[index - 1])} ns "
                f"with another {column} -- two runs or a looped replay in one bag?")
    keep = np.ones(stamps.size, dtype=bool)
    keep[repeats] = False
    return {column: values[keep] for column, values in arrays.items()}


def _check_increasing(stamps: np.ndarray, topic: str, bag_dir: Path):
    """Stamps without re-sends (:func:`_without_resends`) must increase."""
    bad = np.flatnonzero(np.diff(stamps) < 0)
    if bad.size:
        index = int(bad[0]) + 1
        raise BagError(
            f"{bag_dir}: stamps of {topic} must be unique and increasing, but message {index} "
            f"(stamp {int(stamps[index])} ns) goes back from {int(stamps[index - 1])} ns -- two "
            "runs or a looped replay in one bag?")


def read_run(bag_dir: str | Path, namespace: str | None = None) -> RunData:
    """Read a rosbag2 directory recorded from the graph.

    Args:
        bag_dir: the bag directory (metadata.yaml + .mcap).
        namespace: namespace of the graph's topics (``"/car1"``), needed only when the bag holds
            the same topic under several namespaces; ``/clock`` is always global.
    Returns:
        :class:`RunData`.
    Raises:
        BagError: missing path, not a directory, no metadata.yaml, unreadable or truncated bag,
            a graph topic of the wrong type, ambiguous topics, or per-step stamps that go
            backwards or repeat with other values.  The message names the path.  (A repeat
            with equal values is the plant re-sending a sample and is dropped; ``topic_counts``
            still counts it.)
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.exists():
        raise BagError(f"{bag_dir}: no such bag directory")
    if not bag_dir.is_dir():
        raise BagError(f"{bag_dir}: not a bag directory (a rosbag2 bag is a directory with "
                       "metadata.yaml and an .mcap file)")
    if not (bag_dir / "metadata.yaml").is_file():
        raise BagError(f"{bag_dir}: not a rosbag2 bag: metadata.yaml is missing")
    if namespace is not None:
        namespace = "/" + namespace.strip("/") if namespace.strip("/") else ""
    topics, messages, counts = _decoded_messages(bag_dir, namespace)
    series = {}
    for name, (_, series_class) in PER_STEP_SERIES.items():
        decoded = messages[name]
        arrays = {"stamp_ns": np.array([_stamp_ns(m) for m in decoded], dtype=np.int64)}
        for column, message_field, dtype in _MESSAGE_FIELDS[name]:
            arrays[column] = np.array([getattr(m, message_field) for m in decoded], dtype=dtype)
        arrays = _without_resends(arrays, topics[name], bag_dir)
        _check_increasing(arrays["stamp_ns"], topics[name], bag_dir)
        series[name] = series_class(**arrays)
    run_end = None
    if messages[RUN_STATUS[0]]:
        last = messages[RUN_STATUS[0]][-1]
        run_end = RunEnd(steps=int(last.steps),
                         reason=END_REASONS.get(int(last.reason), f"reason {last.reason}"),
                         detail=str(last.detail), sim_time_s=float(last.sim_time),
                         stamp_ns=_stamp_ns(last))
    return RunData(bag_dir=bag_dir, run_end=run_end,
                   topics={name: topic for name, topic in topics.items() if topic is not None},
                   topic_counts=counts, **series)


def _decoded_messages(bag_dir: Path, namespace: str | None):
    """The bag's graph topics decoded, in log-time order.

    Returns:
        (topics, messages, counts): graph name -> topic in the bag (None if missing); graph
        name -> decoded messages; every topic in the bag -> number of messages.
    """
    try:
        with AnyReader([bag_dir]) as reader:
            topics = {name: _graph_topic(name, ros_type, reader.connections, namespace, bag_dir)
                      for name, ros_type in _GRAPH_TYPES.items()}
            graph_name_of = {topic: name for name, topic in topics.items() if topic is not None}
            messages = {name: [] for name in topics}
            counts = {connection.topic: 0 for connection in reader.connections}
            listed = dict.fromkeys(counts, 0)
            for connection in reader.connections:
                listed[connection.topic] += connection.msgcount
            for connection, _, raw in reader.messages():
                counts[connection.topic] += 1
                name = graph_name_of.get(connection.topic)
                if name is not None:
                    messages[name].append(reader.deserialize(raw, connection.msgtype))
    except BagError:
        raise
    except Exception as error:
        # rosbags passes its decoders' errors (zstd, struct, mcap records) through unwrapped;
        # any of them means the bag is damaged or not a bag.
        raise BagError(f"{bag_dir}: cannot read the bag ({type(error).__name__}: {error}); "
                       "truncated, damaged or not a rosbag2 bag?") from error
    differ = {topic: (counts[topic], n) for topic, n in listed.items() if counts[topic] != n}
    if differ:
        raise BagError(f"{bag_dir}: the .mcap holds other message counts than metadata.yaml "
                       f"lists (topic: (read, listed)) {differ}; damaged bag?")
    return topics, messages, counts


def paired_indices(stamps_a: np.ndarray, stamps_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices (ia, ib) of the samples of two series with equal stamps, in stamp order."""
    _, index_a, index_b = np.intersect1d(stamps_a, stamps_b, assume_unique=True,
                                         return_indices=True)
    return index_a, index_b


def braking_onset_ns(run: RunData) -> int | None:
    """First stamp (ns) with a positive commanded pressure rate or a positive true brake
    pressure; None if the run never brakes."""
    candidates = [series.stamp_ns[np.flatnonzero(values > 0.0)[:1]]
                  for series, values in ((run.brake_command, run.brake_command.pressure_rate_bar_s),
                                         (run.plant_state, run.plant_state.brake_pressure_bar))]
    onsets = np.concatenate(candidates)
    return int(onsets.min()) if onsets.size else None


def slip_tracking_error(run: RunData) -> tuple[float | None, int]:
    """RMS of lambda - lambda_d (module docstring) and the number of samples it covers; the RMS
    is None when no sample qualifies (no slip_reference, no braking, or too short a run)."""
    onset = braking_onset_ns(run)
    truth, reference = run.plant_state, run.slip_reference
    index_truth, index_reference = paired_indices(truth.stamp_ns, reference.stamp_ns)
    if onset is None or index_truth.size == 0:
        return None, 0
    judged = ((truth.stamp_ns[index_truth] >= onset + SLIP_RMS_SKIP_NS)
              & (truth.vehicle_speed_m_s[index_truth] > LOCK_CHECK_MIN_SPEED_M_S))
    error = (truth.slip_ratio[index_truth[judged]]
             - reference.slip_ratio[index_reference[judged]])
    if error.size == 0:
        return None, 0
    return float(np.sqrt(np.mean(error ** 2))), int(error.size)


def theta_settling(run: RunData) -> list[dict]:
    """Road segments driven (runs of equal true theta) with the estimator's settling time.

    Returns:
        one dict per segment, in the order driven: ``theta``, ``entered_s`` (time of its first
        sample, s), ``entered_distance_m`` and ``settling_s`` (s after entering; see the module
        docstring; None if it never settles or nothing is judged).
    """
    truth, estimate = run.plant_state, run.road_estimate
    if len(truth) == 0:
        return []
    theta_hat = np.full(len(truth), np.nan)
    index_truth, index_estimate = paired_indices(truth.stamp_ns, estimate.stamp_ns)
    theta_hat[index_truth] = estimate.theta_hat[index_estimate]
    within = np.abs(theta_hat - truth.theta) <= THETA_SETTLING_TOLERANCE * truth.theta
    judged = ~np.isnan(theta_hat) & (truth.vehicle_speed_m_s > LOCK_CHECK_MIN_SPEED_M_S)
    starts = np.concatenate(([0], np.flatnonzero(np.diff(truth.theta) != 0.0) + 1))
    ends = np.append(starts[1:], len(truth))
    segments = []
    for start, end in zip(starts, ends):
        judged_here = start + np.flatnonzero(judged[start:end])
        outside = judged_here[~within[judged_here]]
        settled_from = None
        if judged_here.size and (outside.size == 0 or outside[-1] != judged_here[-1]):
            settled_from = judged_here[0] if outside.size == 0 else \
                judged_here[np.searchsorted(judged_here, outside[-1]) + 1]
        segments.append({
            "theta": float(truth.theta[start]),
            "entered_s": float(truth.time_s[start]),
            "entered_distance_m": float(truth.distance_m[start]),
            "settling_s": None if settled_from is None else
            float((truth.stamp_ns[settled_from] - truth.stamp_ns[start]) / NS_PER_S),
        })
    return segments


def _check_scenario(run: RunData, scenario: Scenario):
    """The recorded road must be the scenario's (else its ideal stop means nothing)."""
    recorded = set(np.unique(run.plant_state.theta).tolist())
    expected = {segment.theta for segment in scenario.road}
    if not recorded <= expected:
        raise ValueError(f"{run.bag_dir}: the recorded road theta {sorted(recorded)} is not that "
                         f"of scenario '{scenario.name}' {sorted(expected)}")
    truth = run.plant_state
    if len(truth) and truth.stamp_ns[0] == 0 and not math.isclose(
            truth.vehicle_speed_m_s[0], scenario.initial_speed_m_s, rel_tol=1e-9):
        raise ValueError(f"{run.bag_dir}: the recorded v0 {truth.vehicle_speed_m_s[0]} m/s is "
                         f"not that of scenario '{scenario.name}' "
                         f"({scenario.initial_speed_m_s} m/s)")


def summarize(run: RunData, scenario: Scenario, wall_s: float | None = None,
              params: VehicleParameters | None = None) -> dict:
    """Metrics of a recorded run (DESIGN.md §2; definitions in the module docstring).

    Args:
        run: from :func:`read_run`.
        scenario: the scenario the run drove (its road gives the closed-form ideal stop).
        wall_s: wall time of the run, s, if known (gives ``steps_per_s``).
        params: vehicle parameters of the run (default: the pinned ones).
    Returns:
        a JSON-ready dict: ``scenario``; ``stop_time_s``, ``stop_distance_m``, ``locked_time_s``
        (s with lambda > 0.99 while v > 3 m/s), from plant_state, None without it;
        ``ideal_stop_time_s``, ``ideal_stop_distance_m``, ``stop_distance_ratio`` (actual /
        ideal); ``braking_onset_s``; ``slip_rms_error`` and ``slip_rms_samples``;
        ``theta_hat_final`` and ``theta_hat_final_valid`` (last road_estimate);
        ``theta_hat_settling_s`` (list, one per entry of ``road_segments``, see
        :func:`theta_settling`); ``steps`` (run_status, else the plant_state count),
        ``end_reason`` (stopped, time_limit, error; None without run_status), ``end_detail``,
        ``wall_s``, ``steps_per_s``; ``topic_counts`` (every topic in the bag) and
        ``topics_not_matching_steps`` (per-step graph topics whose count is not ``steps``: the
        bag's topic name, or the graph name of a topic missing from the bag).
    Raises:
        ValueError: the recorded road (theta, v0) is not the scenario's.
    """
    _check_scenario(run, scenario)
    truth = run.plant_state
    ideal = ideal_stop(scenario, params)
    stop = (stop_metrics(truth.time_s, truth.vehicle_speed_m_s, truth.slip_ratio, truth.distance_m)
            if len(truth) else None)
    onset = braking_onset_ns(run)
    slip_rms, slip_samples = slip_tracking_error(run)
    segments = theta_settling(run)
    estimate = run.road_estimate
    steps = run.run_end.steps if run.run_end is not None else len(truth)
    return {
        "scenario": scenario.name,
        "bag": str(run.bag_dir),
        "stop_time_s": stop.stop_time_s if stop else None,
        "stop_distance_m": stop.stop_distance_m if stop else None,
        "locked_time_s": stop.locked_time_s if stop else None,
        "ideal_stop_time_s": ideal.stop_time_s,
        "ideal_stop_distance_m": ideal.stop_distance_m,
        "stop_distance_ratio": stop.stop_distance_m / ideal.stop_distance_m if stop else None,
        "braking_onset_s": None if onset is None else onset / NS_PER_S,
        "slip_rms_error": slip_rms,
        "slip_rms_samples": slip_samples,
        "theta_hat_final": float(estimate.theta_hat[-1]) if len(estimate) else None,
        "theta_hat_final_valid": bool(estimate.valid[-1]) if len(estimate) else None,
        "theta_hat_settling_s": [segment["settling_s"] for segment in segments],
        "road_segments": segments,
        "steps": steps,
        "end_reason": run.run_end.reason if run.run_end else None,
        "end_detail": run.run_end.detail if run.run_end else "no run_status in the bag",
        "wall_s": wall_s,
        "steps_per_s": steps / wall_s if wall_s else None,
        "topic_counts": dict(run.topic_counts),
        "topics_not_matching_steps": sorted(
            run.topics.get(name, name) for name in PER_STEP_SERIES
            if len(getattr(run, name)) != steps),
    }


def _json_ready(value):
    """NaN and inf -> None (JSON has neither), numpy scalars -> Python, recursively."""
    if isinstance(value, dict):
        return {str(key): _json_ready(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(item) for item in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def summary_json(summary: dict) -> str:
    """The summary as JSON text: sorted keys, floats as they are, NaN/inf as null."""
    return json.dumps(_json_ready(summary), sort_keys=True, indent=2, allow_nan=False) + "\n"


def write_summary(run_dir: str | Path, summary: dict) -> Path:
    """Write ``run_dir/summary.json`` (see :func:`summary_json`); returns its path."""
    path = Path(run_dir) / "summary.json"
    path.write_text(summary_json(summary))
    return path


def _number(value, spec: str, unit: str = "") -> str:
    return "n/a" if value is None else f"{value:{spec}}{unit}"


def summary_line(summary: dict) -> str:
    """One human line, e.g. ``dry: stopped in 1.43 s / 26.9 m (ideal 24.6 m, 1.09x), slip RMS
    0.004, locked 0.00 s, theta_hat 0.425, 1426 steps, 1850 steps/s``."""
    verb = {"stopped": "stopped in", "time_limit": "time limit after",
            "error": "aborted after"}.get(summary["end_reason"], "ended after")
    ratio = summary["stop_distance_ratio"]
    line = (f"{summary['scenario']}: {verb} {_number(summary['stop_time_s'], '.2f', ' s')} / "
            f"{_number(summary['stop_distance_m'], '.1f', ' m')} "
            f"(ideal {summary['ideal_stop_distance_m']:.1f} m"
            f"{'' if ratio is None else f', {ratio:.2f}x'}), "
            f"slip RMS {_number(summary['slip_rms_error'], '.3f')}, "
            f"locked {_number(summary['locked_time_s'], '.2f', ' s')}, "
            f"theta_hat {_number(summary['theta_hat_final'], '.3f')}, {summary['steps']} steps")
    if summary["steps_per_s"] is not None:
        line += f", {summary['steps_per_s']:.0f} steps/s"
    if summary["end_reason"] == "error":
        line += f" ({summary['end_detail']})"
    return line


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Summarise a recorded ABS run (one line).")
    parser.add_argument("bag", help="rosbag2 directory of the run")
    parser.add_argument("--scenario", required=True,
                        help="shipped scenario name or scenario .yaml path the run drove")
    parser.add_argument("--json", default=None, help="also write the summary to this JSON file")
    parser.add_argument("--namespace", default=None, help="namespace of the graph's topics")
    parser.add_argument("--wall-s", type=float, default=None,
                        help="wall time of the run, s (gives steps/s)")
    args = parser.parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
        summary = summarize(read_run(args.bag, args.namespace), scenario, args.wall_s)
    except (BagError, ValueError) as error:  # ScenarioError is a ValueError
        print(f"summary: {error}", file=sys.stderr)
        return 2
    if args.json:
        Path(args.json).write_text(summary_json(summary))
    print(summary_line(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
