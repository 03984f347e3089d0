"""ROS 2 shell of the slip controller: the ``controller`` node (the managed variant, sharing this
shell, is :mod:`abs_controller.lifecycle_controller_node`).

Subscribes ``wheel_state`` and ``slip_reference``, publishes one ``brake_command`` per
wheel_state with its stamp (the pairing, waiting and fallbacks are in
:mod:`abs_controller.command_stage`, the control law in :mod:`abs_controller.dafc` /
:mod:`abs_controller.baselines`), ``/diagnostics`` every ``diagnostics_period_s`` of sim time,
and exits 0 when the plant's ``run_status`` arrives (or on Ctrl-C / SIGTERM, through
``abs_graph.spin.run_node``).  The inputs are subscribed once ``brake_command`` has
``expected_subscribers`` matched readers and ``/diagnostics`` has
``expected_diagnostics_subscribers`` (``abs_graph.gating``).  Topic names are relative
(remappable, namespaced), QoS is ``graph_qos()``.  Interface: README.md.

Exit codes: 0 after run_status or a signal, 2 for a bad parameter.
"""

from __future__ import annotations

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.task import Future

from abs_graph import stamps, topology
from abs_graph.qos import graph_qos
from abs_graph.gating import (EXPECTED_SUBSCRIBERS_DESCRIPTION, steady_clock,
                              subscribe_when_matched)
from abs_graph.parameters import declare_parameters
from abs_graph.spin import EXIT_OK, run_node
from abs_graph.timebase import interval_s
from abs_graph.wire import codec_for, subscribe_samples
from abs_msgs.msg import BrakeCommand, RunStatus, SlipReference, WheelState
from abs_controller.baselines import DEFAULT_HYSTERESIS_SLIP, PidGains
from abs_controller.command_stage import BrakeCommandStage, PairingSettings
from abs_controller.dafc import DafcGains
from abs_controller.laws import CONTROLLER_TYPES, build_command_stage
from abs_controller.slip_control import ActuatorLimits, GuardSettings, VehicleConstants

NODE_NAME = "controller"
DIAGNOSTICS_TOPIC = topology.DIAGNOSTICS.name
#: Resolution of the lockstep wait (wall time), s.
WAIT_TIMER_PERIOD_S = 0.005

_VEHICLE, _LIMITS, _GUARD = VehicleConstants(), ActuatorLimits(), GuardSettings()
_PAIRING, _DAFC, _PID = PairingSettings(), DafcGains(), PidGains()
_BRAKE_COMMAND = codec_for(BrakeCommand)

#: (name, default, description, range or None) of every parameter of both variants.
PARAMETERS = [
    ("controller_type", CONTROLLER_TYPES[0],
     f"slip law: {' | '.join(CONTROLLER_TYPES)} (DAFC, fixed-slip bang-bang, fixed-slip PID)",
     None),
    ("lockstep", _PAIRING.lockstep, "wait for the slip_reference with the wheel_state's stamp "
     "(true) or use the latest one at once (false)", None),
    ("reference_wait_s", _PAIRING.reference_wait_s, "lockstep: wall time a wheel_state waits "
     "for its slip_reference before the latest one (or the fallback) is used, s", (0.0, 60.0)),
    ("reference_max_age_s", _PAIRING.reference_max_age_s, "a slip_reference older than this "
     "(by stamps) than the wheel_state is not used: the fallback slip is, s", (0.0, 10.0)),
    ("fallback_slip_ratio", _GUARD.fallback_slip_ratio, "slip ratio tracked with no usable "
     "slip_reference (none yet, too old, NaN/inf or outside [0, 1])", (0.0, 1.0)),
    ("min_control_speed_m_s", _GUARD.min_control_speed_m_s, "below this vehicle speed slip is "
     "ill-defined: slip control ends and the brake goes to full pressure (+U_max; at v = 0 the "
     "pressure is held), m/s", (0.01, 20.0)),
    ("max_step_s", _GUARD.max_step_s, "a gap between wheel_state stamps longer than this "
     "restarts the law's error state instead of integrating over it, s", (1e-6, 10.0)),
    ("max_vehicle_speed_m_s", _GUARD.max_vehicle_speed_m_s, "a vehicle_speed above this is a "
     "sensor fault (sample rejected), m/s", (1.0, 1000.0)),
    ("wheel_radius_m", _VEHICLE.wheel_radius_m, "rolling radius R, m (slip ratio and b(v))",
     (0.05, 2.0)),
    ("brake_gain_nm_per_bar", _VEHICLE.brake_gain_nm_per_bar, "brake gain K_b, N*m per bar "
     "(b(v) = R*K_b/(I*v))", (0.1, 1000.0)),
    ("wheel_inertia_kg_m2", _VEHICLE.wheel_inertia_kg_m2, "wheel moment of inertia I, kg*m^2 "
     "(b(v)); the pinned 12.891 is about ten times a real wheel", (0.01, 100.0)),
    ("pressure_rate_max_bar_s", _LIMITS.pressure_rate_max_bar_s, "actuator limit U_max: the "
     "command is clipped to +-U_max, bar/s", (1.0, 1e5)),
    ("pressure_max_bar", _LIMITS.pressure_max_bar, "actuator limit P_max: at this measured "
     "pressure a positive command counts as saturated, bar", (1.0, 1000.0)),
    ("diagnostics_period_s", 0.1, "sim time between two /diagnostics messages, s",
     (0.001, 60.0)),
    ("expected_subscribers", 1, "brake_command: " + EXPECTED_SUBSCRIBERS_DESCRIPTION, (0, 100)),
    ("expected_diagnostics_subscribers", 0, "matched /diagnostics subscribers to wait for as "
     "well before subscribing to the inputs, so that a recorder gets the first one too "
     "(run_stack: 1; 0: do not wait)", (0, 100)),
    ("dafc.slip_error_gain_per_s2", _DAFC.slip_error_gain_per_s2, "DAFC k2 of K_c, 1/s^2",
     (1e-3, 1e7)),
    ("dafc.slip_rate_error_gain_per_s", _DAFC.slip_rate_error_gain_per_s,
     "DAFC k1 of K_c, 1/s", (1e-3, 1e5)),
    ("dafc.observer_gain_1_per_s", _DAFC.observer_gain_1_per_s, "DAFC ko1 of K_o, 1/s",
     (1e-3, 1e6)),
    ("dafc.observer_gain_2_per_s2", _DAFC.observer_gain_2_per_s2, "DAFC ko2 of K_o, 1/s^2",
     (1e-3, 1e10)),
    ("dafc.slip_error_centres", list(_DAFC.slip_error_centres), "DAFC membership centres of "
     "the slip error estimate e_hat1 (increasing), slip", None),
    ("dafc.slip_rate_error_centres", list(_DAFC.slip_rate_error_centres), "DAFC membership "
     "centres of the slip-rate error estimate e_hat2 (increasing), 1/s", None),
    ("dafc.membership_width_ratio", _DAFC.membership_width_ratio, "DAFC Gaussian width / mean "
     "distance to the neighbouring centres", (0.05, 5.0)),
    ("dafc.adaptation_rate_per_s3", _DAFC.adaptation_rate_per_s3, "DAFC adaptation gain "
     "kappa, 1/s^3 (0 freezes the rule consequents)", (0.0, 1e12)),
    ("dafc.adaptation_bound_ratio", _DAFC.adaptation_bound_ratio, "DAFC bound M of "
     "||theta_c|| over its initial value", (1.0, 100.0)),
    ("dafc.supervisory_gain_per_s2", _DAFC.supervisory_gain_per_s2, "DAFC supervisory gain "
     "rho, 1/s^2", (0.0, 1e5)),
    ("dafc.boundary_layer", _DAFC.boundary_layer, "DAFC boundary layer alpha of e_tilde1 "
     "(also bounds the innovation the adaptation sees), slip", (1e-9, 1.0)),
    ("bang_bang.hysteresis_slip", DEFAULT_HYSTERESIS_SLIP,
     "bang-bang hysteresis half-width, slip", (0.0, 0.5)),
    ("pid.proportional_per_s2", _PID.proportional_per_s2, "PID k_p, 1/s^2", (0.0, 1e7)),
    ("pid.integral_per_s3", _PID.integral_per_s3, "PID k_i, 1/s^3", (0.0, 1e9)),
    ("pid.derivative_per_s", _PID.derivative_per_s, "PID k_d, 1/s", (0.0, 1e5)),
    ("pid.derivative_filter_s", _PID.derivative_filter_s, "PID derivative filter time "
     "constant, s", (0.0, 1.0)),
]

# Counters whose growth during a diagnostics window makes the status WARN.
_WARN_COUNTERS = ("reference_fallback", "late_references", "invalid_references",
                  "duplicate_wheel_states", "duplicate_slip_references", "stamp_resets",
                  "rejected_samples", "time_resets", "time_gaps")


class ControllerShell:
    """Messages, time and diagnostics around a :class:`BrakeCommandStage` (both variants).

    Args:
        node: the rclpy node (plain or lifecycle) that owns the publishers.
        stage: the core object.
        command_pub, diagnostics_pub: publishers of brake_command and /diagnostics.
        diagnostics_period_s: sim time between diagnostics messages, s.
        controller_type: for the diagnostics.
    """

    def __init__(self, node, stage: BrakeCommandStage, command_pub, diagnostics_pub,
                 diagnostics_period_s: float, controller_type: str):
        self.node = node
        self.stage = stage
        self.command_pub = command_pub
        self.diagnostics_pub = diagnostics_pub
        self.diagnostics_period_ns = round(diagnostics_period_s * 1e9)
        self.controller_type = controller_type
        self._window_start: tuple[int, dict] | None = None  # stamp ns, values

    # --- inputs --------------------------------------------------------------------------------
    def on_wheel_state(self, msg) -> None:
        """A decoded wheel_state (``stamp_ns``, ``omega`` rad/s, ``brake_pressure`` bar,
        ``vehicle_speed`` m/s)."""
        self._publish(self.stage.on_wheel_state(msg.stamp_ns, msg.omega, msg.brake_pressure,
                                                msg.vehicle_speed, time.monotonic()))

    def on_slip_reference(self, msg) -> None:
        """A decoded slip_reference (``stamp_ns``, ``slip_ratio``)."""
        self._publish(self.stage.on_slip_reference(msg.stamp_ns, msg.slip_ratio,
                                                   time.monotonic()))

    def on_wait_timer(self) -> None:
        self._publish(self.stage.on_wait_timer(time.monotonic()))

    # --- outputs -------------------------------------------------------------------------------
    def _publish(self, outputs) -> None:
        for notice in self.stage.take_notices():
            self.node.get_logger().warning(notice)
        for output in outputs:
            self.command_pub.publish(_BRAKE_COMMAND.encode(output.stamp_ns,
                                                           output.pressure_rate_bar_s))
            self._maybe_publish_diagnostics(output.stamp_ns)

    def _maybe_publish_diagnostics(self, stamp_ns: int) -> None:
        if self._window_start is None or stamp_ns < self._window_start[0]:
            # First command, or the stamps went back (replay): a new window starts here.
            self._window_start = (stamp_ns, self.stage.diagnostic_values())
            return
        if stamp_ns - self._window_start[0] >= self.diagnostics_period_ns:
            self.publish_diagnostics(stamp_ns)

    def publish_diagnostics(self, stamp_ns: int | None = None) -> None:
        """Publish one DiagnosticArray (also called once at the end of the run).  Only sim time
        and counters go in, so a recorded run repeats bit for bit."""
        values = self.stage.diagnostic_values()
        if stamp_ns is None:
            stamp_ns = self.stage.last_answered_stamp_ns or 0
        start_stamp, start_values = self._window_start or (stamp_ns, values)
        commands = values["commands"] - start_values["commands"]
        sim_span_s = interval_s(stamp_ns, start_stamp)
        grown = [name for name in _WARN_COUNTERS if values[name] > start_values[name]]
        status = DiagnosticStatus()
        status.name = f"{self.node.get_name()}: slip control"
        status.hardware_id = self.node.get_fully_qualified_name()
        status.level = DiagnosticStatus.WARN if grown else DiagnosticStatus.OK
        status.message = ("anomalies in this window: " + ", ".join(grown)) if grown else "ok"
        pairs = {
            "controller_type": self.controller_type,
            "command_rate_hz_sim": commands / sim_span_s if sim_span_s > 0 else 0.0,
            **values,
        }
        status.values = [KeyValue(key=key, value=_format(value)) for key, value in pairs.items()]
        array = DiagnosticArray()
        array.header.stamp = stamps.ns_to_stamp(stamp_ns)
        array.status = [status]
        self.diagnostics_pub.publish(array)
        self._window_start = (stamp_ns, values)


def _format(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    return str(value)


class ControllerNode(Node):
    """The plain controller node (running from the start)."""

    def __init__(self):
        super().__init__(NODE_NAME)
        values = declare_parameters(self, PARAMETERS)
        stage = build_command_stage(values)
        qos = graph_qos()
        self.done = Future()
        self.shell = ControllerShell(
            self, stage, self.create_publisher(BrakeCommand, topology.BRAKE_COMMAND.name, qos),
            self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, qos),
            values["diagnostics_period_s"], values["controller_type"])
        self.create_subscription(RunStatus, topology.RUN_STATUS.name, self.on_run_status, qos)
        # The lockstep wait is wall time whatever use_sim_time says (sim time stops with the plant).
        self.create_timer(WAIT_TIMER_PERIOD_S, self.shell.on_wait_timer, clock=steady_clock())

        def subscribe_inputs():
            subscribe_samples(self, WheelState, topology.WHEEL_STATE.name, self.shell.on_wheel_state,
                              qos)
            subscribe_samples(self, SlipReference, topology.SLIP_REFERENCE.name,
                              self.shell.on_slip_reference, qos)

        # No first command (or /diagnostics) lost to discovery: the inputs come once both
        # outputs are matched.
        subscribe_when_matched(
            self, [(self.shell.command_pub, values["expected_subscribers"]),
                   (self.shell.diagnostics_pub, values["expected_diagnostics_subscribers"])],
            subscribe_inputs)
        self.get_logger().info(f"{values['controller_type']} slip controller, lockstep="
                               f"{values['lockstep']}, R={values['wheel_radius_m']} m, K_b="
                               f"{values['brake_gain_nm_per_bar']} N*m/bar, I="
                               f"{values['wheel_inertia_kg_m2']} kg*m^2")

    def on_run_status(self, msg: RunStatus) -> None:
        self.shell.publish_diagnostics()
        self.get_logger().info(f"run_status received ({msg.detail}): exiting")
        if not self.done.done():
            self.done.set_result(EXIT_OK)


def main(args=None) -> int:
    """Console script ``controller_node``."""
    return run_node(ControllerNode, args, name=NODE_NAME)


if __name__ == "__main__":
    sys.exit(main())
