"""The controller node in a real process (both variants): pairing, fallback, NaN, replay reset,
one command per wheel_state, remapping, diagnostics, lifecycle, run_status, bad parameters.

The commands the node publishes are compared with the ROS-free core fed the same inputs, so
these tests check the shell (messages, parameters, time), not the control law again.
"""

from __future__ import annotations

import math
import os
import signal
import time

import pytest
import yaml

from support.ros_harness import REPO

from abs_controller.command_stage import FALLBACK, LATEST, PAIRED
from abs_controller.controller_node import PARAMETERS
from abs_controller.lifecycle_controller_node import LIFECYCLE_PARAMETERS
from abs_controller.laws import build_command_stage, retune_command_stage
from abs_controller.slip_control import SlipController
from abs_graph.kinematics import slip_ratio

PLAIN = ("abs_controller", "controller_node")
MANAGED = ("abs_controller", "lifecycle_controller_node")
CONFIG = REPO / "abs_controller" / "config" / "controller.yaml"
MS = 1_000_000
RADIUS_M = 0.25
SPEED_M_S = 20.0
DEFAULTS = {name: default for name, default, _, _ in PARAMETERS}
DIAGNOSTIC_WARN = b"\x01"  # diagnostic_msgs/DiagnosticStatus.WARN (a byte in rclpy)


def omega_of(k: int) -> float:
    """A wheel slowing from free rolling: slip 0 -> 0.2 over the samples."""
    return (1.0 - min(0.01 * k, 0.2)) * SPEED_M_S / RADIUS_M


def reference_of(k: int) -> float:
    return 0.12 + 0.0005 * k


class Probe:
    """Publishers of the node's inputs; collectors of its commands and diagnostics."""

    def __init__(self, graph, wheel_topic="wheel_state", command_topic="brake_command"):
        from diagnostic_msgs.msg import DiagnosticArray
        from abs_msgs.msg import BrakeCommand, RunStatus, SlipReference, WheelState
        self.graph = graph
        self.WheelState, self.SlipReference, self.RunStatus = WheelState, SlipReference, RunStatus
        self.wheel = graph.publisher(WheelState, wheel_topic)
        self.reference = graph.publisher(SlipReference, "slip_reference")
        self.status = graph.publisher(RunStatus, "run_status")
        self.command_sub, self.commands = graph.collect(BrakeCommand, command_topic)
        self.diagnostics_sub, self.diagnostics = graph.collect(DiagnosticArray, "/diagnostics")

    def wait_connected(self):
        for publisher in (self.wheel, self.reference, self.status):
            self.graph.wait_for_subscribers(publisher, 1, timeout=30)
        self.graph.wait_for_publishers(self.command_sub, 1, timeout=30)

    def send_wheel(self, stamp_ns, omega, speed=SPEED_M_S, pressure=50.0):
        from abs_graph.stamps import ns_to_stamp
        msg = self.WheelState(omega=omega, brake_pressure=pressure, vehicle_speed=speed)
        msg.header.stamp = ns_to_stamp(stamp_ns)
        self.wheel.publish(msg)

    def send_reference(self, stamp_ns, slip):
        from abs_graph.stamps import ns_to_stamp
        msg = self.SlipReference(slip_ratio=slip)
        msg.header.stamp = ns_to_stamp(stamp_ns)
        self.reference.publish(msg)

    def wait_for(self, count, what="commands"):
        self.graph.spin_until(lambda: len(self.commands) >= count, timeout=30,
                              what=lambda: f"{count} {what} (have {len(self.commands)})")

    def exchange(self, stamp_ns, omega, reference, speed=SPEED_M_S, duplicate_wheel=False):
        """One lockstep step, as the plant and the mapping would make it: the wheel_state, then
        its slip_reference (None: none), then wait for the command.  Paced like this because
        the graph QoS keeps the last 10 messages: a burst of more would lose some."""
        expected = len(self.commands) + 1
        self.send_wheel(stamp_ns, omega, speed)
        if duplicate_wheel:
            self.send_wheel(stamp_ns, omega, speed)
        if reference is not None:
            self.send_reference(stamp_ns, reference)
        self.wait_for(expected)

    def settle(self, seconds=0.3):
        """Spin a while so that anything still in flight arrives (used before counting)."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.graph.spin_once(0.02)

    def command_pairs(self):
        from abs_graph.stamps import stamp_to_ns
        return [(stamp_to_ns(m.header.stamp), m.pressure_rate) for m in self.commands]

    def last_diagnostics(self) -> dict:
        status = self.diagnostics[-1].status[0]
        return {"level": status.level, "message": status.message,
                **{kv.key: kv.value for kv in status.values}}


def start(graph, what=PLAIN, *extra, wheel_topic="wheel_state", command_topic="brake_command"):
    node = graph.start(what, args=["--ros-args", "--params-file", str(CONFIG), *extra])
    probe = Probe(graph, wheel_topic, command_topic)
    probe.wait_connected()
    return node, probe


def core(**overrides):
    return build_command_stage({**DEFAULTS, **overrides})


@pytest.mark.graph
def test_one_command_per_wheel_state_paired_by_stamp_and_equal_to_the_core(ros_graph):
    node, probe = start(ros_graph)
    stage = core()
    expected = []
    for k in range(40):
        # The graph's order: the wheel_state first, its slip_reference after it; at k = 20 the
        # wheel_state comes twice (the duplicate is dropped).
        probe.exchange(k * MS, omega_of(k), reference_of(k), duplicate_wheel=k == 20)
        expected += stage.on_wheel_state(k * MS, omega_of(k), 50.0, SPEED_M_S, 0.0)
        expected += stage.on_slip_reference(k * MS, reference_of(k), 0.0)
    probe.settle()
    assert all(o.reference_source == PAIRED for o in expected)
    assert probe.command_pairs() == [(o.stamp_ns, o.pressure_rate_bar_s) for o in expected]
    assert ros_graph.stop(node) == 0
    assert "duplicate wheel_state" in node.stderr() + node.stdout()


@pytest.mark.graph
def test_missing_slip_reference_uses_the_fallback_slip(ros_graph):
    node, probe = start(ros_graph, PLAIN, "-p", "reference_wait_s:=0.05",
                        "-p", "diagnostics_period_s:=0.005")
    direct = SlipController(core().controller.law)
    expected = []
    for k in range(12):
        probe.exchange(k * MS, omega_of(k), None)
        expected.append(direct.step(slip_ratio(SPEED_M_S, omega_of(k), RADIUS_M), None,
                                    SPEED_M_S, 0.0 if k == 0 else 1e-3, 50.0))
    assert [u for _, u in probe.command_pairs()] == expected
    assert all(math.isfinite(u) for u in expected)
    ros_graph.spin_until(lambda: len(probe.diagnostics) >= 2, timeout=30, what="diagnostics")
    diag = probe.last_diagnostics()
    assert int(diag[FALLBACK]) >= 10 and int(diag["reference_missing"]) == int(diag[FALLBACK])
    assert diag["level"] == DIAGNOSTIC_WARN
    assert ros_graph.stop(node) == 0
    assert "fallback slip" in node.stderr() + node.stdout()


@pytest.mark.graph
def test_nan_inputs_give_finite_held_commands_and_are_counted(ros_graph):
    node, probe = start(ros_graph, PLAIN, "-p", "diagnostics_period_s:=0.005")
    for k in range(14):
        omega, speed, reference = omega_of(k), SPEED_M_S, reference_of(k)
        if k == 5:
            omega = math.nan
        elif k == 6:
            speed = math.inf
        elif k == 7:
            reference = math.nan                        # a NaN reference: fallback slip
        probe.exchange(k * MS, omega, reference, speed)
    commands = [u for _, u in probe.command_pairs()]
    assert all(math.isfinite(u) for u in commands)
    assert commands[4] > 0.0 and commands[5] == 0.0 and commands[6] == 0.0  # never raise blind
    ros_graph.spin_until(lambda: probe.diagnostics and int(
        probe.last_diagnostics()["commands"]) >= 11, timeout=30, what="diagnostics")
    diag = probe.last_diagnostics()
    assert int(diag["rejected_samples"]) == 2
    assert int(diag["invalid_references"]) == 1
    assert ros_graph.stop(node) == 0


def send_speed_estimate(graph, publisher, stamp_ns, speed, slip_scale=1.0, valid=True):
    from abs_graph.stamps import ns_to_stamp
    from abs_msgs.msg import SpeedEstimate
    msg = SpeedEstimate(vehicle_speed=speed, vehicle_speed_std=0.1, slip_scale=slip_scale,
                        valid=valid)
    msg.header.stamp = ns_to_stamp(stamp_ns)
    publisher.publish(msg)


def speed_publisher(graph):
    from abs_msgs.msg import SpeedEstimate
    return graph.publisher(SpeedEstimate, "speed_estimate")


@pytest.mark.graph
@pytest.mark.parametrize("what", [PLAIN, MANAGED], ids=["plain", "lifecycle"])
def test_without_a_speed_sensor_the_estimate_of_the_stamp_brakes_like_the_measured_speed(
        ros_graph, what):
    """wheel_state.vehicle_speed NaN, speed_estimate with the true speed: the commands are the
    core's with the speed measured (and no estimate), the probe's slip_scale applied."""
    node, probe = start(ros_graph, what, "-p", "expected_speed_estimate_publishers:=1",
                        "-p", "diagnostics_period_s:=0.005")
    speed = speed_publisher(ros_graph)
    ros_graph.wait_for_subscribers(speed, 1, timeout=30)
    measured = core()
    expected = []
    for k in range(25):
        scale = 0.5 if k >= 20 else 1.0
        wanted = len(probe.commands) + 1
        # The graph's order: wheel_state, speed_estimate (estimator), slip_reference (mapping).
        probe.send_wheel(k * MS, omega_near_reference(k), speed=math.nan)
        send_speed_estimate(ros_graph, speed, k * MS, SPEED_M_S, slip_scale=scale)
        probe.send_reference(k * MS, reference_of(k))
        probe.wait_for(wanted)
        expected += measured.on_wheel_state(k * MS, omega_near_reference(k), 50.0, SPEED_M_S,
                                            0.0)
        expected += measured.on_slip_reference(k * MS, scale * reference_of(k), 0.0)
    assert probe.command_pairs() == _pairs(expected)
    assert any(u > 0.0 for _, u in probe.command_pairs())          # it brakes
    probe.status.publish(probe.RunStatus(detail="end"))  # the last /diagnostics, then exit
    assert node.wait(timeout=30) == 0
    probe.settle()
    diag = probe.last_diagnostics()
    assert (diag["speed_source"], diag["speed_estimated"], diag["speed_measured"],
            diag["speed_none"], diag["probe_samples"]) == ("auto", "25", "0", "0", "5")
    assert diag["rejected_samples"] == "0"


@pytest.mark.graph
@pytest.mark.parametrize("what", [PLAIN, MANAGED], ids=["plain", "lifecycle"])
def test_by_default_speed_estimate_is_not_read_and_nothing_waits_for_it(ros_graph, what):
    """expected_speed_estimate_publishers 0 (a stack with only wheel_state and slip_reference):
    no subscription, a NaN speed is held as today, a measured one gives today's commands."""
    node, probe = start(ros_graph, what, "-p", "diagnostics_period_s:=0.005")
    speed = speed_publisher(ros_graph)
    probe.settle(0.5)
    assert speed.get_subscription_count() == 0
    assert ros_graph.node.count_subscribers("speed_estimate") == 0
    stage = core()
    expected = []
    for k in range(12):
        vehicle_speed = math.nan if k >= 8 else SPEED_M_S
        send_speed_estimate(ros_graph, speed, k * MS, SPEED_M_S, slip_scale=0.5)
        probe.exchange(k * MS, omega_of(k), reference_of(k), speed=vehicle_speed)
        expected += stage.on_wheel_state(k * MS, omega_of(k), 50.0, vehicle_speed, 0.0)
        expected += stage.on_slip_reference(k * MS, reference_of(k), 0.0)
    assert probe.command_pairs() == _pairs(expected)
    assert [o.speed_source for o in expected] == ["speed_measured"] * 8 + ["speed_none"] * 4
    probe.status.publish(probe.RunStatus(detail="end"))
    assert node.wait(timeout=30) == 0
    probe.settle()
    diag = probe.last_diagnostics()
    assert (diag["speed_measured"], diag["speed_none"], diag["speed_estimated"],
            diag["probe_samples"], diag["rejected_samples"]) == ("8", "4", "0", "0", "4")


@pytest.mark.graph
def test_stamps_going_backwards_reset_the_controller(ros_graph):
    node, probe = start(ros_graph)
    for k in list(range(30)) + list(range(10)):
        probe.exchange(k * MS, omega_of(k), reference_of(k))
    pairs = probe.command_pairs()
    assert [s for s, _ in pairs] == [k * MS for k in list(range(30)) + list(range(10))]
    # After the reset the replay is answered exactly like the first pass.
    assert [u for _, u in pairs[30:]] == [u for _, u in pairs[:10]]
    assert ros_graph.stop(node) == 0
    assert "went back" in node.stderr() + node.stdout()


@pytest.mark.graph
def test_topics_can_be_remapped(ros_graph):
    node, probe = start(ros_graph, PLAIN, "-r", "wheel_state:=other_wheel_state",
                        "-r", "brake_command:=other_command", wheel_topic="other_wheel_state",
                        command_topic="other_command")
    for k in range(5):
        probe.exchange(k * MS, omega_of(k), reference_of(k))
    assert [s for s, _ in probe.command_pairs()] == [k * MS for k in range(5)]
    assert ros_graph.node.count_publishers("brake_command") == 0
    assert ros_graph.stop(node) == 0


@pytest.mark.graph
def test_diagnostics_are_published_in_sim_time(ros_graph):
    node, probe = start(ros_graph, PLAIN, "-p", "diagnostics_period_s:=0.01")
    for k in range(45):
        probe.exchange(k * MS, omega_of(k), reference_of(k))
    ros_graph.spin_until(lambda: len(probe.diagnostics) >= 4, timeout=30, what="diagnostics")
    probe.settle()
    from abs_graph.stamps import stamp_to_ns
    assert [stamp_to_ns(d.header.stamp) for d in probe.diagnostics] == [10 * MS, 20 * MS,
                                                                        30 * MS, 40 * MS]
    diag = probe.last_diagnostics()
    assert float(diag["command_rate_hz_sim"]) == pytest.approx(1000.0)
    assert diag["controller_type"] == "dafc"
    for key in ("rejected_samples", FALLBACK, LATEST, "saturated_samples", "adaptation_norm",
                "adaptation_bound"):
        assert key in diag
    assert float(diag["adaptation_norm"]) <= float(diag["adaptation_bound"])
    assert ros_graph.stop(node) == 0


@pytest.mark.graph
@pytest.mark.parametrize("controller_type", ["bang_bang", "pid"])
def test_controller_type_selects_the_law(ros_graph, controller_type):
    node, probe = start(ros_graph, PLAIN, "-p", f"controller_type:={controller_type}")
    stage = core(controller_type=controller_type)
    expected = []
    for k in range(10):
        probe.exchange(k * MS, omega_of(k), reference_of(k))
        expected += stage.on_wheel_state(k * MS, omega_of(k), 50.0, SPEED_M_S, 0.0)
        expected += stage.on_slip_reference(k * MS, reference_of(k), 0.0)
    assert [u for _, u in probe.command_pairs()] == [o.pressure_rate_bar_s for o in expected]
    assert ros_graph.stop(node) == 0


@pytest.mark.graph
@pytest.mark.parametrize("what", [PLAIN, MANAGED], ids=["plain", "lifecycle"])
def test_run_status_ends_the_node_with_exit_code_0(ros_graph, what):
    node, probe = start(ros_graph, what)
    node.expected_exit = True
    probe.status.publish(probe.RunStatus(steps=3, reason=0, detail="stopped"))
    assert node.wait(timeout=30) == 0
    assert "run_status received" in node.stderr() + node.stdout()


@pytest.mark.graph
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_signals_end_the_node_cleanly(ros_graph, sig):
    node, _ = start(ros_graph)
    node.expected_exit = True
    os.killpg(node.pid, sig)
    assert node.wait(timeout=30) == 0


@pytest.mark.graph
def test_lifecycle_autostart_answers_at_once(ros_graph):
    node, probe = start(ros_graph, MANAGED)
    stage = core()
    expected = []
    for k in range(10):
        probe.exchange(k * MS, omega_of(k), reference_of(k))
        expected += stage.on_wheel_state(k * MS, omega_of(k), 50.0, SPEED_M_S, 0.0)
        expected += stage.on_slip_reference(k * MS, reference_of(k), 0.0)
    assert probe.command_pairs() == [(o.stamp_ns, o.pressure_rate_bar_s) for o in expected]
    assert ros_graph.stop(node) == 0


@pytest.mark.graph
def test_lifecycle_transitions_through_the_change_state_service(ros_graph):
    from lifecycle_msgs.msg import State, Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    node = ros_graph.start(MANAGED, args=["--ros-args", "--params-file", str(CONFIG),
                                          "-p", "autostart:=false"])
    change = ros_graph.node.create_client(ChangeState, "controller/change_state")
    get = ros_graph.node.create_client(GetState, "controller/get_state")
    ros_graph.spin_until(lambda: change.service_is_ready() and get.service_is_ready(),
                         timeout=30, what="the lifecycle services")

    def state():
        return ros_graph.call(get, GetState.Request()).current_state.id

    def transition(transition_id):
        assert ros_graph.call(change, ChangeState.Request(
            transition=Transition(id=transition_id))).success

    assert state() == State.PRIMARY_STATE_UNCONFIGURED
    transition(Transition.TRANSITION_CONFIGURE)
    assert state() == State.PRIMARY_STATE_INACTIVE
    probe = Probe(ros_graph)
    probe.wait_connected()
    probe.send_wheel(0, omega_of(0))          # inactive: not answered
    probe.send_reference(0, reference_of(0))
    probe.settle(0.5)
    assert probe.commands == []
    transition(Transition.TRANSITION_ACTIVATE)
    assert state() == State.PRIMARY_STATE_ACTIVE
    probe.exchange(1 * MS, omega_of(1), reference_of(1))
    assert [s for s, _ in probe.command_pairs()] == [1 * MS]
    transition(Transition.TRANSITION_DEACTIVATE)
    probe.send_wheel(2 * MS, omega_of(2))
    probe.send_reference(2 * MS, reference_of(2))
    probe.settle(0.5)
    assert len(probe.commands) == 1
    transition(Transition.TRANSITION_CLEANUP)
    assert state() == State.PRIMARY_STATE_UNCONFIGURED
    assert ros_graph.stop(node) == 0


def _pairs(outputs):
    return [(o.stamp_ns, o.pressure_rate_bar_s) for o in outputs]


def omega_near_reference(k: int) -> float:
    """A wheel whose slip wobbles around reference_of(k): the law acts unsaturated."""
    return (1.0 - reference_of(k) - 0.003 * math.sin(0.5 * k)) * SPEED_M_S / RADIUS_M


def _feed(stage, k, reference):
    outputs = stage.on_wheel_state(k * MS, omega_near_reference(k), 50.0, SPEED_M_S, 0.0)
    return outputs + stage.on_slip_reference(k * MS, reference, 0.0)


@pytest.mark.graph
@pytest.mark.parametrize("what", [PLAIN, MANAGED], ids=["plain", "lifecycle"])
def test_gains_set_while_running_change_the_next_command_as_in_the_retuned_core(ros_graph,
                                                                                what):
    node, probe = start(ros_graph, what)
    change = {"dafc.slip_error_gain_per_s2": 900.0, "dafc.adaptation_rate_per_s3": 2e5,
              "fallback_slip_ratio": 0.15}
    retuned, untouched = core(), core()
    expected, unchanged = [], []
    for k in range(30):
        if k == 15:
            results = ros_graph.set_parameters("controller", change)
            assert all(r.successful for r in results), [r.reason for r in results]
            values = dict(DEFAULTS)
            for name, value in change.items():  # the service sets one parameter at a time
                values[name] = value
                retune_command_stage(retuned, values)()
        # At k = 20 the reference is NaN: the command tracks the (new) fallback slip.
        reference = math.nan if k == 20 else reference_of(k)
        probe.exchange(k * MS, omega_near_reference(k), reference)
        expected += _feed(retuned, k, reference)
        unchanged += _feed(untouched, k, reference)
    assert probe.command_pairs() == _pairs(expected)
    assert _pairs(expected)[:15] == _pairs(unchanged)[:15]
    assert all(a != b for a, b in zip(_pairs(expected)[15:], _pairs(unchanged)[15:]))
    assert ros_graph.get_parameters("controller", *change) == list(change.values())
    probe.status.publish(probe.RunStatus(detail="end"))  # the last /diagnostics, then exit
    assert node.wait(timeout=30) == 0
    probe.settle()
    diagnostics = probe.last_diagnostics()
    assert diagnostics["parameter_changes"] == "3"   # one set_parameters call per name
    assert diagnostics["last_parameter_change"] == "fallback_slip_ratio=0.15"
    assert "parameter change applied: dafc.slip_error_gain_per_s2=900.0" in node.stderr()


@pytest.mark.graph
@pytest.mark.parametrize("what", [PLAIN, MANAGED], ids=["plain", "lifecycle"])
def test_what_shapes_the_graph_and_bad_values_are_refused_with_a_reason(ros_graph, what):
    node, probe = start(ros_graph, what)
    refused = {
        "controller_type": ("pid", "controller_type"),
        "lockstep": (False, "lockstep"),
        "expected_subscribers": (3, "expected_subscribers"),
        "wheel_radius_m": (0.3, "wheel_radius_m"),
        "dafc.slip_error_gain_per_s2": (-1.0, "out of range"),
        "fallback_slip_ratio": ("high", "type"),
        # Each value is in range, the set is not: the law's own check refuses it.
        "dafc.slip_error_centres": ([0.1, 0.0, -0.1], "increasing"),
    }
    for name, (value, reason) in refused.items():
        (result,) = ros_graph.set_parameters("controller", {name: value})
        assert not result.successful, name
        assert reason in result.reason, (name, result.reason)
    assert ros_graph.get_parameters("controller", *refused) == [
        DEFAULTS[name] for name in refused]
    stage = core()
    expected = []
    for k in range(5):  # nothing changed: the commands are the untouched core's
        probe.exchange(k * MS, omega_near_reference(k), reference_of(k))
        expected += _feed(stage, k, reference_of(k))
    assert probe.command_pairs() == _pairs(expected)
    assert ros_graph.stop(node) == 0


@pytest.mark.graph
def test_the_lifecycle_controller_takes_new_values_from_cleanup_set_configure(ros_graph):
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    node, probe = start(ros_graph, MANAGED)
    change = ros_graph.node.create_client(ChangeState, "controller/change_state")

    def transition(transition_id):
        assert ros_graph.call(change, ChangeState.Request(
            transition=Transition(id=transition_id))).success

    pid = {"controller_type": "pid", "pid.proportional_per_s2": 5000.0}
    (result,) = ros_graph.set_parameters("controller", {"controller_type": "pid"})
    assert not result.successful and "clean up" in result.reason  # configured: refused
    transition(Transition.TRANSITION_DEACTIVATE)
    transition(Transition.TRANSITION_CLEANUP)
    results = ros_graph.set_parameters("controller", pid)
    assert all(r.successful for r in results), [r.reason for r in results]
    transition(Transition.TRANSITION_CONFIGURE)
    transition(Transition.TRANSITION_ACTIVATE)
    probe.wait_connected()
    stage = core(**pid)
    expected = []
    for k in range(10):
        probe.exchange(k * MS, omega_near_reference(k), reference_of(k))
        expected += _feed(stage, k, reference_of(k))
    assert probe.command_pairs() == _pairs(expected)
    assert _pairs(expected) != _pairs([o for k in range(10)
                                       for o in _feed(core(), k, reference_of(k))])
    assert ros_graph.stop(node) == 0


@pytest.mark.graph
@pytest.mark.parametrize("what", [PLAIN, MANAGED], ids=["plain", "lifecycle"])
@pytest.mark.parametrize("bad", ["controller_type:=fuzzy", "wheel_radius_m:=-0.3",
                                 "dafc.slip_error_centres:=[0.1, 0.0]",
                                 "speed_source:=estimated", "speed_source:=radar"])
def test_bad_parameters_refuse_to_start_with_exit_code_2(ros_graph, what, bad):
    node = ros_graph.start(what, args=["--ros-args", "-p", bad])
    node.expected_exit = True
    assert node.wait(timeout=60) == 2
    assert bad.split(":=")[0].split(".")[-1] in node.stderr()


def _flatten(tree, prefix=""):
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from _flatten(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


@pytest.mark.unit
def test_shipped_yaml_holds_exactly_the_declared_defaults():
    shipped = dict(_flatten(yaml.safe_load(CONFIG.read_text())["controller"]["ros__parameters"]))
    declared = {name: default for name, default, _, _ in PARAMETERS + LIFECYCLE_PARAMETERS}
    assert shipped == declared


@pytest.mark.slow
def test_closes_the_loop_with_the_plant_node_until_the_stop(ros_graph):
    """With the real plant node and no mapping (lockstep off: every sample tracks the fallback
    slip), the controller answers every sample, the plant stops the car, both exit 0."""
    from abs_graph.qos import recorder_qos
    from abs_msgs.msg import BrakeCommand, RunStatus
    controller = ros_graph.start(PLAIN, args=["--ros-args", "--params-file", str(CONFIG),
                                              "-p", "lockstep:=false"])
    _, commands = ros_graph.collect(BrakeCommand, "brake_command", recorder_qos())
    _, statuses = ros_graph.collect(RunStatus, "run_status", recorder_qos())
    ros_graph.wait_for_matched("brake_command", publishers=1, subscribers=1)
    plant = ros_graph.start(("abs_plant", "plant_node"), args=[
        "--ros-args", "-p", "scenario:=dry", "-p", "expected_wheel_state_subscribers:=1",
        "-p", "expected_run_status_subscribers:=2"])
    controller.expected_exit = plant.expected_exit = True
    assert plant.wait(timeout=240) == 0
    assert controller.wait(timeout=30) == 0
    ros_graph.spin_until(lambda: statuses and len(commands) >= statuses[0].steps, timeout=30,
                         what="the run status and every command")
    assert statuses[0].reason == RunStatus.REASON_STOPPED
    assert len(commands) == statuses[0].steps
    assert all(math.isfinite(c.pressure_rate) for c in commands)


@pytest.mark.graph
def test_inputs_are_subscribed_only_once_the_command_has_its_readers(ros_graph):
    from abs_msgs.msg import BrakeCommand
    node = ros_graph.start(PLAIN, args=["--ros-args", "--params-file", str(CONFIG),
                                        "-p", "expected_subscribers:=2"])
    ros_graph.collect(BrakeCommand, "brake_command")                 # the first reader
    ros_graph.wait_for_matched("brake_command", publishers=1, subscribers=1)
    probe_settle = time.monotonic() + 0.5
    while time.monotonic() < probe_settle:
        ros_graph.spin_once(0.02)
    assert ros_graph.node.count_subscribers("wheel_state") == 0
    ros_graph.collect(BrakeCommand, "brake_command")                 # the second reader
    ros_graph.wait_for_matched("wheel_state", subscribers=1)
    ros_graph.wait_for_matched("slip_reference", subscribers=1)
    assert ros_graph.stop(node) == 0


@pytest.mark.graph
def test_inputs_wait_for_the_diagnostics_readers_too(ros_graph):
    # run_stack wires expected_diagnostics_subscribers:=1 (the recorder): a fast start must not
    # publish the first /diagnostics before the recorder is matched.
    from abs_msgs.msg import BrakeCommand
    from diagnostic_msgs.msg import DiagnosticArray
    node = ros_graph.start(PLAIN, args=["--ros-args", "--params-file", str(CONFIG),
                                        "-p", "expected_diagnostics_subscribers:=1"])
    ros_graph.collect(BrakeCommand, "brake_command")
    ros_graph.wait_for_matched("brake_command", publishers=1, subscribers=1)
    probe_settle = time.monotonic() + 0.5
    while time.monotonic() < probe_settle:
        ros_graph.spin_once(0.02)
    assert ros_graph.node.count_subscribers("wheel_state") == 0
    ros_graph.collect(DiagnosticArray, "/diagnostics")
    ros_graph.wait_for_matched("wheel_state", subscribers=1)
    ros_graph.wait_for_matched("slip_reference", subscribers=1)
    assert ros_graph.stop(node) == 0
