"""Field conditions on the plant side (issue 16): the scenario's truth, the brake actuator, the
accelerometer and the other new sensor models, the yardsticks (perfect-knowledge twin, oracle)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from abs_plant.oracle import FullStateSlipTracker
from abs_plant.quarter_car import VehicleParameters
from abs_plant.road import (AccelerometerModel, BrakeModel, ScenarioError, SensorModel,
                            belief_of_truth, field_scenario_names, load_scenario, parse_scenario,
                            perfect_knowledge_twin, report_scenario_names)
from abs_plant.simulation import PlantRun, simulate
from abs_stack.runs.stops import stop_metrics

pytestmark = pytest.mark.unit

ROAD = "road: [{from_x: 0.0, theta: 0.425}]\n"
PERIOD_S = 1e-3


def scenario_with(extra: str):
    return parse_scenario(ROAD + extra, origin="test.yaml")


# --- scenario keys -------------------------------------------------------------------------------
def test_every_new_key_is_parsed():
    scenario = scenario_with(
        "vehicle: {brake_gain_nm_per_bar: 21.25, mass_kg: 330.0, tire: {sigma0_per_m: 170.0}}\n"
        "brake: {lag_s: 0.01, delay_s: 0.002}\n"
        "sensors: {pressure_noise_std_bar: 0.5, vehicle_speed: false, seed: 3,\n"
        "          accelerometer: {bias_m_s2: -0.1, noise_std_m_s2: 0.05}}\n")
    assert dict(scenario.vehicle) == {"brake_gain_nm_per_bar": 21.25, "mass_kg": 330.0,
                                      "tire.sigma0_per_m": 170.0}
    assert scenario.brake == BrakeModel(lag_s=0.01, delay_s=0.002)
    assert scenario.sensors == SensorModel(
        pressure_noise_std_bar=0.5, vehicle_speed=False, seed=3,
        accelerometer=AccelerometerModel(bias_m_s2=-0.1, noise_std_m_s2=0.05))
    with pytest.raises(TypeError):
        scenario.vehicle["mass_kg"] = 1.0   # read-only


def test_absent_keys_are_todays_behaviour():
    scenario = scenario_with("")
    assert dict(scenario.vehicle) == {} and scenario.brake == BrakeModel(0.0, 0.0)
    assert scenario.sensors == SensorModel() and scenario.sensors.accelerometer is None
    assert scenario.sensors.vehicle_speed is True
    assert all(not load_scenario(name).vehicle and load_scenario(name).brake == BrakeModel()
               and load_scenario(name).sensors == SensorModel()
               for name in report_scenario_names())


@pytest.mark.parametrize("extra, field", [
    ("vehicle: {brake_gain: 21.0}\n", "vehicle.brake_gain"),
    ("vehicle: {tire: {sigma9: 1.0}}\n", "vehicle.tire.sigma9"),
    ("vehicle: {mass_kg: -1.0}\n", "vehicle.mass_kg"),
    ("vehicle: {mass_kg: heavy}\n", "vehicle.mass_kg"),
    ("vehicle: 3\n", "vehicle"),
    ("brake: {lag: 0.01}\n", "brake.lag"),
    ("brake: {lag_s: -0.01}\n", "brake.lag_s"),
    ("brake: {delay_s: .nan}\n", "brake.delay_s"),
    ("sensors: {pressure_noise_std_bar: -0.5}\n", "sensors.pressure_noise_std_bar"),
    ("sensors: {vehicle_speed: 0}\n", "sensors.vehicle_speed"),
    ("sensors: {accelerometer: {bias: 0.1}}\n", "sensors.accelerometer.bias"),
    ("sensors: {accelerometer: {bias_m_s2: high}}\n", "sensors.accelerometer.bias_m_s2"),
    ("sensors: {accelerometer: {bias_m_s2: .inf}}\n", "sensors.accelerometer.bias_m_s2"),
    ("sensors: {accelerometer: {noise_std_m_s2: -1}}\n", "sensors.accelerometer.noise_std_m_s2"),
    ("sensors: {accelerometer: 0.1}\n", "sensors.accelerometer"),
])
def test_bad_values_name_their_field(extra, field):
    with pytest.raises(ScenarioError, match=rf"test.yaml: .*'{field}'"):
        scenario_with(extra)


def test_a_delay_that_is_not_whole_samples_is_refused_by_the_run():
    scenario = scenario_with("brake: {delay_s: 0.0015}\n")
    with pytest.raises(ValueError, match=r"'brake.delay_s' = 0.0015 s is not a whole number"):
        PlantRun(scenario)
    assert PlantRun(scenario, period_ns=500_000).delay_samples == 3


def test_the_field_scenarios_carry_the_field_vehicle_on_the_report_roads():
    assert field_scenario_names() == [f"{name}_field" for name in report_scenario_names()]
    for name in report_scenario_names():
        report, field = load_scenario(name), load_scenario(f"{name}_field")
        assert field.road == report.road and field.initial_speed_m_s == report.initial_speed_m_s
        assert hash(field) == hash(load_scenario(f"{name}_field"))   # scenarios stay hashable
        assert dict(field.vehicle) == {"brake_gain_nm_per_bar": 21.25, "mass_kg": 330.0,
                                       "normal_force_n": 3234.0}
        assert field.brake == BrakeModel(lag_s=0.010, delay_s=0.002)
        assert field.sensors == SensorModel(
            encoder_teeth=48, pressure_noise_std_bar=0.5, vehicle_speed=False, seed=7,
            accelerometer=AccelerometerModel(bias_m_s2=0.1, noise_std_m_s2=0.05))


def test_the_scenarios_vehicle_is_the_plants_truth():
    run = PlantRun(load_scenario("ice_field"), VehicleParameters(wheel_inertia_kg_m2=10.0))
    assert run.params.brake_gain_nm_per_bar == 21.25 and run.params.mass_kg == 330.0
    assert run.params.normal_force_n == 3234.0 and run.params.wheel_inertia_kg_m2 == 10.0
    assert run.delay_samples == 2 and run.car.brake_lag_s == 0.010


# --- the brake actuator --------------------------------------------------------------------------
@pytest.mark.parametrize("lag_s, delay_s", [(0.010, 0.0), (0.010, 0.002), (0.003, 0.005),
                                            (0.0, 0.003)])
def test_step_response_is_the_delayed_first_order_lag(lag_s, delay_s):
    """A constant command u0 from t = 0: u_a = u0*(1 - exp(-(t - D)/tau)) and
    P = u0*((t - D) - tau*(1 - exp(-(t - D)/tau))) for t >= D, 0 before (D the delay)."""
    scenario = scenario_with(f"brake: {{lag_s: {lag_s}, delay_s: {delay_s}}}\n")
    run = PlantRun(scenario)
    command = 1000.0   # bar/s: 0.05 s stays far below P_max
    applied, pressure = [], []
    for _ in range(50):
        state = run.sample().state
        applied.append(state.applied_pressure_rate_bar_s)
        pressure.append(state.brake_pressure_bar)
        assert len(state.queued_pressure_rates_bar_s) == round(delay_s / PERIOD_S)
        run.advance(command)
    t = np.arange(50) * PERIOD_S - delay_s
    since = np.maximum(t, 0.0)
    if lag_s > 0.0:
        expected_applied = command * (1.0 - np.exp(-since / lag_s))
        expected_pressure = command * (since - lag_s * (1.0 - np.exp(-since / lag_s)))
    else:
        # No lag: u_a is the command that reached the caliper over the period just ended.
        expected_applied = np.where(t > 0.0, command, 0.0)
        expected_pressure = command * since
    np.testing.assert_allclose(applied, expected_applied, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(pressure, expected_pressure, rtol=1e-9, atol=1e-9)
    first_pressure = int(np.flatnonzero(np.array(pressure) > 0.0)[0])
    assert first_pressure == round(delay_s / PERIOD_S) + 1   # delay in whole samples


def test_lag_time_constant_is_where_the_applied_rate_reaches_63_percent():
    run = PlantRun(scenario_with("brake: {lag_s: 0.010}\n"))
    rates = []
    for _ in range(30):
        rates.append(run.sample().state.applied_pressure_rate_bar_s)
        run.advance(500.0)
    assert rates[10] == pytest.approx(500.0 * (1.0 - math.exp(-1.0)), rel=1e-12)


def test_no_lag_and_no_delay_give_the_same_bits_as_no_brake_block():
    plain = load_scenario("dry_to_ice")
    explicit = dataclasses.replace(plain, brake=BrakeModel(lag_s=0.0, delay_s=0.0))
    first = simulate(plain, FullStateSlipTracker(plain))
    second = simulate(explicit, FullStateSlipTracker(explicit))
    for column in ("vehicle_speed_m_s", "omega_rad_s", "brake_pressure_bar", "distance_m",
                   "pressure_rate_bar_s"):
        assert np.array_equal(getattr(first, column), getattr(second, column)), column
    # Without a lag the applied rate is the command of the period just ended.
    np.testing.assert_array_equal(first.applied_pressure_rate_bar_s[1:],
                                  first.pressure_rate_bar_s[:-1])


def test_the_pressure_limits_hold_with_a_lag():
    run = PlantRun(scenario_with("brake: {lag_s: 0.02, delay_s: 0.001}\n"))
    for k in range(400):
        state = run.sample().state
        assert 0.0 <= state.brake_pressure_bar <= run.params.pressure_max_bar
        run.advance(2000.0 if k < 200 else -2000.0)
    assert run.state.brake_pressure_bar == 0.0


# --- sensors -------------------------------------------------------------------------------------
def _measured(scenario, steps=3000, command=300.0):
    """(samples, measurements) of a run braking at a constant pressure rate."""
    run = PlantRun(scenario)
    samples = []
    for _ in range(steps):
        sample = run.sample()
        samples.append(sample)
        if sample.end_reason is not None:
            break
        run.advance(command)
    return samples


def test_the_accelerometer_reads_the_mean_acceleration_plus_bias_and_noise():
    scenario = scenario_with(
        "sensors: {seed: 5, accelerometer: {bias_m_s2: 0.1, noise_std_m_s2: 0.05}}\n")
    samples = _measured(scenario)
    speeds = np.array([s.state.vehicle_speed_m_s for s in samples])
    readings = np.array([s.measurement.longitudinal_acceleration_m_s2 for s in samples])
    mean_acceleration = np.concatenate([[0.0], np.diff(speeds) / PERIOD_S])
    assert mean_acceleration.min() < -5.0          # the car brakes hard in this run
    error = readings - mean_acceleration - 0.1
    n = error.size
    assert abs(error.mean()) < 4.0 * 0.05 / math.sqrt(n)
    assert error.std() == pytest.approx(0.05, rel=4.0 / math.sqrt(2 * n))
    assert all(s.measurement.longitudinal_acceleration_variance_m2_s4 == pytest.approx(0.0025)
               for s in samples)


def test_an_ideal_accelerometer_is_exact_and_none_reads_nan():
    ideal = _measured(scenario_with("sensors: {accelerometer: {}}\n"), steps=50)
    speeds = np.array([s.state.vehicle_speed_m_s for s in ideal])
    readings = [s.measurement.longitudinal_acceleration_m_s2 for s in ideal]
    assert readings[0] == 0.0
    np.testing.assert_array_equal(readings[1:], np.diff(speeds) / PERIOD_S)
    assert all(s.measurement.longitudinal_acceleration_variance_m2_s4 == 0.0 for s in ideal)
    without = _measured(scenario_with(""), steps=5)
    assert all(math.isnan(s.measurement.longitudinal_acceleration_m_s2)
               and math.isnan(s.measurement.longitudinal_acceleration_variance_m2_s4)
               for s in without)


def test_new_noise_leaves_the_old_noise_sequences_as_they_were():
    old = "omega_noise_std_rad_s: 0.05, vehicle_speed_noise_std_m_s: 0.1, seed: 4"
    before = _measured(scenario_with(f"sensors: {{{old}}}\n"), steps=200)
    after = _measured(scenario_with(
        f"sensors: {{{old}, pressure_noise_std_bar: 0.5,\n"
        "          accelerometer: {bias_m_s2: 0.1, noise_std_m_s2: 0.05}}\n"), steps=200)
    for a, b in zip(before, after):
        assert a.measurement.omega_rad_s == b.measurement.omega_rad_s
        assert a.measurement.vehicle_speed_m_s == b.measurement.vehicle_speed_m_s
    pressure_error = np.array([b.measurement.brake_pressure_bar - b.state.brake_pressure_bar
                               for b in after])
    assert pressure_error.std() == pytest.approx(0.5, rel=0.15)
    assert all(a.measurement.brake_pressure_bar == a.state.brake_pressure_bar for a in before)


def test_no_speed_sensor_measures_nan():
    samples = _measured(scenario_with("sensors: {vehicle_speed: false}\n"), steps=5)
    assert all(math.isnan(s.measurement.vehicle_speed_m_s) for s in samples)
    assert all(math.isfinite(s.state.vehicle_speed_m_s) for s in samples)


# --- yardsticks ----------------------------------------------------------------------------------
def test_the_perfect_knowledge_twin_keeps_the_plant_and_idealises_the_sensors():
    field = load_scenario("dry_to_ice_field")
    twin = perfect_knowledge_twin(field)
    assert twin.road == field.road and twin.initial_speed_m_s == field.initial_speed_m_s
    assert twin.vehicle == field.vehicle and twin.brake == field.brake
    assert twin.sensors == SensorModel(accelerometer=AccelerometerModel(0.0, 0.0))
    assert twin.sensors.ideal and twin.sensors.vehicle_speed
    assert perfect_knowledge_twin(load_scenario("dry")).sensors == SensorModel()
    declared = {"estimator": ["mass_kg", "brake_gain_nm_per_bar", "normal_force_n", "theta_min",
                              "fusion.encoder_teeth", "fusion.encoder_slope_window_s"],
                "mapping": ["fallback_slip_ratio"],
                "controller": ["brake_gain_nm_per_bar", "wheel_radius_m"]}
    assert belief_of_truth(field, declared) == {
        "estimator": {"mass_kg": 330.0, "brake_gain_nm_per_bar": 21.25, "normal_force_n": 3234.0,
                      "fusion.encoder_teeth": 48},
        "mapping": {}, "controller": {"brake_gain_nm_per_bar": 21.25}}
    # The twin's wheel sensor is ideal, and the twin's ABS is told so.
    assert belief_of_truth(twin, declared)["estimator"]["fusion.encoder_teeth"] == 0


def test_the_oracle_inverts_the_brake_lag_and_still_tracks_the_optimal_slip_on_dry():
    """On dry with the field brake (10 ms lag, 2 ms delay) the oracle that sees the actuator
    state stops without locking and tracks lambda* nearly as well as without the actuator
    (measured: slip RMS 0.0202 against 0.0179, 27.65 m against 27.28 m; part of the RMS is the
    law's own lag behind lambda*(v)).  With a 5 ms delay, inverting the actuator beats the same
    law blind to it (measured 0.0211 against 0.0287)."""
    field = load_scenario("dry_field")
    without_actuator = dataclasses.replace(field, brake=BrakeModel())
    longer_delay = dataclasses.replace(field, brake=BrakeModel(lag_s=0.010, delay_s=0.005))
    results = {}
    for name, plant, oracle_view in (("field", field, field),
                                     ("no actuator", without_actuator, without_actuator),
                                     ("5 ms", longer_delay, longer_delay),
                                     ("5 ms, blind", longer_delay, without_actuator)):
        oracle = FullStateSlipTracker(oracle_view)
        run = simulate(plant, oracle)
        target = np.array([oracle.table(theta, v) for theta, v in
                           zip(run.theta, run.vehicle_speed_m_s)])
        judged = (run.time_s >= 0.2) & (run.vehicle_speed_m_s > 3.0)
        metrics = stop_metrics(run.time_s, run.vehicle_speed_m_s, run.slip_ratio, run.distance_m)
        assert run.stop_reason == "stopped" and metrics.locked_time_s == 0.0, name
        results[name] = (float(np.sqrt(np.mean((run.slip_ratio - target)[judged] ** 2))),
                         metrics.stop_distance_m)
    slip_rms, distance = results["field"]
    assert slip_rms < 1.2 * results["no actuator"][0]
    assert distance < 1.02 * results["no actuator"][1]
    assert results["5 ms"][0] < 0.8 * results["5 ms, blind"][0]
