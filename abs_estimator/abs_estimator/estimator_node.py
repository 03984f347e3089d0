"""ROS 2 shell of the theta observer (docs/design.md §4, §6): ``wheel_state`` -> ``road_estimate``.

Every ``wheel_state`` sample gets exactly one ``road_estimate`` with its stamp; the observer
(:class:`abs_estimator.observer.ThetaObserver`) sees only omega and the brake pressure, with dt
taken from the stamps (exact integer nanoseconds).  A rejected sample (NaN/inf or implausible)
is answered with the held estimate and ``valid: false``; a duplicate stamp is dropped; a stamp
going backwards (a looped replay) resets the observer.  Each of these is counted and logged
once, and published on ``/diagnostics`` every ``diagnostics_period_s`` of sim time.  The inputs
are subscribed once ``road_estimate`` and ``/diagnostics`` have their expected readers.
``ros2 param set`` changes the TUNABLE_PARAMETERS from the next sample on; the others are
read-only.  On ``run_status`` the node publishes its last diagnostics, logs its counters and
exits 0; with ``input_timeout_s`` > 0 it exits 1 once its input stopped for that long
(``abs_graph.watchdog``).
"""

from __future__ import annotations

import sys

from rclpy.node import Node
from rclpy.task import Future

from abs_estimator.observer import ObserverParameters, build_observer, observer_parameters
from abs_graph import topology
from abs_graph.diagnostics import DIAGNOSTICS_PARAMETERS, DiagnosticsPublisher
from abs_graph.gating import EXPECTED_SUBSCRIBERS_DESCRIPTION, subscribe_when_matched
from abs_graph.notices import NoticeCounter
from abs_graph.parameters import ParameterTuner, declare_parameters, table_defaults
from abs_graph.qos import graph_qos
from abs_graph.spin import EXIT_OK, run_node
from abs_graph.timebase import interval_s
from abs_graph.watchdog import INPUT_TIMEOUT_PARAMETER, InputWatchdog
from abs_graph.wire import codec_for, subscribe_samples
from abs_msgs.msg import RoadEstimate, RunStatus, WheelState
from abs_plant.quarter_car import VEHICLE_PARAMETERS as PLANT_VEHICLE_PARAMETERS, VehicleParameters

_ROAD_ESTIMATE = codec_for(RoadEstimate)

NODE_NAME = "estimator"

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
    return ([(name, getattr(observer_defaults, name), text, value_range)
             for name, text, value_range in OBSERVER_PARAMETERS]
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
_WARN_COUNTERS = ("rejected_samples", "gap_resets", "duplicates", "stamps_backwards")


class EstimatorNode(Node):
    """Converts wheel_state to observer steps and observer outputs to road_estimate."""

    def __init__(self):
        super().__init__(NODE_NAME)
        table = parameter_table()
        values = declare_parameters(self, table, read_only_except=TUNABLE_PARAMETERS)
        self.observer = build_observer(values)
        self.done = Future()
        self.last_stamp_ns: int | None = None
        self.duplicates = 0
        self.backwards = 0
        self.published = 0
        self.notices = NoticeCounter()
        self.tuner = ParameterTuner(self, values, table_defaults(table), TUNABLE_PARAMETERS,
                                    self.retune)

        qos = graph_qos()
        self.estimate_pub = self.create_publisher(RoadEstimate, topology.ROAD_ESTIMATE.name, qos)
        self.diagnostics = DiagnosticsPublisher(
            self, qos, "road estimate", values["diagnostics_period_s"], _WARN_COUNTERS,
            self.diagnostic_values, rates={"estimates": "estimate_rate_hz_sim"})
        self.create_subscription(RunStatus, topology.RUN_STATUS.name, self.on_run_status, qos)
        watchdog = InputWatchdog(self, values["input_timeout_s"], self.done)
        subscribe_when_matched(
            self, [(self.estimate_pub, values["expected_subscribers"]),
                   (self.diagnostics.publisher, values["expected_diagnostics_subscribers"])],
            lambda: subscribe_samples(
                self, WheelState, topology.WHEEL_STATE.name,
                watchdog.watch(topology.WHEEL_STATE.name, self.on_wheel_state), qos))
        params, vehicle = self.observer.params, self.observer.vehicle
        self.get_logger().info(
            f"theta observer: gamma = {params.adaptation_gain:g}, "
            f"{'normalised' if params.normalise_adaptation else 'plain'} law, "
            f"theta in [{params.theta_min:g}, {params.theta_max:g}], K_b = "
            f"{vehicle.brake_gain_nm_per_bar:g} N*m/bar")

    def retune(self, values: dict):
        """The :data:`~abs_graph.parameters.Retune` of the running estimator."""
        params = observer_parameters(values)
        period_s = values["diagnostics_period_s"]

        def apply():
            self.observer.retune(params)
            self.diagnostics.window.period_s = period_s

        return apply

    def diagnostic_values(self) -> dict:
        """The counters of /diagnostics: estimates published and why samples were not simply
        integrated (observer counters, duplicates, stamps going back), parameter changes.
        """
        counters = self.observer.counters
        return {"estimates": self.published, "rejected_samples": counters.rejected_samples,
                "bridged_gaps": counters.bridged_gaps, "gap_resets": counters.gap_resets,
                "duplicates": self.duplicates, "stamps_backwards": self.backwards,
                **self.tuner.diagnostic_values()}

    def warn_once(self, key: str, text: str) -> None:
        """Count a ``key`` event; log ``text`` the first time (NoticeCounter's rule)."""
        self.notices.notice(key, text)
        for notice in self.notices.take():
            self.get_logger().warning(notice)

    def on_wheel_state(self, msg) -> None:
        """A decoded wheel_state (``stamp_ns``, ``omega`` rad/s, ``brake_pressure`` bar, ...)."""
        stamp_ns = msg.stamp_ns
        if self.last_stamp_ns is not None and stamp_ns == self.last_stamp_ns:
            self.duplicates += 1
            self.warn_once("duplicate", f"dropped a duplicate wheel_state stamped {stamp_ns} ns")
            return
        if self.last_stamp_ns is not None and stamp_ns < self.last_stamp_ns:
            self.backwards += 1
            self.warn_once("backwards", f"wheel_state stamp went back from {self.last_stamp_ns} "
                           f"to {stamp_ns} ns: observer reset (a looped replay?)")
            self.observer.reset()
            self.last_stamp_ns = None
        dt_s = interval_s(stamp_ns, self.last_stamp_ns)
        self.last_stamp_ns = stamp_ns
        estimate = self.observer.step(msg.omega, msg.brake_pressure, dt_s)
        if not estimate.accepted:
            self.warn_once("rejected", f"rejected wheel_state at {stamp_ns} ns (omega "
                           f"{msg.omega}, brake_pressure {msg.brake_pressure}): held estimate "
                           "published with valid = false")
        self.estimate_pub.publish(_ROAD_ESTIMATE.encode(
            stamp_ns, estimate.theta_hat, estimate.vehicle_speed_hat_m_s, bool(estimate.valid)))
        self.published += 1
        self.diagnostics.on_output(stamp_ns)

    def on_run_status(self, msg: RunStatus) -> None:
        self.diagnostics.publish_now()
        counters = self.observer.counters
        self.get_logger().info(
            f"run ended ({msg.detail or msg.reason}): {self.published} estimates, rejected "
            f"{counters.rejected_samples}, bridged gaps {counters.bridged_gaps}, gap resets "
            f"{counters.gap_resets}, duplicates {self.duplicates}, stamps backwards "
            f"{self.backwards}")
        if not self.done.done():
            self.done.set_result(EXIT_OK)


def main(args=None) -> int:
    return run_node(EstimatorNode, args, name=NODE_NAME)


if __name__ == "__main__":
    sys.exit(main())
