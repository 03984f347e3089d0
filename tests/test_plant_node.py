"""The plant node in its own process (docs/design.md §6): lockstep determinism under load, bad and
wrong-stamp commands, the re-send/timeout error, free-running mode, bad scenarios, parameters."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
import yaml

from support.ros_harness import HELPERS, REPO

PLANT = ("abs_plant", "plant_node")
CONFIG = REPO / "abs_plant" / "config" / "plant.yaml"
SCRIPTED_CONTROLLER = HELPERS / "scripted_controller.py"
PERIOD_NS = 1_000_000


def stamp_ns(msg):
    from abs_graph import stamps
    return stamps.stamp_to_ns(msg.header.stamp)


def plant_args(*params):
    args = ["--ros-args", "--params-file", str(CONFIG)]
    for param in params:
        args += ["-p", param]
    return args


def run_with_scripted_controller(graph):
    """Run dry to the stop against the scripted controller; returns (states, status, exit code)."""
    from abs_graph.qos import recorder_qos
    from abs_msgs.msg import PlantState, RunStatus
    # Keep-all, like the recorder: the probe spins slower than the graph steps.
    _, states = graph.collect(PlantState, "plant_state", recorder_qos())
    _, statuses = graph.collect(RunStatus, "run_status")
    graph.start(SCRIPTED_CONTROLLER).expected_exit = True  # it exits on run_status
    plant = graph.start(PLANT, plant_args("expected_wheel_state_subscribers:=1",
                                          "expected_plant_state_subscribers:=1",
                                          "expected_run_status_subscribers:=2"))
    plant.expected_exit = True
    graph.spin_until(lambda: bool(statuses), timeout=120.0, what="run_status")
    graph.spin_until(lambda: len(states) >= statuses[0].steps, timeout=30.0,
                     what=lambda: f"{statuses[0].steps} plant_state samples (have {len(states)})")
    code = plant.wait(30.0)
    rows = [(stamp_ns(s), s.vehicle_speed, s.omega, s.slip_ratio, s.bristle_deflection,
             s.brake_pressure, s.theta, s.friction_coefficient, s.distance) for s in states]
    # A sample the controller missed (its reader not matched yet, a loaded machine) is re-sent
    # after command_timeout_s: the same message again, which is all a repeated stamp may be.
    unique = [row for k, row in enumerate(rows) if k == 0 or row[0] != rows[k - 1][0]]
    repeats = [row for k, row in enumerate(rows) if k > 0 and row[0] == rows[k - 1][0]]
    assert all(row in unique for row in repeats)
    return unique, statuses[0], code


@pytest.mark.slow
def test_lockstep_is_identical_twice_once_with_the_machine_loaded(ros_graph):
    from abs_msgs.msg import RunStatus
    first, status, code = run_with_scripted_controller(ros_graph)
    assert code == 0 and status.reason == RunStatus.REASON_STOPPED
    assert status.steps == len(first) > 1000
    assert [row[0] for row in first] == [k * PERIOD_NS for k in range(len(first))]
    assert first[-1][1] <= 0.5 < first[-2][1]
    ros_graph.stop_all()

    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        second, _, code = run_with_scripted_controller(ros_graph)
    finally:
        busy.kill()
        busy.wait()
    assert code == 0
    assert second == first


class ProbeController:
    """The test answers the plant itself: one probe publisher and the received samples."""

    def __init__(self, graph, *params):
        from abs_graph.qos import recorder_qos
        from abs_msgs.msg import BrakeCommand, PlantState, RunStatus, WheelState
        self.graph = graph
        self.command_type = BrakeCommand
        self.publisher = graph.publisher(BrakeCommand, "brake_command")
        _, self.wheel = graph.collect(WheelState, "wheel_state", recorder_qos())
        _, self.truth = graph.collect(PlantState, "plant_state", recorder_qos())
        _, self.status = graph.collect(RunStatus, "run_status")
        self.plant = graph.start(PLANT, plant_args("expected_wheel_state_subscribers:=1",
                                                   "expected_plant_state_subscribers:=1", *params))
        self.wait_for_samples(1)

    def wait_for_samples(self, count, timeout=30.0):
        self.graph.spin_until(lambda: min(len(self.wheel), len(self.truth)) >= count, timeout,
                              what=lambda: f"{count} wheel_state samples (have {len(self.wheel)})")

    def answer(self, stamp, pressure_rate):
        from abs_graph import stamps
        command = self.command_type()
        command.header.stamp = stamps.ns_to_stamp(stamp)
        command.pressure_rate = pressure_rate
        self.publisher.publish(command)


@pytest.mark.graph
def test_bad_and_wrong_stamp_commands_are_never_integrated(ros_graph):
    probe = ProbeController(ros_graph)
    # A command for another stamp is ignored whatever its value: not counted as rejected too.
    probe.answer(5 * PERIOD_NS, math.nan)
    ros_graph.spin_until(lambda: "ignored a brake_command stamped 5000000" in probe.plant.stderr()
                         + probe.plant.stdout(), timeout=10.0, what="the wrong-stamp warning")
    assert "rejected non-finite" not in probe.plant.stderr() + probe.plant.stdout()
    # ... and not applied to t_0: no new sample appears.
    probe.answer(6 * PERIOD_NS, 2000.0)
    with pytest.raises(AssertionError):
        probe.wait_for_samples(2, timeout=0.5)
    # NaN is rejected: the plant steps with the pressure held (still 0 bar).
    probe.answer(0, math.nan)
    probe.wait_for_samples(2)
    assert stamp_ns(probe.wheel[1]) == PERIOD_NS
    assert probe.truth[1].brake_pressure == 0.0
    assert all(math.isfinite(v) for v in (probe.truth[1].vehicle_speed, probe.truth[1].omega))
    # Beyond U_max is clipped: 2000 bar/s for 1 ms is 2 bar.
    probe.answer(PERIOD_NS, 1e9)
    probe.wait_for_samples(3)
    assert probe.truth[2].brake_pressure == pytest.approx(2.0, rel=1e-12)
    probe.answer(2 * PERIOD_NS, math.inf)
    probe.wait_for_samples(4)
    assert probe.truth[3].brake_pressure == pytest.approx(2.0, rel=1e-12)
    assert [stamp_ns(m) for m in probe.wheel] == [k * PERIOD_NS for k in range(4)]
    ros_graph.stop(probe.plant)
    log = probe.plant.stderr() + probe.plant.stdout()
    assert log.count("rejected non-finite pressure_rate") == 1  # logged once, then counted
    assert "clipped" in log and "ignored a brake_command stamped 5000000" in log


@pytest.mark.graph
def test_silent_controller_gets_resends_then_the_run_ends_naming_the_topic(ros_graph):
    from abs_msgs.msg import RunStatus
    probe = ProbeController(ros_graph, "command_timeout_s:=0.2", "command_resends:=2",
                            "expected_command_publishers:=0")
    probe.plant.expected_exit = True
    ros_graph.spin_until(lambda: bool(probe.status), timeout=20.0, what="run_status")
    assert probe.plant.wait(10.0) == 1
    status = probe.status[0]
    assert status.reason == RunStatus.REASON_ERROR
    assert "brake_command" in status.detail and "t = 0 ns" in status.detail
    # t_0 sent once and re-sent twice, nothing else.
    assert [stamp_ns(m) for m in probe.wheel] == [0, 0, 0]


@pytest.mark.graph
def test_the_watchdog_set_while_running_takes_effect_and_the_run_shape_is_read_only(ros_graph):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    _, diagnostics = ros_graph.collect(DiagnosticArray, "/diagnostics")
    probe = ProbeController(ros_graph, "expected_command_publishers:=0")
    probe.plant.expected_exit = True
    for name, value in {"scenario": "ice", "period_s": 0.002, "substeps": 5, "mass_kg": 300.0,
                        "expected_wheel_state_subscribers": 0}.items():
        (result,) = ros_graph.set_parameters("plant", {name: value})
        assert not result.successful and name in result.reason, (name, result.reason)
    # t_0 is out and waits for its command (1.5 s by default): from now on 0.2 s, one re-send.
    results = ros_graph.set_parameters("plant", {"command_timeout_s": 0.2, "command_resends": 1})
    assert all(r.successful for r in results), [r.reason for r in results]
    ros_graph.spin_until(lambda: bool(probe.status), timeout=10.0, what="run_status")
    assert probe.plant.wait(10.0) == 1
    assert "after 1 re-sends" in probe.status[0].detail
    assert [stamp_ns(m) for m in probe.wheel] == [0, 0]
    ros_graph.spin_until(lambda: bool(diagnostics), timeout=10.0, what="/diagnostics")
    (status,) = diagnostics[-1].status
    values = {kv.key: kv.value for kv in status.values}
    assert status.name == "plant: quarter-car plant"
    assert status.level == DiagnosticStatus.WARN and "resends" in status.message
    assert (values["resends"], values["parameter_changes"]) == ("1", "2")


@pytest.mark.graph
def test_free_running_steps_on_its_own_holding_the_last_command(ros_graph):
    from abs_msgs.msg import RunStatus
    probe = ProbeController(ros_graph, "mode:=free_running", "real_time_factor:=2.0",
                            "time_limit_s:=0.3")
    probe.answer(0, 1000.0)  # any stamp: free-running holds the latest command
    probe.plant.expected_exit = True
    ros_graph.spin_until(lambda: bool(probe.status), timeout=20.0, what="run_status")
    assert probe.plant.wait(10.0) == 0
    probe.wait_for_samples(301)
    assert probe.status[0].reason == RunStatus.REASON_TIME_LIMIT
    assert [stamp_ns(m) for m in probe.wheel] == [k * PERIOD_NS for k in range(301)]
    assert probe.status[0].steps == 301
    assert probe.truth[-1].brake_pressure > 0.0


@pytest.mark.graph
@pytest.mark.parametrize("scenario, expected", [
    ("gravel", ["unknown scenario 'gravel'", "dry", "wet", "snow", "ice", "dry_to_ice",
                "ice_to_dry"]),
])
def test_unknown_scenario_exits_2_listing_the_shipped_ones(ros_graph, scenario, expected):
    plant = ros_graph.start(PLANT, plant_args(f"scenario:={scenario}"))
    plant.expected_exit = True
    assert plant.wait(30.0) == 2
    for text in expected:
        assert text in plant.stderr()


@pytest.mark.graph
def test_malformed_scenario_file_exits_2_naming_the_field(ros_graph, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("road:\n  - {from_x: 0.0, theta: -1.0}\n")
    plant = ros_graph.start(PLANT, plant_args(f"scenario:={bad}"))
    plant.expected_exit = True
    assert plant.wait(30.0) == 2
    assert "'road[0].theta'" in plant.stderr()


@pytest.mark.graph
def test_out_of_range_parameter_is_refused_with_its_name(ros_graph):
    plant = ros_graph.start(PLANT, plant_args("substeps:=0"))
    plant.expected_exit = True
    assert plant.wait(30.0) == 2
    assert "substeps" in plant.stderr()


@pytest.mark.unit
def test_shipped_yaml_holds_every_declared_default():
    from abs_plant.plant_node import RUN_PARAMETERS
    from abs_plant.quarter_car import VEHICLE_PARAMETERS
    from abs_plant.quarter_car import VehicleParameters
    shipped = yaml.safe_load(CONFIG.read_text())["plant"]["ros__parameters"]
    tire = shipped.pop("tire")
    shipped.update({f"tire.{k}": v for k, v in tire.items()})
    expected = {name: default for name, default, _, _ in RUN_PARAMETERS}
    expected.update({name: VehicleParameters().as_dict()[name] for name, _, _ in VEHICLE_PARAMETERS})
    assert shipped == expected
    for name, _, description, _ in RUN_PARAMETERS:
        assert description


@pytest.mark.graph
@pytest.mark.parametrize("scenario", ["ice_field", "dry"])
def test_imu_follows_rep_145_stamped_like_wheel_state(ros_graph, scenario):
    """Every step's imu has wheel_state's stamp; orientation and angular velocity are marked
    unknown; ice_field's accelerometer has its variance on the diagonal and reads what the
    one-process plant reads for the same commands; dry has none (covariance[0] = -1, NaN).
    ice_field has no speed sensor: wheel_state.vehicle_speed is NaN."""
    from abs_graph.qos import recorder_qos
    from abs_plant.road import load_scenario
    from abs_plant.simulation import PlantRun
    from sensor_msgs.msg import Imu
    _, imus = ros_graph.collect(Imu, "imu", recorder_qos())
    probe = ProbeController(ros_graph, f"scenario:={scenario}", "expected_imu_subscribers:=1")
    commands = [1500.0] * 6
    for k, command in enumerate(commands):
        probe.wait_for_samples(k + 1)
        probe.answer(k * PERIOD_NS, command)
    probe.wait_for_samples(len(commands) + 1)
    ros_graph.spin_until(lambda: len(imus) >= len(commands) + 1, timeout=10.0, what="imu")
    ros_graph.stop(probe.plant)
    steps = len(commands) + 1
    assert [stamp_ns(m) for m in imus[:steps]] == [stamp_ns(m) for m in probe.wheel[:steps]] \
        == [k * PERIOD_NS for k in range(steps)]
    reference = PlantRun(load_scenario(scenario))
    for k, message in enumerate(imus[:steps]):
        measured = reference.sample().measurement
        if k < len(commands):
            reference.advance(commands[k])
        assert message.header.frame_id == "base_link"
        assert message.orientation_covariance[0] == -1.0
        assert message.angular_velocity_covariance[0] == -1.0
        assert (message.linear_acceleration.y, message.linear_acceleration.z) == (0.0, 0.0)
        covariance = list(message.linear_acceleration_covariance)
        if scenario == "ice_field":
            variance = 0.05 ** 2   # the field accelerometer's noise, squared
            assert covariance == [variance, 0, 0, 0, variance, 0, 0, 0, variance]
            assert message.linear_acceleration.x == measured.longitudinal_acceleration_m_s2
            assert math.isnan(probe.wheel[k].vehicle_speed)
        else:
            assert covariance == [-1.0] + [0.0] * 8
            assert math.isnan(message.linear_acceleration.x)
            assert probe.wheel[k].vehicle_speed == probe.truth[k].vehicle_speed
