"""No wheel lock above 3 m/s for a light wheel the DAFC does not know, read by a noisy 48-tooth
sensor at the end of a dry stop (issue 17's noisy grid; abs_controller.command_stage).

The controller is told the nominal wheel (I 12.891 kg m^2) and the car has a tenth of it with a
10 ms + 2 ms brake: near standstill lambda_d is 0.6-0.8, the wheel would turn at 3-5 rad/s and
the sensor's reading is a tooth interval (15-30 ms) old, in which such a wheel locks.  The
reference limit for a noisy toothed wheel keeps the wheel fast enough to be read in time; with
it off the same run locks, which shows what the test guards.
"""

from __future__ import annotations

import dataclasses

import pytest

from abs_plant.road import AccelerometerModel, BrakeModel, SensorModel, load_scenario
from abs_stack.runs.metrics import summarize
from abs_stack.runs.one_process import run_stack_loop

pytestmark = pytest.mark.slow

NOISY_FIELD_SENSORS = SensorModel(omega_noise_std_rad_s=0.05, encoder_teeth=48,
                                  pressure_noise_std_bar=0.5, vehicle_speed=True,
                                  accelerometer=AccelerometerModel(bias_m_s2=0.1,
                                                                   noise_std_m_s2=0.05),
                                  seed=7)


def locked_time_s(speed_loss_per_tooth_max: float) -> float:
    scenario = dataclasses.replace(
        load_scenario("dry"), name="dry_light_wheel_noisy",
        vehicle={"wheel_inertia_kg_m2": 1.2891}, brake=BrakeModel(lag_s=0.010, delay_s=0.002),
        sensors=NOISY_FIELD_SENSORS)
    run = run_stack_loop(scenario, {"controller": {
        "noisy_wheel_speed_loss_per_tooth_max": speed_loss_per_tooth_max}})
    assert run.run_end.reason == "stopped"
    return summarize(run, scenario)["locked_time_s"]


def test_the_light_wheel_never_locks_above_3_m_s():
    assert locked_time_s(2.0) == 0.0


def test_without_the_reference_limit_the_light_wheel_locks_above_3_m_s():
    assert locked_time_s(0.0) > 0.005
