"""ROS 2 shell of the mapping net: road_estimate + wheel_state -> slip_reference (design §6).

Subscribes ``road_estimate`` (theta_hat, valid) and ``wheel_state`` (omega) and publishes exactly
one ``slip_reference`` per road_estimate, stamped like it, computed from the wheel_state with the
same stamp; every decision (pairing, fallback, clamping, clipping, duplicates, resets) is made by
:class:`abs_mapping.slip_reference.SlipReferenceStage`, this module only converts messages and
parameters.  Its counters go to ``/diagnostics`` every ``diagnostics_period_s`` of sim time;
``ros2 param set`` changes the TUNABLE_PARAMETERS from the next reference on (the others are
read-only).  Exits 0 after ``run_status`` or on SIGINT/SIGTERM, 1 once its inputs stopped for
``input_timeout_s`` (> 0; ``abs_graph.watchdog``).

At start-up the weights file (parameter ``weights_file``, default: the one shipped in the
package) is validated against the plant parameters the surface depends on (``wheel_radius_m``
and ``tire.*``, the pinned defaults unless the run's parameter file sets them, e.g. under
``/**:``).  A missing, corrupt or mismatched file, or a bad parameter, ends the node with exit
code 2 and a message (for the weights file: the ``train_mapping`` command that fixes it).
"""

from __future__ import annotations

import sys
from dataclasses import replace

from rclpy.node import Node
from rclpy.task import Future

from abs_graph import topology
from abs_graph.diagnostics import DIAGNOSTICS_PARAMETERS, DiagnosticsPublisher
from abs_graph.gating import EXPECTED_SUBSCRIBERS_DESCRIPTION, subscribe_when_matched
from abs_graph.parameters import ParameterTuner, declare_parameters, table_defaults
from abs_graph.qos import graph_qos
from abs_graph.spin import EXIT_OK, run_node
from abs_graph.watchdog import INPUT_TIMEOUT_PARAMETER, InputWatchdog
from abs_graph.wire import codec_for, subscribe_samples
from abs_mapping.mapping_net import WeightsFileError, shipped_weights_path, surface_parameters
from abs_mapping.slip_reference import (COUNTED_KINDS, MAPPED, NON_FINITE_INPUT, ReferenceSettings,
                                        WHEEL_STATE_MISSING, build_reference_stage)
from abs_msgs.msg import RoadEstimate, RunStatus, SlipReference, WheelState
from abs_plant.quarter_car import VehicleParameters

_SLIP_REFERENCE = codec_for(SlipReference)


_SETTINGS = ReferenceSettings()

NODE_PARAMETERS = [
    ("expected_subscribers", 1, EXPECTED_SUBSCRIBERS_DESCRIPTION, (0, 100)),
    ("weights_file", "", "mapping-net weights file (.npz written by train_mapping); empty: the "
     "file shipped in the abs_mapping package", None),
    ("fallback_slip_ratio", _SETTINGS.fallback_slip_ratio, "slip reference published while the "
     "estimate is not valid (and not falling, see conservative_reference; the floor of the "
     "reference while it falls), an input is NaN/inf or the wheel_state of the stamp is missing "
     "(dimensionless; 0.06 is below the optimal slip of every road up to 33.33 m/s)", (0.0, 1.0)),
    ("conservative_reference", _SETTINGS.conservative_reference, "while the estimate is not "
     "valid, publish max(fallback, M(theta_hat, omega)) as long as theta_hat is falling (an "
     "estimate converging from theta_max gives a slip at or below the road's optimum); false: "
     "the fallback whenever not valid", None),
    ("slip_ratio_min", _SETTINGS.slip_ratio_min, "lower clip of the published slip reference "
     "(dimensionless)", (0.0, 1.0)),
    ("slip_ratio_max", _SETTINGS.slip_ratio_max, "upper clip of the published slip reference "
     "(dimensionless; keeps it off the locked wheel)", (0.0, 1.0)),
    ("pairing_buffer_size", _SETTINGS.buffer_size, "stamps held while pairing road_estimate "
     "with wheel_state (count; the lockstep needs 1)", (1, 10000)),
    *DIAGNOSTICS_PARAMETERS,
    INPUT_TIMEOUT_PARAMETER,
]

#: What a running mapping node takes from ``ros2 param set`` (the rest is read-only).
TUNABLE_PARAMETERS = frozenset({"fallback_slip_ratio", "diagnostics_period_s"})

# Counters whose growth during a diagnostics window makes the status WARN.
_WARN_COUNTERS = (NON_FINITE_INPUT, WHEEL_STATE_MISSING, "duplicate_wheel_state",
                  "duplicate_road_estimate", "stamp_reset")

#: The plant parameters the optimal-slip surface depends on, checked against the weights file.
SURFACE_PARAMETERS = [
    (name, default, f"plant parameter {name} (as in VehicleParameters; the weights file must "
     "have been trained for it)", (0.0, 1e4))
    for name, default in surface_parameters(VehicleParameters()).items()]


class MappingNode(Node):
    """Thin shell around a SlipReferenceStage (see the module docstring)."""

    def __init__(self):
        super().__init__("mapping")
        table = NODE_PARAMETERS + SURFACE_PARAMETERS
        try:
            values = declare_parameters(self, table, read_only_except=TUNABLE_PARAMETERS)
            self.stage = build_reference_stage(values)
        except WeightsFileError as error:
            raise WeightsFileError(f"refusing to start: {error} A file written elsewhere is used "
                                   "with the parameter weights_file:=PATH.") from error
        except ValueError as error:
            raise ValueError(f"bad parameter: {error}") from error
        slip_map, settings = self.stage.slip_map, self.stage.settings
        weights_path = values["weights_file"] or shipped_weights_path()
        self.done = Future()
        self.tuner = ParameterTuner(self, values, table_defaults(table), TUNABLE_PARAMETERS,
                                    self.retune)

        qos = graph_qos()
        self.reference_pub = self.create_publisher(SlipReference, topology.SLIP_REFERENCE.name, qos)
        self.diagnostics = DiagnosticsPublisher(
            self, qos, "slip reference", values["diagnostics_period_s"], _WARN_COUNTERS,
            self.diagnostic_values, rates={MAPPED: "mapped_rate_hz_sim"})
        self.create_subscription(RunStatus, topology.RUN_STATUS.name, self.on_run_status, qos)

        watchdog = InputWatchdog(self, values["input_timeout_s"], self.done)

        def subscribe_inputs():
            subscribe_samples(self, WheelState, topology.WHEEL_STATE.name,
                              watchdog.watch(topology.WHEEL_STATE.name, self.on_wheel_state), qos)
            subscribe_samples(self, RoadEstimate, topology.ROAD_ESTIMATE.name,
                              watchdog.watch(topology.ROAD_ESTIMATE.name, self.on_road_estimate),
                              qos)

        subscribe_when_matched(
            self, [(self.reference_pub, values["expected_subscribers"]),
                   (self.diagnostics.publisher, values["expected_diagnostics_subscribers"])],
            subscribe_inputs)
        meta = slip_map.metadata
        self.get_logger().info(
            f"mapping net {slip_map.net.layer_sizes} from {weights_path} (theta "
            f"{slip_map.domain.theta_min:g}-{slip_map.domain.theta_max:g}, v "
            f"{slip_map.domain.speed_min_m_s:g}-{slip_map.domain.speed_max_m_s:g} m/s, training "
            f"RMS slip error {meta['training_rms_slip_error']:.1e}); fallback slip "
            f"{settings.fallback_slip_ratio:g}, clip [{settings.slip_ratio_min:g}, "
            f"{settings.slip_ratio_max:g}]")

    def retune(self, values: dict):
        """The :data:`~abs_graph.parameters.Retune` of the running mapping node."""
        settings = replace(self.stage.settings, fallback_slip_ratio=values["fallback_slip_ratio"])
        period_s = values["diagnostics_period_s"]

        def apply():
            self.stage.settings = settings
            self.diagnostics.window.period_s = period_s

        return apply

    def diagnostic_values(self) -> dict:
        """The counters of /diagnostics: every kind the stage counts (all of them, so every
        message has the same keys), parameter changes.
        """
        counts = self.stage.counts
        return {**{kind: counts[kind] for kind in COUNTED_KINDS},
                **self.tuner.diagnostic_values()}

    def on_wheel_state(self, msg):
        """A decoded wheel_state (``stamp_ns``, ``omega`` rad/s, ...)."""
        self._publish(self.stage.on_wheel_state(msg.stamp_ns, msg.omega))

    def on_road_estimate(self, msg):
        """A decoded road_estimate (``stamp_ns``, ``theta_hat``, ``valid``, ...)."""
        self._publish(self.stage.on_road_estimate(msg.stamp_ns, msg.theta_hat, msg.valid))

    def _publish(self, outputs):
        for output in outputs:
            self.reference_pub.publish(_SLIP_REFERENCE.encode(output.stamp_ns,
                                                              float(output.slip_ratio)))
            self.diagnostics.on_output(output.stamp_ns)
        for notice in self.stage.take_notices():
            self.get_logger().warning(notice)

    def on_run_status(self, msg: RunStatus):
        self.diagnostics.publish_now()
        counts = ", ".join(f"{kind} {count}" for kind, count in sorted(self.stage.counts.items()))
        self.get_logger().info(f"run ended (reason {msg.reason}, {msg.steps} steps): "
                               f"{counts or 'no input'}")
        if not self.done.done():
            self.done.set_result(EXIT_OK)


def main(args=None) -> int:
    return run_node(MappingNode, args, name="mapping", bad_input=(WeightsFileError, ValueError))


if __name__ == "__main__":
    sys.exit(main())
