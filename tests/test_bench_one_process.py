"""The one-process loop of the benchmarks (abs_stack.runs.one_process) and the sweep runner.

The loop must give the graph's numbers: a short real run_stack.sh run (non-default parameters on
every node, so the parameter plumbing is checked too) is compared with it value by value."""

from __future__ import annotations

import dataclasses
import subprocess

import numpy as np
import pytest
import yaml

from abs_stack.runs.stops import ideal_stop
from abs_plant.road import RoadSegment, Scenario, load_scenario
from abs_stack.parameter_file import flatten_parameters
from abs_stack.runs.one_process import compare_runs, graph_parameters, oracle_run, run_stack_loop
from abs_stack.bag_reader import read_run
from abs_stack.runs.metrics import summarize
from abs_stack.bench.sweep import run_sweep, sweep_scenarios
from support.ros_harness import REPO

#: Non-default values on every node (and a short run).
OVERRIDES = {
    "plant": {"time_limit_s": 0.5, "substeps": 12},
    "estimator": {"valid_excited_time_s": 0.1, "adaptation_gain": 1600.0},
    "mapping": {"fallback_slip_ratio": 0.07, "conservative_reference": False},
    "controller": {"dafc": {"supervisory_gain_per_s2": 4.0}, "fallback_slip_ratio": 0.07},
}


@pytest.fixture(scope="module")
def graph_run(tmp_path_factory):
    """run_stack.sh dry with OVERRIDES on a leased ROS domain: (run folder, RunData)."""
    from support.ros_harness import DomainLease, ros_env
    folder = tmp_path_factory.mktemp("graph")
    params = folder / "overrides.yaml"
    params.write_text(yaml.safe_dump({node: {"ros__parameters": values}
                                      for node, values in OVERRIDES.items()}))
    lease = DomainLease.acquire()
    try:
        result = subprocess.run(
            [str(REPO / "scripts" / "run_stack.sh"), "dry", "--out", str(folder / "run"),
             "--no-plots", "--ros-args-file", str(params)],
            env=ros_env(lease.domain_id, folder / "ros_log"), capture_output=True, text=True,
            timeout=240)
    finally:
        lease.release()
    assert result.returncode == 0, result.stdout + result.stderr
    return folder / "run", read_run(folder / "run" / "bag")


@pytest.mark.slow
def test_one_process_loop_reproduces_the_graph_exactly(graph_run):
    _, graph = graph_run
    loop = run_stack_loop(load_scenario("dry"), OVERRIDES)
    assert graph.run_end.steps == loop.run_end.steps == 501  # t = 0 .. 0.5 s
    for topic in ("wheel_state", "plant_state", "imu", "road_estimate", "speed_estimate",
                  "slip_reference", "brake_command"):
        a, b = getattr(graph, topic), getattr(loop, topic)
        for field in dataclasses.fields(a):
            np.testing.assert_array_equal(getattr(a, field.name), getattr(b, field.name),
                                          err_msg=f"{topic}.{field.name}")
    comparison = compare_runs(graph, loop)
    assert comparison["identical"]
    assert max(comparison["max_relative_difference"].values()) == 0.0
    # The same metrics, by the same definitions.
    scenario = load_scenario("dry")
    for key in ("stop_distance_m", "slip_rms_error", "theta_hat_settling_s", "locked_time_s"):
        assert summarize(graph, scenario)[key] == summarize(loop, scenario)[key], key


@pytest.mark.slow
def test_one_process_loop_reproduces_a_field_run_exactly(tmp_path):
    """No speed sensor, the accelerometer, the brake's lag, a toothed wheel and noise: the
    graph (fusion on imu, the controller on speed_estimate) against the loop, bit for bit."""
    from support.ros_harness import DomainLease, ros_env
    params = tmp_path / "limits.yaml"
    params.write_text("plant:\n  ros__parameters:\n    time_limit_s: 0.8\n")
    lease = DomainLease.acquire()
    try:
        result = subprocess.run(
            [str(REPO / "scripts" / "run_stack.sh"), "dry_to_ice_field", "--out",
             str(tmp_path / "run"), "--no-plots", "--ros-args-file", str(params)],
            env=ros_env(lease.domain_id, tmp_path / "ros_log"), capture_output=True, text=True,
            timeout=240)
    finally:
        lease.release()
    assert result.returncode == 0, result.stdout + result.stderr
    graph = read_run(tmp_path / "run" / "bag")
    loop = run_stack_loop(load_scenario("dry_to_ice_field"), {"plant": {"time_limit_s": 0.8}})
    comparison = compare_runs(graph, loop)
    assert comparison["identical"], comparison
    assert graph.run_end.steps == 801 and len(graph.speed_estimate) == 801
    # The field run used what a car has: no measured speed, the fusion's estimate instead.
    assert np.all(np.isnan(graph.wheel_state.vehicle_speed_m_s))
    assert np.all(graph.imu.variance_m2_s4 == pytest.approx(0.05 ** 2))
    assert np.all(graph.speed_estimate.valid[100:])


@pytest.mark.slow
def test_graph_parameters_are_the_ones_run_stack_wrote(graph_run):
    folder, _ = graph_run
    written = yaml.safe_load((folder / "params.yaml").read_text())
    mine = graph_parameters(OVERRIDES)
    for node, values in mine.items():
        theirs = flatten_parameters(written[node]["ros__parameters"])
        values = dict(values)
        # Paths into the run folder, which the one-process loop has none of.
        for run_file in ("scenario", "timing_file"):
            theirs.pop(run_file, None)
            values.pop(run_file, None)
        assert values == theirs, node


@pytest.mark.unit
def test_graph_parameters_belong_to_their_caller():
    # Cached per overrides (a sweep asks once per scenario): what a caller changes in its copy
    # does not reach the next caller, and other overrides get other values.
    first = graph_parameters(OVERRIDES)
    first["plant"]["time_limit_s"] = -1.0
    first["controller"].clear()
    again = graph_parameters(OVERRIDES)
    assert again["plant"]["time_limit_s"] == OVERRIDES["plant"]["time_limit_s"]
    assert again["controller"] == graph_parameters(dict(OVERRIDES))["controller"] != {}
    assert graph_parameters({"plant": {"time_limit_s": 2.5}})["plant"]["time_limit_s"] == 2.5
    assert graph_parameters()["plant"]["time_limit_s"] != 2.5


@pytest.mark.unit
def test_the_overrides_change_the_run():
    """The comparison above would not notice overrides that the loop ignores, if they changed
    nothing: they do."""
    default = run_stack_loop(load_scenario("dry"), {"plant": {"time_limit_s": 0.5}})
    changed = run_stack_loop(load_scenario("dry"), OVERRIDES)
    comparison = compare_runs(default, changed)
    assert not comparison["identical"]
    assert comparison["max_relative_difference"]["plant_state.distance_m"] > 1e-4


@pytest.mark.unit
def test_fixed_slip_baseline_tracks_its_constant():
    run = run_stack_loop(load_scenario("wet"), {"plant": {"time_limit_s": 1.0},
                                                "controller": {"controller_type": "pid"}},
                         fixed_slip_ratio=0.2)
    assert len(run.road_estimate) == 0
    assert np.all(run.slip_reference.slip_ratio == 0.2)
    late = run.plant_state.time_s > 0.5
    assert np.max(np.abs(run.plant_state.slip_ratio[late] - 0.2)) < 0.01


@pytest.mark.unit
def test_a_bad_override_is_refused():
    with pytest.raises(ValueError, match="fallback_slip_ratio"):
        run_stack_loop(load_scenario("dry"), {"mapping": {"fallback_slip_ratio": 0.95}})


@pytest.mark.unit
def test_sweep_grid_covers_the_issue():
    scenarios = sweep_scenarios()
    assert len(scenarios) >= 500
    assert len({s.name for s in scenarios}) == len(scenarios)
    thetas = {segment.theta for s in scenarios for segment in s.road}
    assert min(thetas) == pytest.approx(0.425) and max(thetas) == pytest.approx(10.0)
    speeds = {s.initial_speed_m_s for s in scenarios}
    assert min(speeds) == 10.0 and max(speeds) == 40.0
    assert len({s.road[1].from_x_m for s in scenarios if len(s.road) > 1}) >= 3


@pytest.mark.slow
def test_sweep_runner_on_tiny_scenarios():
    """Four tiny stops (4 m/s, two with a jump at 0.2 m) and one repeated."""
    scenarios = [
        Scenario("tiny_dry", (RoadSegment(0.0, 0.425),), initial_speed_m_s=4.0),
        Scenario("tiny_ice", (RoadSegment(0.0, 8.0),), initial_speed_m_s=4.0),
        Scenario("tiny_dry_to_ice", (RoadSegment(0.0, 0.425), RoadSegment(0.2, 8.0)),
                 initial_speed_m_s=4.0),
        Scenario("tiny_ice_to_dry", (RoadSegment(0.0, 8.0), RoadSegment(0.2, 0.425)),
                 initial_speed_m_s=4.0),
        Scenario("tiny_dry", (RoadSegment(0.0, 0.425),), initial_speed_m_s=4.0),  # same name
    ]
    rows = run_sweep(scenarios, workers=2, progress=False)
    assert [row["name"] for row in rows] == [s.name for s in scenarios]
    assert rows[4] == {**rows[0], "stack_wall_s": rows[4]["stack_wall_s"],
                       "wall_s": rows[4]["wall_s"]}  # a repeated scenario gives the same row
    for scenario, row in zip(scenarios, rows):
        ideal = ideal_stop(scenario).stop_distance_m
        assert row["end_reason"] == "stopped"
        assert row["ideal_stop_distance_m"] == pytest.approx(ideal)
        # Nothing stops shorter than the closed-form ideal; the oracle is at least as good
        # as the stack up to its own transients.
        assert row["stop_distance_m"] >= 0.999 * ideal
        assert row["oracle_stop_distance_m"] >= 0.999 * ideal
        assert 0.95 < row["ratio_to_oracle"] < 3.0
        assert row["ratio_to_oracle"] == pytest.approx(
            row["stop_distance_m"] / row["oracle_stop_distance_m"])
        assert row["jump_reached"] == (len(scenario.road) > 1)
        assert row["steps"] > 0 and row["oracle_steps"] > 0
    # The oracle rows are the oracle's own runs.
    assert rows[1]["oracle_stop_distance_m"] == summarize(
        oracle_run(scenarios[1]), scenarios[1])["stop_distance_m"]


@pytest.mark.slow
@pytest.mark.parametrize("min_control_speed_m_s", [1.0, 2.0])
@pytest.mark.parametrize("theta_after", [5.0, 10.0])
def test_the_sweeps_creep_scenarios_stop(theta_after, min_control_speed_m_s):
    """Dry to a slippery road at 5 m from 10 m/s: the brake, released for the mu drop, was near
    0 bar as the car fell below the controller's control speed, and a guard that held the
    pressure there let the car roll on at 0.71 m/s to the 60 s limit.  Below the control speed
    the guard now brakes at the full rate: the run stops, about a second later."""
    scenario = Scenario(f"theta1to{theta_after:g}_at5m_v10",
                        (RoadSegment(0.0, 1.0), RoadSegment(5.0, theta_after)),
                        initial_speed_m_s=10.0)
    run = run_stack_loop(scenario, {"controller": {"min_control_speed_m_s": min_control_speed_m_s}})
    assert run.run_end.reason == "stopped"
    speed = run.plant_state.vehicle_speed_m_s
    time_s = run.plant_state.time_s
    time_below_s = time_s[-1] - time_s[np.argmax(speed < min_control_speed_m_s)]
    assert time_below_s < 1.5, time_below_s
