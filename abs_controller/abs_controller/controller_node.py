"""ROS 2 shell of the slip controller: the ``controller`` node (the managed variant, sharing this
shell, is :mod:`abs_controller.lifecycle_controller_node`).

Subscribes ``wheel_state`` and ``slip_reference`` and, where the graph has a speed estimator
(``expected_speed_estimate_publishers`` > 0; run_stack writes 1 then), ``speed_estimate``;
publishes one ``brake_command`` per wheel_state with its stamp (the pairing, waiting, fallbacks,
the choice of the vehicle speed by ``speed_source`` and the speed probe's slip scale are in
:mod:`abs_controller.command_stage`, the control law in :mod:`abs_controller.dafc` /
:mod:`abs_controller.baselines`), ``/diagnostics`` every ``diagnostics_period_s`` of sim time
(``abs_graph.diagnostics``), and exits 0 when the plant's ``run_status`` arrives (or on
Ctrl-C / SIGTERM, through ``abs_graph.spin.run_node``).  The inputs are subscribed once
``brake_command`` has ``expected_subscribers`` matched readers and ``/diagnostics`` has
``expected_diagnostics_subscribers`` (``abs_graph.gating``).  With the default
``expected_speed_estimate_publishers`` 0 (a stack with only wheel_state and slip_reference)
``speed_estimate`` is not subscribed at all and nothing waits for it; the speed then is the
measured one (a NaN ``vehicle_speed`` is a held sample).  Where it is > 0 the node does not wait
for the estimator's publisher at start: the estimator waits for this subscription
(``expected_speed_estimate_subscribers``) before it reads its first wheel_state.  Topic names
are relative (remappable, namespaced), QoS is ``graph_qos()``.  ``ros2 param set`` changes the
TUNABLE_PARAMETERS from the next command on; the others are read-only
(``abs_graph.parameters``).  Interface: README.md.

Exit codes: 0 after run_status or a signal, 1 when the inputs stopped for ``input_timeout_s``
(``abs_graph.watchdog``), 2 for a bad parameter.
"""

from __future__ import annotations

import sys
import time

from rclpy.node import Node
from rclpy.task import Future

from abs_controller.baselines import DEFAULT_HYSTERESIS_SLIP, PidGains
from abs_controller.command_stage import (BrakeCommandStage, PairingSettings, SPEED_SOURCES,
                                          SpeedEstimateSample)
from abs_controller.dafc import DafcGains
from abs_controller.held_wheel_speed import (ENCODER_TEETH, EXTRAPOLATION_MAX_S, NOISE_SIGMAS,
                                             SLOPE_WINDOW_S, SPEED_LOSS_PER_TOOTH_MAX)
from abs_controller.identification import VehicleBounds
from abs_controller.laws import CONTROLLER_TYPES, build_command_stage, retune_command_stage
from abs_controller.slip_control import ActuatorLimits, GuardSettings, VehicleConstants
from abs_graph import topology
from abs_graph.diagnostics import DIAGNOSTICS_PARAMETERS, DiagnosticsPublisher
from abs_graph.gating import EXPECTED_SUBSCRIBERS_DESCRIPTION, steady_clock, subscribe_when_matched
from abs_graph.parameters import ParameterTuner, declare_parameters, table_defaults
from abs_graph.qos import graph_qos
from abs_graph.spin import EXIT_OK, run_node
from abs_graph.watchdog import INPUT_TIMEOUT_PARAMETER, InputWatchdog
from abs_graph.wire import codec_for, subscribe_samples
from abs_msgs.msg import BrakeCommand, RunStatus, SlipReference, SpeedEstimate, WheelState

NODE_NAME = "controller"
#: Resolution of the lockstep wait (wall time), s.
WAIT_TIMER_PERIOD_S = 0.005

_VEHICLE, _LIMITS, _GUARD = VehicleConstants(), ActuatorLimits(), GuardSettings()
_PAIRING, _DAFC, _PID = PairingSettings(), DafcGains(), PidGains()
_BOUNDS = VehicleBounds()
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
    ("speed_source", SPEED_SOURCES[0], f"vehicle speed of the slip ratio and the law: "
     f"{' | '.join(SPEED_SOURCES)} (auto: wheel_state.vehicle_speed when finite, else the valid "
     "speed_estimate of the same stamp; with neither the command is held as for a rejected "
     "sample)", None),
    ("expected_speed_estimate_publishers", 0, "speed_estimate publishers in the graph (run_stack:"
     " 1 with an estimator); > 0: speed_estimate is subscribed and, in lockstep, each wheel_state "
     "waits for the one of its stamp too; 0: speed_estimate is not read", (0, 100)),
    ("extrapolate_held_wheel_speed", True, "between the updates of a held wheel-speed signal "
     "(a toothed wheel at low speed) the slip uses omega extrapolated downwards along its recent "
     "slope (abs_controller.held_wheel_speed); a signal that changes every sample is used as "
     "it is", None),
    ("held_wheel_speed_slope_window_s", SLOPE_WINDOW_S, "that slope is taken between two "
     "updates of omega at least this far apart, s", (1e-3, 0.1)),
    ("held_wheel_speed_noise_sigmas", NOISE_SIGMAS, "a sample within this many standard "
     "deviations of the signal's noise (estimated from the signal) of the held value is held; "
     "0: only an exact repeat is", (0.0, 20.0)),
    ("held_wheel_speed_extrapolation_max_s", EXTRAPOLATION_MAX_S, "longest extrapolation "
     "from an update of omega, s", (1e-3, 1.0)),
    ("encoder_teeth", ENCODER_TEETH, "teeth of the wheel-speed sensor's toothed wheel: a noisy "
     "held omega lasts at most 1.5 of its tooth intervals; 0: not known, only an exact repeat "
     "is a hold", (0, 1000)),
    ("noisy_wheel_speed_loss_per_tooth_max", SPEED_LOSS_PER_TOOTH_MAX, "with a noisy toothed "
     "wheel, the DAFC's slip reference is lowered (not below fallback_slip_ratio) so that the "
     "brake torque alone (K_b*P/I, identified) takes at most this many times the wheel speed off "
     "it within one tooth interval: a lock is read in time; 0: off", (0.0, 100.0)),
    ("fallback_slip_ratio", _GUARD.fallback_slip_ratio, "slip ratio tracked with no usable "
     "slip_reference (none yet, too old, NaN/inf or outside [0, 1])", (0.0, 1.0)),
    ("min_control_speed_m_s", _GUARD.min_control_speed_m_s, "below this vehicle speed slip is "
     "ill-defined: slip control ends and the brake goes to full pressure (+U_max; at v = 0 the "
     "pressure is held), m/s", (0.01, 20.0)),
    ("max_step_s", _GUARD.max_step_s, "a gap between wheel_state stamps longer than this "
     "restarts the law's error state instead of integrating over it, s", (1e-6, 10.0)),
    ("max_vehicle_speed_m_s", _GUARD.max_vehicle_speed_m_s, "a vehicle_speed above this is a "
     "sensor fault (sample rejected), m/s", (1.0, 1000.0)),
    ("wheel_radius_m", _VEHICLE.wheel_radius_m, "rolling radius R, m (slip ratio and b(v); the "
     "one vehicle constant the DAFC relies on exactly)",
     (0.05, 2.0)),
    ("brake_gain_nm_per_bar", _VEHICLE.brake_gain_nm_per_bar, "brake gain K_b, N*m per bar "
     "(b(v) = R*K_b/(I*v)): the PID's constant, the DAFC's starting point", (0.1, 1000.0)),
    ("wheel_inertia_kg_m2", _VEHICLE.wheel_inertia_kg_m2, "wheel moment of inertia I, kg*m^2 "
     "(b(v)): the PID's constant, the DAFC's starting point; the pinned 12.891 is about ten "
     "times a real wheel", (0.01, 100.0)),
    ("wheel_inertia_min_kg_m2", _BOUNDS.wheel_inertia_min_kg_m2, "DAFC: lower bound of the "
     "wheel inertia it identifies (as R*K_b/I; wheel_inertia_kg_m2 is its starting point), "
     "kg*m^2", (1e-3, 1000.0)),
    ("wheel_inertia_max_kg_m2", _BOUNDS.wheel_inertia_max_kg_m2, "DAFC: upper bound of the "
     "wheel inertia, kg*m^2", (1e-3, 1000.0)),
    ("brake_gain_min_nm_per_bar", _BOUNDS.brake_gain_min_nm_per_bar, "DAFC: lower bound of "
     "the brake gain it identifies (brake_gain_nm_per_bar is its starting point), N*m/bar",
     (1e-3, 1e4)),
    ("brake_gain_max_nm_per_bar", _BOUNDS.brake_gain_max_nm_per_bar, "DAFC: upper bound of "
     "the brake gain, N*m/bar", (1e-3, 1e4)),
    ("brake_lag_max_s", _BOUNDS.brake_lag_max_s, "DAFC: largest first-order brake lag it "
     "identifies (and assumes in its safe fallback schedule), s", (0.0, 0.2)),
    ("brake_delay_max_s", _BOUNDS.brake_delay_max_s, "DAFC: largest brake transport delay it "
     "identifies (and assumes in its safe fallback schedule), s", (0.0, 0.05)),
    ("pressure_rate_max_bar_s", _LIMITS.pressure_rate_max_bar_s, "actuator limit U_max: the "
     "command is clipped to +-U_max, bar/s", (1.0, 1e5)),
    ("pressure_max_bar", _LIMITS.pressure_max_bar, "actuator limit P_max: at this measured "
     "pressure a positive command counts as saturated, bar", (1.0, 1000.0)),
    ("expected_subscribers", 1, "brake_command: " + EXPECTED_SUBSCRIBERS_DESCRIPTION, (0, 100)),
    *DIAGNOSTICS_PARAMETERS,
    INPUT_TIMEOUT_PARAMETER,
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

#: What a running controller takes from ``ros2 param set`` (the rest is read-only): the laws'
#: gains, the fallback slip and the diagnostics period.
TUNABLE_PARAMETERS = frozenset(
    ["fallback_slip_ratio", "diagnostics_period_s", "bang_bang.hysteresis_slip"]
    + [row[0] for row in PARAMETERS if row[0].startswith(("dafc.", "pid."))])

# Counters whose growth during a diagnostics window makes the status WARN.
_WARN_COUNTERS = ("identification_fallbacks", "reference_fallback", "late_references",
                  "invalid_references",
                  "duplicate_wheel_states", "duplicate_slip_references", "stamp_resets",
                  "speed_none", "speed_estimate_missing", "late_speed_estimates",
                  "duplicate_speed_estimates", "invalid_slip_scales",
                  "rejected_samples", "time_resets", "time_gaps")


class ControllerShell:
    """Messages, time, diagnostics and parameter changes around a :class:`BrakeCommandStage`
    (both variants).

    Args:
        node: the rclpy node (plain or lifecycle) that owns the publishers.
        stage: the core object.
        command_pub: publisher of brake_command.
        qos: QoS of the /diagnostics publisher.
        values: the node's parameter values (PARAMETERS names).
        tuner: the node's ParameterTuner (its counters go into /diagnostics).
        lifecycle: the publishers are lifecycle publishers.
    """

    def __init__(self, node, stage: BrakeCommandStage, command_pub, qos, values: dict,
                 tuner: ParameterTuner, lifecycle: bool = False):
        self.node = node
        self.stage = stage
        self.command_pub = command_pub
        self.tuner = tuner
        self.diagnostics = DiagnosticsPublisher(
            node, qos, "slip control", values["diagnostics_period_s"], _WARN_COUNTERS,
            lambda: {**stage.diagnostic_values(), **tuner.diagnostic_values()},
            rates={"commands": "command_rate_hz_sim"},
            leading={"controller_type": values["controller_type"]}, lifecycle=lifecycle)

    def retune(self, values: dict):
        """The :data:`~abs_graph.parameters.Retune` of a running controller."""
        apply_to_stage = retune_command_stage(self.stage, values)
        period_s = values["diagnostics_period_s"]

        def apply():
            apply_to_stage()
            self.diagnostics.window.period_s = period_s

        return apply

    # --- inputs --------------------------------------------------------------------------------
    def inputs(self, values: dict) -> list[tuple[type, str, object]]:
        """(message class, topic, callback) of every input the node subscribes to (its
        parameter ``values`` say whether speed_estimate is one).
        """
        inputs = [(WheelState, topology.WHEEL_STATE.name, self.on_wheel_state),
                  (SlipReference, topology.SLIP_REFERENCE.name, self.on_slip_reference)]
        if values["expected_speed_estimate_publishers"] > 0:
            inputs.append((SpeedEstimate, topology.SPEED_ESTIMATE.name, self.on_speed_estimate))
        return inputs

    def on_wheel_state(self, msg) -> None:
        """A decoded wheel_state (``stamp_ns``, ``omega`` rad/s, ``brake_pressure`` bar,
        ``vehicle_speed`` m/s).
        """
        self._publish(self.stage.on_wheel_state(msg.stamp_ns, msg.omega, msg.brake_pressure,
                                                msg.vehicle_speed, time.monotonic()))

    def on_slip_reference(self, msg) -> None:
        """A decoded slip_reference (``stamp_ns``, ``slip_ratio``)."""
        self._publish(self.stage.on_slip_reference(msg.stamp_ns, msg.slip_ratio,
                                                   time.monotonic()))

    def on_speed_estimate(self, msg) -> None:
        """A decoded speed_estimate (``stamp_ns``, ``vehicle_speed`` m/s, ``slip_scale``,
        ``valid``; ``vehicle_speed_std`` is not used by the controller).
        """
        self._publish(self.stage.on_speed_estimate(
            msg.stamp_ns, SpeedEstimateSample(msg.vehicle_speed, msg.slip_scale, msg.valid),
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
            self.diagnostics.on_output(output.stamp_ns)

    def publish_final_diagnostics(self) -> None:
        """The last window, stamped with the last answered sample (at the end of the run)."""
        self.diagnostics.publish_now(self.stage.last_answered_stamp_ns or 0)


class ControllerNode(Node):
    """The plain controller node (running from the start)."""

    def __init__(self):
        super().__init__(NODE_NAME)
        values = declare_parameters(self, PARAMETERS, read_only_except=TUNABLE_PARAMETERS)
        stage = build_command_stage(values)
        qos = graph_qos()
        self.done = Future()
        tuner = ParameterTuner(self, values, table_defaults(PARAMETERS), TUNABLE_PARAMETERS,
                               retune=None)
        self.shell = ControllerShell(
            self, stage, self.create_publisher(BrakeCommand, topology.BRAKE_COMMAND.name, qos),
            qos, values, tuner)
        tuner.retune = self.shell.retune
        self.create_subscription(RunStatus, topology.RUN_STATUS.name, self.on_run_status, qos)
        # The lockstep wait is wall time whatever use_sim_time says (sim time stops with the plant).
        self.create_timer(WAIT_TIMER_PERIOD_S, self.shell.on_wait_timer, clock=steady_clock())

        watchdog = InputWatchdog(self, values["input_timeout_s"], self.done)

        def subscribe_inputs():
            for msg_class, topic, callback in self.shell.inputs(values):
                subscribe_samples(self, msg_class, topic, watchdog.watch(topic, callback), qos)

        # No first command (or /diagnostics) lost to discovery: the inputs come once both
        # outputs are matched.
        subscribe_when_matched(
            self, [(self.shell.command_pub, values["expected_subscribers"]),
                   (self.shell.diagnostics.publisher, values["expected_diagnostics_subscribers"])],
            subscribe_inputs)
        self.get_logger().info(f"{values['controller_type']} slip controller, lockstep="
                               f"{values['lockstep']}, speed_source={values['speed_source']}, "
                               "speed_estimate publishers="
                               f"{values['expected_speed_estimate_publishers']}, "
                               f"R={values['wheel_radius_m']} m, K_b="
                               f"{values['brake_gain_nm_per_bar']} N*m/bar, I="
                               f"{values['wheel_inertia_kg_m2']} kg*m^2")

    def on_run_status(self, msg: RunStatus) -> None:
        self.shell.publish_final_diagnostics()
        self.get_logger().info(f"run_status received ({msg.detail}): exiting")
        if not self.done.done():
            self.done.set_result(EXIT_OK)


def main(args=None) -> int:
    """Console script ``controller_node``."""
    return run_node(ControllerNode, args, name=NODE_NAME)


if __name__ == "__main__":
    sys.exit(main())
