"""Sensor models of wheel_state: ideal by default, seeded noise, toothed-wheel quantisation."""

import numpy as np
import pytest

from abs_plant.oracle import FullStateSlipTracker
from abs_plant.road import SensorModel, load_scenario, parse_scenario
from abs_plant.sensors import WheelSensor
from abs_plant.simulation import simulate

pytestmark = pytest.mark.unit


def test_default_sensors_are_ideal():
    run = simulate(load_scenario("wet"), FullStateSlipTracker(load_scenario("wet")))
    np.testing.assert_array_equal(run.measured_omega_rad_s, run.omega_rad_s)
    np.testing.assert_array_equal(run.measured_vehicle_speed_m_s, run.vehicle_speed_m_s)


def test_noise_has_the_configured_spread_and_is_reproducible_by_seed():
    model = SensorModel(omega_noise_std_rad_s=0.05, vehicle_speed_noise_std_m_s=0.1, seed=7)
    first = [WheelSensor(model, 1e-3).measure(100.0, 10.0, 30.0) for _ in range(1)]
    sensor_a, sensor_b = WheelSensor(model, 1e-3), WheelSensor(model, 1e-3)
    a = np.array([sensor_a.measure(100.0, 10.0, 30.0).omega_rad_s for _ in range(20000)])
    b = np.array([sensor_b.measure(100.0, 10.0, 30.0).omega_rad_s for _ in range(20000)])
    np.testing.assert_array_equal(a, b)
    assert a[0] == first[0].omega_rad_s
    assert abs(np.std(a - 100.0) - 0.05) < 0.002 and abs(np.mean(a - 100.0)) < 0.002


def test_toothed_wheel_measures_one_tooth_over_the_edge_interval():
    teeth, period = 48, 1e-3
    sensor = WheelSensor(SensorModel(encoder_teeth=teeth), period)
    readings = [sensor.measure(100.0, 0.0, 25.0).omega_rad_s for _ in range(200)]
    # At constant speed every edge interval is one tooth / omega: the reading is exact.
    np.testing.assert_allclose(readings[10:], 100.0, rtol=1e-9)


def test_toothed_wheel_of_a_stopping_wheel_reads_ever_slower_instead_of_holding():
    sensor = WheelSensor(SensorModel(encoder_teeth=48), 1e-3)
    for _ in range(50):
        sensor.measure(100.0, 0.0, 25.0)
    readings = [sensor.measure(0.0, 0.0, 25.0).omega_rad_s for _ in range(500)]
    assert readings[-1] < 1.0 and all(np.diff(readings) <= 0.0)


def test_encoder_quantisation_in_a_closed_loop_run_stays_close_to_the_true_speed():
    scenario = parse_scenario("road: [{from_x: 0, theta: 1.667}]\nsensors: {encoder_teeth: 96}")
    run = simulate(scenario, FullStateSlipTracker(scenario))
    fast = run.vehicle_speed_m_s > 10.0
    error = np.abs(run.measured_omega_rad_s - run.omega_rad_s)[fast]
    assert 0.0 < np.median(error) < 1.0
