"""The graph's control loop in one process, without ROS: same cores, same order, same numbers.

Per sample k the lockstep graph does (docs/design.md §6; the node callbacks named in brackets):

    plant:      sample k, publish wheel_state (omega_k, P_k, v_k), imu (a_x,k)
                                                                           [PlantRun.sample]
    estimator:  EstimationStage.on_wheel_state(t_k, omega_k, P_k), .on_imu(t_k, a_x,k) ->
                the observer's or the fusion's estimate, dt = (t_k - t_{k-1})*1e-9 (0 at k = 0)
                -> speed_estimate, road_estimate                  [EstimatorNode.on_wheel_state]
    mapping:    SlipReferenceStage.on_wheel_state(t_k, omega_k), then
                .on_road_estimate(t_k, theta_hat_k, valid_k) -> lambda_d,k     [MappingNode]
    controller: BrakeCommandStage.on_wheel_state(t_k, omega_k, P_k, v_k), then, given one,
                .on_speed_estimate(t_k, v_hat_k), then
                .on_slip_reference(t_k, lambda_d,k) -> u_k (its own dt from the stamps)
                                                       [ControllerShell; controller_step]
    plant:      PlantRun.advance(u_k), unless sample k ended the run          [PlantNode.apply]

This module calls those cores in that order with the parameter values the graph's nodes get
(:func:`graph_parameters` builds them with run_stack's own :func:`run_parameters`), so a run here
reproduces a ``run_stack.sh`` run's recorded values; ``tests/test_bench_one_process.py`` checks
it against a real graph run.  The wall-clock wait of the controller's lockstep pairing never
decides anything here: every reference is there when its wheel state is answered.

Results come back as :class:`abs_stack.runs.data.RunData`, the type ``read_run`` makes of a
bag, so :func:`abs_stack.runs.metrics.summarize` gives the graph's metrics with the graph's
definitions.
The baselines (locked wheel, the full-state oracle) run through
:func:`abs_plant.simulation.simulate` and are converted the same way (:func:`trajectory_run`).

No rclpy import.  Every core comes from its package's builder, which its node uses too
(``abs_plant.simulation.build_plant_run``,
``abs_estimator.estimation_stage.build_estimation_stage``,
``abs_mapping.slip_reference.build_reference_stage``, ``abs_controller.laws.build_command_stage``).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from abs_controller.command_stage import (BrakeCommandOutput, BrakeCommandStage,
                                          SpeedEstimateSample)
from abs_controller.laws import build_command_stage
from abs_estimator.estimation_stage import build_estimation_stage
from abs_graph.timebase import NS_PER_S
from abs_mapping.slip_reference import build_reference_stage
from abs_plant.oracle import FullStateSlipTracker
from abs_plant.quarter_car import VehicleParameters
from abs_plant.road import Scenario
from abs_plant.sensors import linear_acceleration_covariance
from abs_plant.simulation import Trajectory, build_plant_run, simulate
from abs_stack.parameter_file import flatten_parameters, run_parameters
from abs_stack.runs.data import (BrakeCommandSeries, ImuSeries, PlantStateSeries,
                                 RoadEstimateSeries, RunData, RunEnd, Series, SlipReferenceSeries,
                                 SpeedEstimateSeries, WheelStateSeries, paired_indices)


# --- parameters ---------------------------------------------------------------------------------
def graph_parameters(user: dict | None = None) -> dict[str, dict]:
    """Flat parameter values of each node of a run_stack.sh run.

    Args:
        user: what a ``--ros-args-file`` holds, as {node name or "/**": {parameter: value}}
            (nested or dotted names; the ``ros__parameters`` level left out).

    Returns:
        {"plant" | "estimator" | "mapping" | "controller": {parameter name: value}}: the
        shipped defaults, run_stack's wiring, then ``user``, exactly as run_stack.sh writes
        DIR/params.yaml (the plant's ``scenario`` is not used here: the scenario is passed in).

    Raises:
        abs_stack.parameter_file.UsageError: ``user`` names a parameter no node has.
    """
    # A copy of the cached values: callers own what they get.
    return copy.deepcopy(_graph_parameters(json.dumps(user or {}, sort_keys=True)))


@lru_cache(maxsize=64)
def _graph_parameters(user_json: str) -> dict[str, dict]:
    """:func:`graph_parameters` for ``user`` as JSON.  Cached: run_parameters reads five YAML
    files (20-25 ms; a cached call takes 0.1 ms), and a sweep asks once per scenario.
    """
    nested = {node: _nest(values) for node, values in json.loads(user_json).items()}
    sections = run_parameters(Path("scenario.yaml"), nested)
    return {node: flatten_parameters(sections[node]["ros__parameters"])
            for node in ("plant", "estimator", "mapping", "controller")}


def _nest(values: dict) -> dict:
    """{"dafc.boundary_layer": x} -> {"dafc": {"boundary_layer": x}} (run_parameters merges
    nested mappings).
    """
    nested: dict = {}
    for name, value in values.items():
        if isinstance(value, dict):
            value = _nest(value)
        *path, last = str(name).split(".")
        target = nested
        for part in path:
            target = target.setdefault(part, {})
        if isinstance(value, dict) and isinstance(target.get(last), dict):
            target[last].update(value)
        else:
            target[last] = value
    return nested


# --- the loop -----------------------------------------------------------------------------------
@dataclass
class _Columns:
    """Per-sample values appended by the loop (what each topic carried)."""

    wheel: list
    truth: list
    imu: list
    estimate: list
    speed_estimate: list
    reference: list
    command: list


def run_stack_loop(scenario: Scenario, user: dict | None = None,
                   fixed_slip_ratio: float | None = None) -> RunData:
    """One braking run of the graph's cores in one process (see the module docstring).

    Args:
        scenario: the road, v0 and sensors (the plant's ``scenario`` parameter is ignored).
        user: parameter overrides, as for :func:`graph_parameters`.
        fixed_slip_ratio: None for the stack (estimator -> mapping -> controller); a slip ratio
            to replace the estimator and the mapping by that constant reference (the fixed-slip
            baselines: the controller node's law tracks it; no road_estimate is produced).

    Returns:
        the run as :class:`RunData` (``bag_dir`` is ``Path("<one-process>")``).
    """
    values = graph_parameters(user)
    plant = build_plant_run(scenario, values["plant"])
    controller = build_command_stage(values["controller"])
    # The estimator runs in the fixed-slip baselines too: a car without a speed sensor needs
    # its speed estimate.
    estimator = build_estimation_stage(values["estimator"])
    mapping = build_reference_stage(values["mapping"]) if fixed_slip_ratio is None else None
    columns = _Columns([], [], [], [], [], [], [])
    # The lockstep waits are wall time; a constant clock never lets them run out.
    now_s = 0.0
    while True:
        sample = plant.sample()
        stamp, measured, state = sample.time_ns, sample.measurement, sample.state
        columns.wheel.append((stamp, measured.omega_rad_s, measured.brake_pressure_bar,
                              measured.vehicle_speed_m_s))
        columns.truth.append((stamp, state.vehicle_speed_m_s, state.omega_rad_s,
                              sample.slip_ratio, state.bristle_deflection_m,
                              state.brake_pressure_bar, sample.theta,
                              sample.friction_coefficient, state.distance_m))
        variance = linear_acceleration_covariance(measured)[0]
        columns.imu.append((stamp, measured.longitudinal_acceleration_m_s2, variance))
        estimates = estimator.on_wheel_state(stamp, measured.omega_rad_s,
                                             measured.brake_pressure_bar, now_s)
        estimates += estimator.on_imu(stamp, measured.longitudinal_acceleration_m_s2, variance,
                                      now_s)
        estimate = _only(estimates, stamp, "road_estimate")
        columns.speed_estimate.append((stamp, estimate.vehicle_speed_hat_m_s,
                                       estimate.vehicle_speed_std_m_s, estimate.slip_scale,
                                       estimate.speed_valid))
        if fixed_slip_ratio is None:
            columns.estimate.append((stamp, estimate.theta_hat, estimate.vehicle_speed_hat_m_s,
                                     estimate.valid))
            references = mapping.on_wheel_state(stamp, measured.omega_rad_s)
            references += mapping.on_road_estimate(stamp, estimate.theta_hat, estimate.valid)
            reference = _only(references, stamp, "slip_reference").slip_ratio
        else:
            reference = fixed_slip_ratio
        columns.reference.append((stamp, float(reference)))
        speed_estimate = SpeedEstimateSample(estimate.vehicle_speed_hat_m_s,
                                             estimate.slip_scale, estimate.speed_valid)
        commands = controller_step(controller, stamp, measured, float(reference), now_s,
                                   speed_estimate)
        command = _only(commands, stamp, "brake_command").pressure_rate_bar_s
        columns.command.append((stamp, command))
        if sample.end_reason is not None:
            break
        plant.advance(command)
    return _run_data(columns, sample)


def controller_step(controller: BrakeCommandStage, stamp_ns: int, measured, slip_reference: float,
                    now_s: float, speed_estimate: SpeedEstimateSample | None = None
                    ) -> list[BrakeCommandOutput]:
    """The controller node's callbacks for one sample, in the graph's order: the wheel_state,
    the speed_estimate of the stamp (the estimator publishes it before the mapping publishes
    the slip_reference), the slip_reference.

    Args:
        controller: the controller's core (``build_command_stage``).
        stamp_ns: the sample's stamp, integer ns.
        measured: the plant's measurement (``omega_rad_s``, ``brake_pressure_bar``,
            ``vehicle_speed_m_s``: what wheel_state carries).
        slip_reference: lambda_d of the stamp.
        now_s: the wall clock of the lockstep wait, s.
        speed_estimate: the estimator's speed_estimate of the stamp, or None where the loop has
            none (then the controller must be built with expected_speed_estimate_publishers 0).

    Returns:
        the commands now due (one, stamped ``stamp_ns``, in lockstep).
    """
    commands = controller.on_wheel_state(stamp_ns, measured.omega_rad_s,
                                         measured.brake_pressure_bar, measured.vehicle_speed_m_s,
                                         now_s)
    if speed_estimate is not None:
        commands += controller.on_speed_estimate(stamp_ns, speed_estimate, now_s)
    return commands + controller.on_slip_reference(stamp_ns, slip_reference, now_s)


def _only(outputs, stamp_ns: int, topic: str):
    """The one output of this stamp (every input gets exactly one; anything else is a bug)."""
    if len(outputs) != 1 or outputs[0].stamp_ns != stamp_ns:
        raise AssertionError(f"expected one {topic} stamped {stamp_ns} ns, got "
                             f"{[(o.stamp_ns, o) for o in outputs]}")
    return outputs[0]


def _series(series_class, rows: list[tuple]):
    """A summary Series from rows (stamp_ns, field, ...) in the dataclass's field order, with the
    dtypes read_run gives (the fields' metadata).
    """
    fields = dataclasses.fields(series_class)
    columns = list(zip(*rows)) if rows else [()] * len(fields)
    return series_class(**{
        f.name: np.array(column, dtype=np.int64 if f.name == "stamp_ns" else f.metadata["dtype"])
        for f, column in zip(fields, columns)})


def _run_data(columns: _Columns, last_sample) -> RunData:
    steps = last_sample.step_index + 1
    series = {
        "clock": Series(stamp_ns=np.array([row[0] for row in columns.wheel], dtype=np.int64)),
        "wheel_state": _series(WheelStateSeries, columns.wheel),
        "plant_state": _series(PlantStateSeries, columns.truth),
        # A run that carried no imu (the baselines through simulate) has none, as an old bag.
        "imu": _series(ImuSeries, columns.imu) if columns.imu else None,
        "road_estimate": _series(RoadEstimateSeries, columns.estimate),
        "speed_estimate": _series(SpeedEstimateSeries, columns.speed_estimate),
        "slip_reference": _series(SlipReferenceSeries, columns.reference),
        "brake_command": _series(BrakeCommandSeries, columns.command),
    }
    topics = {name: ("/clock" if name == "clock" else f"/{name}") for name, s in series.items()
              if s is not None and len(s)}
    # The plant's end reasons ("stopped", "time_limit") are RunStatus's names in the summary.
    run_end = RunEnd(steps=steps, reason=last_sample.end_reason,
                     detail=last_sample.end_reason, sim_time_s=last_sample.time_ns / NS_PER_S,
                     stamp_ns=last_sample.time_ns)
    return RunData(bag_dir=Path("<one-process>"), run_end=run_end, topics=topics,
                   topic_counts={topic: len(series[name]) for name, topic in topics.items()},
                   **series)


# --- baselines through abs_plant.simulation -----------------------------------------------------
def trajectory_run(trajectory: Trajectory, period_ns: int,
                   slip_reference: np.ndarray | None = None) -> RunData:
    """A :func:`abs_plant.simulation.simulate` trajectory as :class:`RunData`.

    Args:
        trajectory: the run.
        period_ns: its sample period, integer ns.
        slip_reference: the slip ratio the controller aimed for at each sample, shape
            (steps,), or None (no slip_reference series: no slip RMS error).
    """
    t = trajectory
    stamps = np.arange(t.steps, dtype=np.int64) * period_ns
    columns = _Columns(
        wheel=list(zip(stamps, t.measured_omega_rad_s, t.brake_pressure_bar,
                       t.measured_vehicle_speed_m_s)),
        truth=list(zip(stamps, t.vehicle_speed_m_s, t.omega_rad_s, t.slip_ratio,
                       t.bristle_deflection_m, t.brake_pressure_bar, t.theta,
                       t.friction_coefficient, t.distance_m)),
        imu=[], estimate=[], speed_estimate=[],
        reference=[] if slip_reference is None else list(zip(stamps, slip_reference)),
        command=list(zip(stamps, t.pressure_rate_bar_s)))
    last = _LastSample(step_index=t.steps - 1, time_ns=int(stamps[-1]), end_reason=t.stop_reason)
    return _run_data(columns, last)


@dataclass(frozen=True)
class _LastSample:
    step_index: int
    time_ns: int
    end_reason: str


def oracle_run(scenario: Scenario, params: VehicleParameters | None = None,
               constant_slip_ratio: float | None = None, period_ns: int = 1_000_000) -> RunData:
    """The full-state oracle (:class:`abs_plant.oracle.FullStateSlipTracker`): true
    lambda*(theta, v), or a constant slip, tracked with full state under the actuator limits;
    its slip_reference series is what it aimed for.
    """
    tracker = FullStateSlipTracker(scenario, params, slip_reference=constant_slip_ratio,
                                   period_s=period_ns * 1e-9)
    trajectory = simulate(scenario, tracker, params, period_s=period_ns * 1e-9)
    if constant_slip_ratio is None:
        target = np.array([tracker.table(theta, v) for theta, v in
                           zip(trajectory.theta, trajectory.vehicle_speed_m_s)])
    else:
        target = np.full(trajectory.steps, float(constant_slip_ratio))
    return trajectory_run(trajectory, period_ns, target)


# --- agreement with a recorded graph run --------------------------------------------------------
#: The per-step topics compared by :func:`compare_runs` (clock carries only stamps).
COMPARED_TOPICS = ("wheel_state", "plant_state", "imu", "road_estimate", "speed_estimate",
                   "slip_reference", "brake_command")


def compare_runs(first: RunData, second: RunData) -> dict:
    """How far two runs of the same scenario are apart, topic by topic and field by field.

    Returns:
        a JSON-ready dict: ``identical`` (every compared topic has the same stamps and
        bit-equal values; NaN equals NaN: no speed sensor, no accelerometer), ``steps``
        ([first, second]), ``stamps_equal`` (per topic) and ``max_relative_difference`` per
        ``topic.field``: max |a - b| over the samples both runs have, divided by max |a| of
        the first (0 for equal arrays, inf where only one is NaN; a field missing from one
        run, or with other stamps, compares over the common stamps).  An optional series
        (imu) that neither run has is not compared; one that only one run has differs.
    """
    report = {"steps": [first.run_end.steps if first.run_end else None,
                        second.run_end.steps if second.run_end else None],
              "stamps_equal": {}, "max_relative_difference": {}}
    identical = True
    for topic in COMPARED_TOPICS:
        a, b = getattr(first, topic), getattr(second, topic)
        if a is None and b is None:
            continue
        if a is None or b is None:
            report["stamps_equal"][topic] = False
            identical = False
            continue
        same_stamps = (a.stamp_ns.shape == b.stamp_ns.shape
                       and np.array_equal(a.stamp_ns, b.stamp_ns))
        report["stamps_equal"][topic] = bool(same_stamps)
        identical &= same_stamps
        index_a, index_b = paired_indices(a.stamp_ns, b.stamp_ns)
        for field in dataclasses.fields(a):
            if field.name == "stamp_ns":
                continue
            x = getattr(a, field.name)[index_a].astype(float)
            y = getattr(b, field.name)[index_b].astype(float)
            identical &= same_stamps and bool(np.array_equal(x, y, equal_nan=True))
            both = ~np.isnan(x) & ~np.isnan(y)
            scale = float(np.max(np.abs(x[both]), initial=0.0))
            difference = (math.inf if np.any(np.isnan(x) != np.isnan(y)) else
                          float(np.max(np.abs(x[both] - y[both]), initial=0.0)))
            report["max_relative_difference"][f"{topic}.{field.name}"] = (
                0.0 if difference == 0.0 else difference / scale if scale > 0.0 else float("inf"))
    report["identical"] = bool(identical)
    return report
