"""ROS 2 shell of the road and speed estimator (docs/design.md §4, §6, §8): ``wheel_state`` and
``imu`` -> ``speed_estimate`` and ``road_estimate``.

Every ``wheel_state`` sample gets exactly one ``speed_estimate`` and then one ``road_estimate``
with its stamp (the mapping waits for the road estimate, so the controller's speed estimate of a
stamp is on its way before its slip reference).  :class:`abs_estimator.estimation_stage.
EstimationStage` pairs each wheel_state with the imu of its stamp (where the graph has an imu
publisher, ``expected_imu_publishers`` > 0) and picks the core per sample (parameter
``estimator``: the report's theta observer, the accelerometer fusion, or ``auto``), with dt
taken from the stamps (exact integer nanoseconds).  A rejected sample (NaN/inf or implausible)
is answered with the held estimate and ``valid: false``; a duplicate stamp is dropped; a stamp
going backwards (a looped replay) resets the cores.  Each of these is counted and logged once,
and published on ``/diagnostics`` every ``diagnostics_period_s`` of sim time.  The inputs are
subscribed once ``road_estimate``, ``speed_estimate`` and ``/diagnostics`` have their expected
readers.
``ros2 param set`` changes the TUNABLE_PARAMETERS from the next sample on; the others are
read-only.  On ``run_status`` the node publishes its last diagnostics, logs its counters and
exits 0; with ``input_timeout_s`` > 0 it exits 1 once its input stopped for that long
(``abs_graph.watchdog``).
"""

from __future__ import annotations

import sys
import time

from rclpy.node import Node
from rclpy.task import Future
from sensor_msgs.msg import Imu

from abs_estimator.estimation_stage import (ESTIMATOR_CHOICES, StageSettings,
                                            build_estimation_stage)
from abs_estimator.observer import ObserverParameters, observer_parameters
from abs_estimator.speed_fusion import FUSION_PARAMETERS
from abs_graph import topology
from abs_graph.diagnostics import DIAGNOSTICS_PARAMETERS, DiagnosticsPublisher
from abs_graph.gating import (EXPECTED_SUBSCRIBERS_DESCRIPTION, steady_clock,
                              subscribe_when_matched)
from abs_graph.parameters import ParameterTuner, declare_parameters, table_defaults
from abs_graph.qos import graph_qos
from abs_graph.spin import EXIT_OK, run_node
from abs_graph.watchdog import INPUT_TIMEOUT_PARAMETER, InputWatchdog
from abs_graph.wire import codec_for, subscribe_samples
from abs_msgs.msg import RoadEstimate, RunStatus, SpeedEstimate, WheelState
from abs_plant.quarter_car import VEHICLE_PARAMETERS as PLANT_VEHICLE_PARAMETERS, VehicleParameters

_ROAD_ESTIMATE = codec_for(RoadEstimate)
_SPEED_ESTIMATE = codec_for(SpeedEstimate)

NODE_NAME = "estimator"
#: Resolution of the wait for an imu sample (wall time), s.
WAIT_TIMER_PERIOD_S = 0.005

#: The vehicle parameters the observer's model uses, declared exactly as the plant node declares
#: them (names of VehicleParameters.as_dict(), descriptions, ranges), so one shared parameter file
#: (``/**:``) feeds both.  Not used: the actuator limits, the patch length (distributed model
#: only) and the wheel damping (the observer's coordinates need it to be 0).
OBSERVER_VEHICLE_FIELDS = (
    "mass_kg", "wheel_radius_m", "wheel_inertia_kg_m2", "normal_force_n", "brake_gain_nm_per_bar",
    "tire.sigma0_per_m", "tire.sigma1_s_per_m", "tire.sigma2_s_per_m", "tire.mu_coulomb",
    "tire.mu_static", "tire.stribeck_speed_m_s", "tire.kappa_per_m")
VEHICLE_PARAMETERS = [row for row in PLANT_VEHICLE_PARAMETERS if row[0] in OBSERVER_VEHICLE_FIELDS]

#: (name, description, range) of every ObserverParameters field (docs/design.md §4 explains them).
OBSERVER_PARAMETERS = [
    ("period_s", "nominal sample period T_s, s", (1e-5, 0.1)),
    ("substeps", "integration sub-steps per T_s", (1, 1000)),
    ("theta_min", "lower projection bound of theta_hat", (1e-3, 100.0)),
    ("theta_max", "upper projection bound of theta_hat", (1e-3, 100.0)),
    ("theta_initial", "theta_hat before any adaptation (default theta_max: a converging "
     "estimate comes from the slippery side)", (1e-3, 100.0)),
    ("adaptation_gain", "gamma: normalised law, adaptation bandwidth^2 in 1/s^2; plain law, "
     "gamma of theta_hat_dot = gamma*phi*e in 1/(m*rad)", (0.0, 1e9)),
    ("normalise_adaptation", "divide the gain by the excitation (the sensitivity of omega_dot "
     "to theta); false = the report's plain gradient law", None),
    ("sensitivity_floor_rad_s2", "regularisation of the normalisation, rad/s^2", (1e-6, 1e3)),
    ("momentum_injection", "k1, output injection into eta_hat, N*m*s/rad (keep 0, "
     "docs/design.md §4)",
     (-1e6, 1e6)),
    ("wheel_speed_injection_per_s", "output-injection bandwidth b on omega_hat, 1/s (k2 = "
     "I*(b - sigma0/sigma1))", (0.0, 1e5)),
    ("bristle_injection", "k3 <= 0, output injection into z_hat, m/rad", (-1e3, 0.0)),
    ("alpha_scale", "scale 1/(2(lambda_min(Q) - eps)) of the alpha(.) injection of eq. (15), "
     "s^2*m/rad; 0 = off", (0.0, 1.0)),
    ("relative_speed_min_m_s", "adaptation only while v_r_hat <= -this, m/s", (0.0, 10.0)),
    ("vehicle_speed_min_m_s", "adaptation frozen below this vehicle speed, m/s", (0.0, 20.0)),
    ("wheel_speed_min_rad_s", "adaptation frozen below this wheel speed (locked), rad/s",
     (0.0, 50.0)),
    ("valid_excited_time_s", "excited time needed before valid, s", (0.0, 10.0)),
    ("stale_time_s", "unexcited time after which the excited time is forgotten, s",
     (0.0, 100.0)),
    ("residual_time_constant_s", "time constant of the RMS output residual, s", (1e-4, 10.0)),
    ("residual_max_rad_s", "largest RMS output residual of a valid estimate, rad/s",
     (0.0, 100.0)),
    ("max_bridge_s", "longest gap between samples bridged by the model, s", (1e-5, 100.0)),
    ("omega_limit_rad_s", "samples with |omega| above this are rejected, rad/s", (1.0, 1e5)),
    ("pressure_limit_bar", "samples with |P| above this are rejected, bar", (1.0, 1e5)),
]


def parameter_table():
    """(name, default, description, range) of every node parameter; defaults from the cores."""
    observer_defaults = ObserverParameters()
    vehicle_defaults = VehicleParameters().as_dict()
    stage_defaults = StageSettings()
    return ([("estimator", stage_defaults.estimator, "which estimator answers: 'observer' (the "
              "report's theta observer: omega and the brake pressure, needs K_b, I, m), "
              "'fusion' (omega and the accelerometer, needs only R, F_z/m and the tyre) or "
              "'auto' (the fusion on samples with accelerometer data, else the observer); one "
              f"of {', '.join(ESTIMATOR_CHOICES)}", None),
             ("expected_imu_publishers", 0, "imu publishers to wait for before starting; > 0 "
              "also makes every wheel_state wait for the imu of its stamp (run_stack: 1; 0: a "
              "stack without accelerometer)", (0, 100)),
             ("imu_wait_s", stage_defaults.imu_wait_s, "longest wall time a wheel_state waits "
              "for its imu sample before it is answered without, s", (0.0, 10.0)),
             ("expected_speed_estimate_subscribers", 0, "matched speed_estimate subscribers to "
              "wait for as well before starting (run_stack: the controller and the recorder)",
              (0, 100))]
            + [(name, getattr(observer_defaults, name), text, value_range)
               for name, text, value_range in OBSERVER_PARAMETERS]
            + list(FUSION_PARAMETERS)
            + [(name, vehicle_defaults[name], text, value_range)
               for name, text, value_range in VEHICLE_PARAMETERS]
            + [("expected_subscribers", 1, EXPECTED_SUBSCRIBERS_DESCRIPTION, (0, 100)),
               *DIAGNOSTICS_PARAMETERS, INPUT_TIMEOUT_PARAMETER])


#: What a running estimator takes from ``ros2 param set`` (the rest is read-only): the
#: adaptation and output-injection gains, and the diagnostics period.
TUNABLE_PARAMETERS = frozenset({
    "adaptation_gain", "sensitivity_floor_rad_s2", "wheel_speed_injection_per_s",
    "bristle_injection", "alpha_scale", "diagnostics_period_s"})

# Counters whose growth during a diagnostics window makes the status WARN.
_WARN_COUNTERS = ("rejected_samples", "gap_resets", "duplicates", "stamps_backwards",
                  "imu_missing")


class EstimatorNode(Node):
    """Converts wheel_state and imu to estimator steps, and their outputs to speed_estimate and
    road_estimate.
    """

    def __init__(self):
        super().__init__(NODE_NAME)
        table = parameter_table()
        values = declare_parameters(self, table, read_only_except=TUNABLE_PARAMETERS)
        self.stage = build_estimation_stage(values)
        self.observer, settings = self.stage.observer, self.stage.settings
        self.done = Future()
        self.published = 0
        self.probe_samples = 0
        self.tuner = ParameterTuner(self, values, table_defaults(table), TUNABLE_PARAMETERS,
                                    self.retune)

        qos = graph_qos()
        self.speed_pub = self.create_publisher(SpeedEstimate, topology.SPEED_ESTIMATE.name, qos)
        self.estimate_pub = self.create_publisher(RoadEstimate, topology.ROAD_ESTIMATE.name, qos)
        self.diagnostics = DiagnosticsPublisher(
            self, qos, "road estimate", values["diagnostics_period_s"], _WARN_COUNTERS,
            self.diagnostic_values, rates={"estimates": "estimate_rate_hz_sim"},
            leading={"estimator": settings.estimator})
        self.create_subscription(RunStatus, topology.RUN_STATUS.name, self.on_run_status, qos)
        watchdog = InputWatchdog(self, values["input_timeout_s"], self.done)
        if settings.imu_expected:
            # The wait for an imu is wall time whatever use_sim_time says.
            self.create_timer(WAIT_TIMER_PERIOD_S, self.on_wait_timer, clock=steady_clock())

        def subscribe():
            subscribe_samples(self, WheelState, topology.WHEEL_STATE.name,
                              watchdog.watch(topology.WHEEL_STATE.name, self.on_wheel_state), qos)
            subscribe_samples(self, Imu, topology.IMU.name, self.on_imu, qos)

        subscribe_when_matched(
            self, [(self.estimate_pub, values["expected_subscribers"]),
                   (self.speed_pub, values["expected_speed_estimate_subscribers"]),
                   (self.diagnostics.publisher, values["expected_diagnostics_subscribers"])],
            subscribe)
        params, vehicle = self.observer.params, self.observer.vehicle
        self.get_logger().info(
            f"estimator {settings.estimator}; theta observer: gamma = "
            f"{params.adaptation_gain:g}, "
            f"{'normalised' if params.normalise_adaptation else 'plain'} law, "
            f"theta in [{params.theta_min:g}, {params.theta_max:g}], K_b = "
            f"{vehicle.brake_gain_nm_per_bar:g} N*m/bar; imu "
            f"{'paired by stamp' if settings.imu_expected else 'not expected'}")

    def retune(self, values: dict):
        """The :data:`~abs_graph.parameters.Retune` of the running estimator."""
        params = observer_parameters(values)
        period_s = values["diagnostics_period_s"]

        def apply():
            self.observer.retune(params)
            self.diagnostics.window.period_s = period_s

        return apply

    def diagnostic_values(self) -> dict:
        """The counters of /diagnostics: estimates published, which core answered, and why
        samples were not simply integrated (observer counters, duplicates, stamps going back,
        missing imu), speed probes, parameter changes.
        """
        counters = self.observer.counters
        counts = self.stage.counts
        return {"estimates": self.published, "observer_samples": counts["observer"],
                "fusion_samples": counts["fusion"], "speed_probe_samples": self.probe_samples,
                "rejected_samples": counts["rejected"],
                "bridged_gaps": counters.bridged_gaps, "gap_resets": counters.gap_resets,
                "duplicates": counts["duplicate_wheel_state"] + counts["duplicate_imu"],
                "stamps_backwards": counts["stamp_reset"], "imu_missing": counts["imu_missing"],
                "late_imu": counts["late_imu"], "no_accelerometer": counts["no_accelerometer"],
                **self.tuner.diagnostic_values()}

    def on_wheel_state(self, msg) -> None:
        """A decoded wheel_state (``stamp_ns``, ``omega`` rad/s, ``brake_pressure`` bar, ...)."""
        self._publish(self.stage.on_wheel_state(msg.stamp_ns, msg.omega, msg.brake_pressure,
                                                time.monotonic()))

    def on_imu(self, msg) -> None:
        """A decoded imu: the longitudinal acceleration and its variance (REP 145)."""
        self._publish(self.stage.on_imu(msg.stamp_ns, msg.linear_acceleration_x,
                                        msg.linear_acceleration_covariance_0, time.monotonic()))

    def on_wait_timer(self) -> None:
        self._publish(self.stage.on_wait_timer(time.monotonic()))

    def _publish(self, outputs) -> None:
        for output in outputs:
            self.speed_pub.publish(_SPEED_ESTIMATE.encode(
                output.stamp_ns, output.vehicle_speed_hat_m_s, output.vehicle_speed_std_m_s,
                output.slip_scale, output.speed_valid))
            self.estimate_pub.publish(_ROAD_ESTIMATE.encode(
                output.stamp_ns, output.theta_hat, output.vehicle_speed_hat_m_s, output.valid))
            self.published += 1
            self.probe_samples += output.slip_scale < 1.0
            self.diagnostics.on_output(output.stamp_ns)
        for notice in self.stage.take_notices():
            self.get_logger().warning(notice)

    def on_run_status(self, msg: RunStatus) -> None:
        self.diagnostics.publish_now()
        counts = self.stage.counts
        self.get_logger().info(
            f"run ended ({msg.detail or msg.reason}): {self.published} estimates (observer "
            f"{counts['observer']}, fusion {counts['fusion']}, speed probes "
            f"{self.probe_samples}), rejected {counts['rejected']}, bridged gaps "
            f"{self.observer.counters.bridged_gaps}, gap resets "
            f"{self.observer.counters.gap_resets}, duplicates "
            f"{counts['duplicate_wheel_state']}, stamps backwards {counts['stamp_reset']}, imu "
            f"missing {counts['imu_missing']}")
        if not self.done.done():
            self.done.set_result(EXIT_OK)


def main(args=None) -> int:
    return run_node(EstimatorNode, args, name=NODE_NAME)


if __name__ == "__main__":
    sys.exit(main())
