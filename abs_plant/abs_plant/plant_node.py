"""ROS 2 shell of the quarter-car plant: the sim clock master of the graph (docs/design.md §6).

Publishes ``/clock``, ``wheel_state``, ``imu`` and ``plant_state`` stamped t_k = k*T_s (exact
integer nanoseconds) and subscribes ``brake_command``.

``imu`` (sensor_msgs/Imu, REP 145) is the car's longitudinal accelerometer, one message per step
with wheel_state's stamp, published right after wheel_state (before /clock and plant_state),
frame_id ``base_link`` (x forward): ``linear_acceleration.x`` = a_x in m/s^2 (negative while
braking), y = z = 0, ``linear_acceleration_covariance`` diagonal = the noise variance (all zeros
for a noise-free accelerometer: exact); orientation and angular velocity are not measured
(values 0, covariance[0] = -1).  A scenario without an accelerometer publishes
``linear_acceleration.x`` = NaN, y = z = 0 and ``linear_acceleration_covariance[0]`` = -1 (no
data), so every reader knows per sample what it has.

Lockstep (default): before the first step the node waits until the expected subscribers of its
topics and the expected command publishers are matched; after publishing t_k it waits for the
``brake_command`` stamped t_k, then integrates to t_k + T_s and publishes the next sample from the
command's callback.  No command within ``command_timeout_s`` (wall time): t_k is re-sent up to
``command_resends`` times, then the run ends with an error naming the silent topic.
Free-running: steps on a wall timer at ``real_time_factor``, holding the latest command.
Every timer (start, watchdog and re-send, free-running step) runs on a steady clock
(``abs_graph.gating.steady_clock``), so ``use_sim_time:=true`` changes nothing: the plant's sim
time is the ``/clock`` it publishes itself, which starts only after the start-up wait.

The run ends at the first sample with v <= ``stop_speed_m_s`` or t_k >= ``time_limit_s``: the node
publishes its last ``/diagnostics`` (its counters, every ``diagnostics_period_s`` of sim time
before) and one ``run_status``, and exits 0 (1 after an error, 2 for a bad scenario or
parameter).  ``ros2 param set`` changes only the TUNABLE_PARAMETERS; the rest is read-only.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu

from abs_graph import stamps, topology
from abs_graph.diagnostics import DIAGNOSTICS_PARAMETERS, DiagnosticsPublisher
from abs_graph.gating import steady_clock
from abs_graph.notices import NoticeCounter
from abs_graph.parameters import ParameterTuner, declare_parameters, table_defaults
from abs_graph.qos import graph_qos
from abs_graph.spin import EXIT_OK, LOST_PEER_ACK_TIMEOUT_S, run_node
from abs_graph.wire import codec_for, subscribe_samples
from abs_msgs.msg import BrakeCommand, PlantState, RunStatus, WheelState
from abs_plant.quarter_car import VEHICLE_PARAMETERS, VehicleParameters
from abs_plant.road import ScenarioError, load_scenario
from abs_plant.sensors import UNKNOWN_COVARIANCE, WheelMeasurement, linear_acceleration_covariance
from abs_plant.simulation import build_plant_run

_VEHICLE_DEFAULTS = VehicleParameters()

RUN_PARAMETERS = [
    ("scenario", "dry", "shipped scenario name (dry, wet, snow, ice, dry_to_ice, ice_to_dry; "
     "each also as <name>_field: the field vehicle) or path to a scenario .yaml file (its "
     "vehicle block overrides the vehicle parameters below)", None),
    ("period_s", 0.001, "control period T_s, s (an integer number of nanoseconds)", (1e-5, 0.1)),
    ("substeps", 10, "integration sub-steps per control period", (1, 1000)),
    ("stop_speed_m_s", 0.5, "the run ends at the first sample with v <= this, m/s", (0.0, 10.0)),
    ("time_limit_s", 60.0, "sim-time limit of a run, s", (0.001, 3600.0)),
    ("mode", "lockstep", "lockstep (wait for the command of every sample) or free_running "
     "(step on a wall timer, holding the latest command)", None),
    ("real_time_factor", 1.0, "free-running mode: sim seconds per wall second", (0.01, 100.0)),
    ("command_timeout_s", 1.5, "lockstep: wall time to wait for the brake_command of a sample "
     "before re-sending it, s", (0.01, 600.0)),
    ("command_resends", 3, "lockstep: re-sends of a sample before the run ends with an error",
     (0, 100)),
    ("start_timeout_s", 30.0, "wall time to wait for the expected subscribers and publishers "
     "before the first step, s", (0.1, 600.0)),
    ("expected_wheel_state_subscribers", 3, "matched wheel_state subscribers to wait for before "
     "the first step (estimator, mapping, controller; +1 with a recorder)", (0, 100)),
    ("expected_imu_subscribers", 0, "matched imu subscribers to wait for before the first step "
     "(run_stack: the estimator and the recorder)", (0, 100)),
    ("expected_plant_state_subscribers", 0, "matched plant_state subscribers to wait for (the "
     "recorder subscribes plant_state last, so this also waits for the recorder)", (0, 100)),
    ("expected_clock_subscribers", 0, "matched /clock subscribers to wait for", (0, 100)),
    ("expected_run_status_subscribers", 0, "matched run_status subscribers to wait for",
     (0, 100)),
    ("expected_command_publishers", 1, "matched brake_command publishers to wait for", (0, 100)),
    ("timing_file", "", "JSON file the plant writes at the end of a run: steps and stepping "
     "wall time, s (kept out of the bag, whose values hold no wall time); empty: none", None),
    *DIAGNOSTICS_PARAMETERS,
]

#: What a running plant takes from ``ros2 param set`` (the rest is read-only: the scenario, the
#: period, the model and the start-up shape the run): the lockstep watchdog and diagnostics.
TUNABLE_PARAMETERS = frozenset({"command_timeout_s", "command_resends", "diagnostics_period_s"})

# Counters whose growth during a diagnostics window makes the status WARN.
_WARN_COUNTERS = ("resends", "rejected_commands", "clipped_commands", "wrong_stamp_commands")

EXIT_RUN_ERROR = 1
_CLOCK, _WHEEL_STATE, _PLANT_STATE = (codec_for(Clock), codec_for(WheelState),
                                      codec_for(PlantState))
#: The accelerometer's frame (REP 103/105: the vehicle body, x forward).
IMU_FRAME_ID = "base_link"
_IMU = codec_for(Imu, IMU_FRAME_ID)


def imu_values(measurement: WheelMeasurement) -> tuple[float, ...]:
    """The Imu fields (codec order) of one sample's accelerometer (see the module docstring)."""
    return ((0.0, 0.0, 0.0, 0.0) + UNKNOWN_COVARIANCE      # orientation: not measured
            + (0.0, 0.0, 0.0) + UNKNOWN_COVARIANCE          # angular velocity: not measured
            + (measurement.longitudinal_acceleration_m_s2, 0.0, 0.0)
            + linear_acceleration_covariance(measurement))


class PlantNode(Node):
    """Sim clock master: owns a :class:`~abs_plant.simulation.PlantRun` and steps it."""

    def __init__(self):
        super().__init__("plant")
        table = RUN_PARAMETERS + [
            (name, _VEHICLE_DEFAULTS.as_dict()[name], description, value_range)
            for name, description, value_range in VEHICLE_PARAMETERS]
        values = declare_parameters(self, table, read_only_except=TUNABLE_PARAMETERS)
        self.exit_code = EXIT_OK
        self.done = Future()
        self.mode = values["mode"]
        self.timing_file = values["timing_file"]
        if self.mode not in ("lockstep", "free_running"):
            raise ValueError("parameter 'mode' must be lockstep or free_running, got "
                             f"{self.mode!r}")
        self.scenario = load_scenario(values["scenario"])
        self.run = build_plant_run(self.scenario, values)
        self.values = values

        qos = graph_qos()
        self.clock_pub = self.create_publisher(Clock, topology.CLOCK.name, qos)
        self.wheel_pub = self.create_publisher(WheelState, topology.WHEEL_STATE.name, qos)
        self.imu_pub = self.create_publisher(Imu, topology.IMU.name, qos)
        self.truth_pub = self.create_publisher(PlantState, topology.PLANT_STATE.name, qos)
        self.status_pub = self.create_publisher(RunStatus, topology.RUN_STATUS.name, qos)
        self.diagnostics = DiagnosticsPublisher(
            self, qos, "quarter-car plant", values["diagnostics_period_s"], _WARN_COUNTERS,
            self.diagnostic_values)
        self.command_sub = subscribe_samples(self, BrakeCommand, topology.BRAKE_COMMAND.name,
                                             self.on_command, qos)

        self.sample = None            # the sample published last, awaiting its command
        self.messages = ()            # its messages (CDR bytes), kept for re-sending
        self.latest_command_bar_s = 0.0
        self.rejected_commands = 0
        self.clipped_commands = 0
        self.wrong_stamp_commands = 0
        self.notices = NoticeCounter()
        self.resends = 0              # of the sample published last
        self.total_resends = 0
        self.tuner = ParameterTuner(self, values, table_defaults(table), TUNABLE_PARAMETERS,
                                    self.retune)
        self.last_progress = time.monotonic()
        self.start_deadline = time.monotonic() + values["start_timeout_s"]
        self.start_timer = self.create_timer(0.005, self.check_matched, clock=steady_clock())
        self.step_timer = None
        self.watchdog = None
        self.stepping_started = None
        self.get_logger().info(
            f"scenario '{self.scenario.name}', {self.mode}, T_s = {self.run.period_ns} ns, "
            f"{values['substeps']} sub-steps"
            + (f", the scenario's vehicle {dict(self.scenario.vehicle)}" if self.scenario.vehicle
               else "")
            + "; waiting for subscribers and publishers")

    def retune(self, values: dict):
        """The :data:`~abs_graph.parameters.Retune` of the running plant: the watchdog reads
        its values at every check, the diagnostics window takes its new period.
        """
        def apply():
            self.values = values
            self.diagnostics.window.period_s = values["diagnostics_period_s"]

        return apply

    def diagnostic_values(self) -> dict:
        """The counters of /diagnostics: steps, re-sends, commands refused or changed, and
        parameter changes.
        """
        return {"steps": 0 if self.sample is None else self.sample.step_index + 1,
                "resends": self.total_resends, "rejected_commands": self.rejected_commands,
                "clipped_commands": self.clipped_commands,
                "wrong_stamp_commands": self.wrong_stamp_commands,
                **self.tuner.diagnostic_values()}

    # -- start ------------------------------------------------------------------------------
    def missing_matches(self) -> list[str]:
        """What the start still waits for: on every topic the graph description gives the plant
        a match count for (abs_graph.topology.PLANT), the matched count against that count.
        """
        publishers = {publisher.topic_name: publisher
                      for publisher in (self.wheel_pub, self.imu_pub, self.truth_pub,
                                        self.clock_pub,
                                        self.status_pub, self.diagnostics.publisher)}
        wanted = []
        for topic, parameter in topology.PLANT.publishes.items():
            publisher = publishers[self.resolve_topic_name(topic)]
            wanted.append((f"{topic} subscribers", publisher.get_subscription_count(),
                           self.values[parameter]))
        subscriptions = {self.command_sub.topic_name: self.command_sub}
        for topic, parameter in topology.PLANT.subscribes.items():
            subscription = subscriptions[self.resolve_topic_name(topic)]
            wanted.append((f"{topic} publishers", subscription.get_publisher_count(),
                           self.values[parameter]))
        return [f"{what}: {have}/{need}" for what, have, need in wanted if have < need]

    def check_matched(self):
        missing = self.missing_matches()
        if missing:
            if time.monotonic() > self.start_deadline:
                self.start_timer.cancel()
                self.finish(RunStatus.REASON_ERROR,
                            "start timeout: not matched: " + ", ".join(missing), EXIT_RUN_ERROR)
            return
        self.start_timer.cancel()
        self.get_logger().info("all matched; starting the clock")
        self.stepping_started = time.monotonic()
        self.publish_sample()
        if self.mode == "lockstep":
            self.watchdog = self.create_timer(
                min(0.05, self.values["command_timeout_s"] / 2), self.check_progress,
                clock=steady_clock())
        else:
            self.step_timer = self.create_timer(
                self.run.period_s / self.values["real_time_factor"], self.free_running_step,
                clock=steady_clock())

    # -- stepping ---------------------------------------------------------------------------
    def publish_sample(self):
        sample = self.run.sample()
        stamp_ns = sample.time_ns
        measurement, state = sample.measurement, sample.state
        wheel = _WHEEL_STATE.encode(stamp_ns, measurement.omega_rad_s,
                                    measurement.brake_pressure_bar, measurement.vehicle_speed_m_s)
        truth = _PLANT_STATE.encode(stamp_ns, state.vehicle_speed_m_s, state.omega_rad_s,
                                    sample.slip_ratio, state.bristle_deflection_m,
                                    state.brake_pressure_bar, sample.theta,
                                    sample.friction_coefficient, state.distance_m)
        imu = _IMU.encode(stamp_ns, *imu_values(measurement))
        self.sample = sample
        self.messages = (_CLOCK.encode(stamp_ns), wheel, imu, truth)
        self.send_messages()
        self.last_progress = time.monotonic()
        self.resends = 0
        self.diagnostics.on_output(stamp_ns)

    def send_messages(self):
        clock, wheel, imu, truth = self.messages
        # wheel_state starts the step's critical path (estimator -> mapping -> controller):
        # it goes out first, then imu (the estimator's other input); /clock and the ground
        # truth only feed the recorder.
        self.wheel_pub.publish(wheel)
        self.imu_pub.publish(imu)
        self.clock_pub.publish(clock)
        self.truth_pub.publish(truth)

    def checked_command(self, pressure_rate_bar_s: float) -> float:
        """The command to apply: NaN/inf is rejected (the pressure is held: 0 bar/s), a value
        beyond +-U_max is clipped; both are counted and logged once.
        """
        limit = self.run.params.pressure_rate_max_bar_s
        if not math.isfinite(pressure_rate_bar_s):
            self.rejected_commands += 1
            self.warn_once("nonfinite", f"rejected non-finite pressure_rate {pressure_rate_bar_s} "
                           "(holding the pressure)")
            return 0.0
        if abs(pressure_rate_bar_s) > limit:
            self.clipped_commands += 1
            self.warn_once("clipped", f"pressure_rate {pressure_rate_bar_s} bar/s is beyond "
                           f"+-{limit} bar/s: clipped")
        return pressure_rate_bar_s

    def warn_once(self, key: str, text: str):
        """Count a ``key`` event; log ``text`` the first time (NoticeCounter's rule)."""
        self.notices.notice(key, text)
        for notice in self.notices.take():
            self.get_logger().warning(notice)

    def on_command(self, command):
        """A decoded brake_command (``stamp_ns``, ``pressure_rate`` bar/s)."""
        if self.mode == "free_running":
            self.latest_command_bar_s = self.checked_command(command.pressure_rate)
            return
        # The stamp first: a command for another step is ignored whatever its value (and is not
        # counted as rejected or clipped as well).
        if self.sample is None or command.stamp_ns != self.sample.time_ns:
            self.wrong_stamp_commands += 1
            waiting_for = None if self.sample is None else self.sample.time_ns
            self.warn_once("stamp", f"ignored a brake_command stamped {command.stamp_ns} ns "
                           f"while waiting for {waiting_for} ns")
            return
        self.apply(self.checked_command(command.pressure_rate))

    def apply(self, command: float):
        sample = self.sample
        if sample.end_reason is not None:
            reason = (RunStatus.REASON_STOPPED if sample.end_reason == "stopped"
                      else RunStatus.REASON_TIME_LIMIT)
            self.finish(reason, sample.end_reason, EXIT_OK)
            return
        self.run.advance(command)
        self.publish_sample()

    def free_running_step(self):
        self.apply(self.latest_command_bar_s)

    def check_progress(self):
        waited_s = time.monotonic() - self.last_progress
        if self.done.done() or waited_s < self.values["command_timeout_s"]:
            return
        if self.resends < self.values["command_resends"]:
            self.resends += 1
            self.total_resends += 1
            self.get_logger().warning(
                f"no brake_command for t = {self.sample.time_ns} ns within "
                f"{self.values['command_timeout_s']} s: re-sending it ({self.resends}/"
                f"{self.values['command_resends']})")
            self.send_messages()
            self.last_progress = time.monotonic()
            return
        # The controller's side is silent (dead, or the link to it is down): its readers will
        # not acknowledge the last messages; the recorder here needs far less than this.
        self.exit_ack_timeout_s = LOST_PEER_ACK_TIMEOUT_S
        self.finish(RunStatus.REASON_ERROR,
                    f"no {topology.BRAKE_COMMAND.name} for t = {self.sample.time_ns} ns after "
                    f"{self.resends} re-sends (matched {topology.BRAKE_COMMAND.name} publishers: "
                    f"{self.command_sub.get_publisher_count()})", EXIT_RUN_ERROR)

    # -- end --------------------------------------------------------------------------------
    def finish(self, reason: int, detail: str, exit_code: int):
        for timer in (self.watchdog, self.step_timer):
            if timer is not None:
                timer.cancel()
        status = RunStatus()
        steps = 0 if self.sample is None else self.sample.step_index + 1
        sim_time_ns = 0 if self.sample is None else self.sample.time_ns
        status.header.stamp = stamps.ns_to_stamp(sim_time_ns)
        status.steps = steps
        status.reason = reason
        status.detail = detail
        status.sim_time = sim_time_ns * 1e-9
        self.diagnostics.publish_now(sim_time_ns)
        self.status_pub.publish(status)
        log = self.get_logger().info if exit_code == EXIT_OK else self.get_logger().error
        wall_s = 0.0 if self.stepping_started is None else time.monotonic() - self.stepping_started
        log(f"run ended after {steps} steps at t = {sim_time_ns * 1e-9:.3f} s: {detail}; "
            f"rejected commands {self.rejected_commands}, clipped {self.clipped_commands}, "
            f"wrong stamp {self.wrong_stamp_commands}; stepping wall time {wall_s:.3f} s "
            f"({steps / wall_s if wall_s > 0 else 0.0:.0f} steps/s)")
        if self.timing_file:
            write_timing(self.timing_file, steps, wall_s)
        self.exit_code = exit_code
        self.done.set_result(exit_code)


def write_timing(path: str, steps: int, stepping_wall_s: float) -> None:
    """The run's wall-clock figures, for run_stack's summary: ``{"steps", "stepping_wall_s"}``."""
    Path(path).write_text(json.dumps({"steps": steps, "stepping_wall_s": stepping_wall_s}) + "\n")


def main(args=None) -> int:
    return run_node(PlantNode, args, name="plant", bad_input=(ScenarioError, ValueError))


if __name__ == "__main__":
    sys.exit(main())
