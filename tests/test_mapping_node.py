"""The mapping node in a real process: pairing, fallback, NaN, bad weights files, run_status."""

import math

import pytest
import yaml

from support.ros_harness import REPO

from abs_mapping.mapping_net import SlipMap, shipped_weights_path
from abs_mapping.slip_reference import ReferenceSettings
from abs_plant.quarter_car import VehicleParameters

MAPPING = ("abs_mapping", "mapping_node")
CONFIG = REPO / "abs_mapping" / "config" / "mapping.yaml"
SLIP_MAP = SlipMap.load(shipped_weights_path(), VehicleParameters())
SETTINGS = ReferenceSettings()
MS = 1_000_000


def _expected(theta, omega):
    slip = SLIP_MAP.evaluate(theta, omega).slip_ratio
    return min(max(slip, SETTINGS.slip_ratio_min), SETTINGS.slip_ratio_max)


class Probe:
    """Publishers of the node's inputs and a collector of its slip references."""

    def __init__(self, graph):
        from abs_graph import topology
        RUN_STATUS, ROAD_ESTIMATE = topology.RUN_STATUS.name, topology.ROAD_ESTIMATE.name
        SLIP_REFERENCE, WHEEL_STATE = topology.SLIP_REFERENCE.name, topology.WHEEL_STATE.name
        from abs_msgs.msg import RoadEstimate, RunStatus, SlipReference, WheelState
        self.graph = graph
        self.types = (WheelState, RoadEstimate, RunStatus)
        self.wheel = graph.publisher(WheelState, WHEEL_STATE)
        self.estimate = graph.publisher(RoadEstimate, ROAD_ESTIMATE)
        self.status = graph.publisher(RunStatus, RUN_STATUS)
        self.subscription, self.received = graph.collect(SlipReference, SLIP_REFERENCE)

    def wait_connected(self):
        for publisher in (self.wheel, self.estimate, self.status):
            self.graph.wait_for_subscribers(publisher, 1, timeout=30)
        self.graph.wait_for_publishers(self.subscription, 1, timeout=30)

    def send_wheel(self, stamp_ns, omega):
        from abs_graph.stamps import ns_to_stamp
        msg = self.types[0]()
        msg.header.stamp = ns_to_stamp(stamp_ns)
        msg.omega = omega
        msg.vehicle_speed = 20.0
        self.wheel.publish(msg)

    def send_estimate(self, stamp_ns, theta, valid=True):
        from abs_graph.stamps import ns_to_stamp
        msg = self.types[1]()
        msg.header.stamp = ns_to_stamp(stamp_ns)
        msg.theta_hat = theta
        msg.vehicle_speed_hat = 20.0
        msg.valid = valid
        self.estimate.publish(msg)

    def wait_for(self, count, what):
        self.graph.spin_until(lambda: len(self.received) >= count, timeout=30, what=what)

    def references(self):
        from abs_graph.stamps import stamp_to_ns
        return [(stamp_to_ns(m.header.stamp), m.slip_ratio) for m in self.received]


def _start(graph, *extra):
    node = graph.start(MAPPING, args=["--ros-args", "--params-file", str(CONFIG), *extra])
    probe = Probe(graph)
    probe.wait_connected()
    return node, probe


@pytest.mark.graph
def test_one_reference_per_estimate_paired_by_stamp_in_either_order(ros_graph):
    node, probe = _start(ros_graph)
    # Lockstep order (wheel_state first), then the estimate first, then a missing wheel_state.
    probe.send_wheel(0, 130.0)
    probe.send_estimate(0, 0.425)
    probe.send_wheel(1 * MS, 100.0)
    probe.send_estimate(1 * MS, 1.667)
    probe.send_estimate(2 * MS, 8.0)
    probe.send_wheel(2 * MS, 60.0)
    probe.send_estimate(3 * MS, 4.0)      # its wheel_state never comes ...
    probe.send_wheel(4 * MS, 30.0)        # ... which this one shows
    probe.send_estimate(4 * MS, 4.0)
    probe.send_estimate(4 * MS, 4.0)      # duplicate: dropped
    probe.wait_for(5, "five slip references")
    probe.send_wheel(5 * MS, 30.0)
    probe.send_estimate(5 * MS, 1.0)
    probe.wait_for(6, "the sixth slip reference")
    assert probe.references() == [(0, _expected(0.425, 130.0)), (1 * MS, _expected(1.667, 100.0)),
                                  (2 * MS, _expected(8.0, 60.0)), (3 * MS, SETTINGS.fallback_slip_ratio),
                                  (4 * MS, _expected(4.0, 30.0)), (5 * MS, _expected(1.0, 30.0))]
    assert ros_graph.stop(node) == 0


@pytest.mark.graph
def test_fallback_while_invalid_and_for_nan_inputs(ros_graph):
    node, probe = _start(ros_graph, "-p", "fallback_slip_ratio:=0.05",
                         "-p", "conservative_reference:=false")
    cases = [(1.0, 80.0, False), (math.nan, 80.0, True), (1.0, math.nan, True),
             (math.inf, 80.0, True), (1.0, 80.0, True)]
    for k, (theta, omega, valid) in enumerate(cases):
        probe.send_wheel(k * MS, omega)
        probe.send_estimate(k * MS, theta, valid)
    probe.wait_for(len(cases), "one reference per estimate")
    slips = [slip for _, slip in probe.references()]
    assert slips == [0.05, 0.05, 0.05, 0.05, _expected(1.0, 80.0)]
    assert not any(math.isnan(s) for s in slips)
    assert ros_graph.stop(node) == 0
    assert "non-finite input" in node.stderr() + node.stdout()


@pytest.mark.graph
def test_the_fallback_set_while_running_is_the_next_fallback_and_the_clip_is_read_only(
        ros_graph):
    node, probe = _start(ros_graph)
    probe.send_wheel(0, 80.0)
    probe.send_estimate(0, math.nan)
    probe.wait_for(1, "the first reference")
    (result,) = ros_graph.set_parameters("mapping", {"fallback_slip_ratio": 0.04})
    assert result.successful, result.reason
    probe.send_wheel(1 * MS, 80.0)
    probe.send_estimate(1 * MS, math.nan)
    probe.wait_for(2, "the second reference")
    assert [slip for _, slip in probe.references()] == [SETTINGS.fallback_slip_ratio, 0.04]
    refused = {"fallback_slip_ratio": (0.95, "clip range"),   # above slip_ratio_max 0.9
               "slip_ratio_max": (0.5, "slip_ratio_max"),
               "weights_file": ("/tmp/other.npz", "weights_file")}
    for name, (value, reason) in refused.items():
        (result,) = ros_graph.set_parameters("mapping", {name: value})
        assert not result.successful and reason in result.reason, (name, result.reason)
    assert ros_graph.get_parameters("mapping", "fallback_slip_ratio") == [0.04]
    assert ros_graph.stop(node) == 0


@pytest.mark.graph
def test_run_status_ends_the_node_with_exit_code_0(ros_graph):
    node, probe = _start(ros_graph)
    node.expected_exit = True
    probe.status.publish(probe.types[2](steps=3, reason=0))
    assert node.wait(timeout=30) == 0
    assert "run ended" in node.stderr() + node.stdout()


def _refused(ros_graph, *args):
    node = ros_graph.start(MAPPING, args=["--ros-args", *args])
    node.expected_exit = True
    assert node.wait(timeout=60) == 2
    return node.stderr()


@pytest.mark.graph
def test_missing_weights_file_refuses_to_start_with_the_retrain_hint(ros_graph, tmp_path):
    missing = tmp_path / "missing.npz"
    message = _refused(ros_graph, "-p", f"weights_file:={missing}")
    assert "not found" in message and f"train_mapping --out {missing}" in message


@pytest.mark.graph
def test_corrupt_weights_file_refuses_to_start_with_the_retrain_hint(ros_graph, tmp_path):
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(shipped_weights_path().read_bytes()[:3000])
    message = _refused(ros_graph, "-p", f"weights_file:={corrupt}")
    assert "corrupt" in message and f"train_mapping --out {corrupt}" in message


@pytest.mark.graph
def test_weights_for_another_tyre_refuse_to_start_naming_the_fix(ros_graph):
    message = _refused(ros_graph, "-p", "tire.mu_static:=1.5")
    assert "other plant parameters" in message
    assert "--param tire.mu_static=1.5" in message and "weights_file:=PATH" in message


@pytest.mark.graph
@pytest.mark.parametrize("override, reason", [("fallback_slip_ratio:=0.01", "outside the clip range"),
                                              ("slip_ratio_max:=1.5", "slip_ratio_max"),
                                              ("pairing_buffer_size:=0", "pairing_buffer_size")])
def test_bad_parameters_refuse_to_start(ros_graph, override, reason):
    message = _refused(ros_graph, "-p", override)
    assert "bad parameter" in message and reason in message


@pytest.mark.unit
def test_shipped_yaml_holds_the_node_defaults():
    from abs_mapping.mapping_node import NODE_PARAMETERS
    shipped = yaml.safe_load(CONFIG.read_text())["mapping"]["ros__parameters"]
    assert shipped == {name: default for name, default, _, _ in NODE_PARAMETERS}
