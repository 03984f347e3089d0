"""The toothed wheel's held reading brought to the sample time (abs_estimator.toothed_wheel),
against the plant's own 48-tooth sensor (abs_plant.sensors.WheelSensor) on known wheel speeds."""

import math

import numpy as np
import pytest

from abs_estimator.toothed_wheel import ToothedWheelSpeed
from abs_plant.road import SensorModel
from abs_plant.sensors import WheelSensor

pytestmark = pytest.mark.unit

PERIOD_S = 1e-3
TEETH = 48


def errors(profile, samples: int, teeth: int = TEETH):
    """(reading - omega, estimate - omega) at each sample, rad/s, for omega(t) = profile(t)."""
    sensor = WheelSensor(SensorModel(encoder_teeth=teeth), PERIOD_S)
    wheel = ToothedWheelSpeed(teeth, slope_window_s=0.005, extrapolation_max_s=0.05)
    omega = np.array([profile(k * PERIOD_S) for k in range(samples)])
    readings = np.array([sensor.measure(w, 0.0, 0.0).omega_rad_s for w in omega])
    estimates = np.array([wheel.update(PERIOD_S if k else 0.0, y)
                          for k, y in enumerate(readings)])
    return readings - omega, estimates - omega


@pytest.mark.parametrize("profile, samples", [
    # a braking wheel from 33 m/s (R = 0.25 m) to 3 m/s
    (lambda t: 133.0 - 80.0 * t, 1500),
    # ... with the wobble of an ABS cycle
    (lambda t: 133.0 - 80.0 * t + 5.0 * math.sin(2.0 * math.pi * 8.0 * t), 1500),
    # a wheel spinning back up at low speed (long holds between edges)
    (lambda t: 10.0 + 60.0 * t, 300),
], ids=["braking", "abs_cycle", "spin_up"])
def test_the_lag_of_the_held_reading_is_undone(profile, samples):
    # The held reading lags: on a braking wheel it reads fast, on a spinning-up one slow.  The
    # estimate at the sample time removes most of that bias and about half the RMS error
    # (measured: bias 0.20 -> 0.01, 0.21 -> 0.01, -0.46 -> -0.07 rad/s).
    reading_error, estimate_error = errors(profile, samples)
    assert abs(estimate_error.mean()) < 0.2 * abs(reading_error.mean())
    assert np.sqrt(np.mean(estimate_error ** 2)) < 0.6 * np.sqrt(np.mean(reading_error ** 2))


def test_a_constant_speed_reads_exactly():
    reading_error, estimate_error = errors(lambda t: 100.0, 200)
    assert np.max(np.abs(reading_error)) < 1e-9
    assert np.max(np.abs(estimate_error)) < 1e-6


@pytest.mark.parametrize("slope_rad_s2", [-100.0, 100.0])
def test_a_held_reading_is_extrapolated_along_its_slope_in_both_directions(slope_rad_s2):
    # At 20 rad/s a 48-tooth wheel has an edge every 6.5 ms: most samples hold the reading.
    sensor = WheelSensor(SensorModel(encoder_teeth=TEETH), PERIOD_S)
    wheel = ToothedWheelSpeed(TEETH, slope_window_s=0.005, extrapolation_max_s=0.05)
    readings, estimates = [], []
    for k in range(150):
        readings.append(sensor.measure(20.0 + slope_rad_s2 * k * PERIOD_S, 0.0, 0.0).omega_rad_s)
        estimates.append(wheel.update(PERIOD_S if k else 0.0, readings[-1]))
    held = [k for k in range(50, 150) if readings[k] == readings[k - 1]]
    assert len(held) > 50
    steps = np.sign([estimates[k] - estimates[k - 1] for k in held])
    assert np.all(steps == np.sign(slope_rad_s2))


def test_the_extrapolation_is_capped():
    wheel = ToothedWheelSpeed(TEETH, slope_window_s=0.005, extrapolation_max_s=0.01)
    wheel.update(0.0, 20.0)
    wheel.update(PERIOD_S, 19.9)
    capped = [wheel.update(PERIOD_S, 19.9) for _ in range(200)]
    assert capped[-1] == capped[-50] < capped[5] < 19.9


@pytest.mark.parametrize("reading, dt_s", [(math.nan, PERIOD_S), (math.inf, PERIOD_S),
                                           (0.0, PERIOD_S), (-3.0, PERIOD_S),
                                           (50.0, 0.0), (50.0, -PERIOD_S), (50.0, math.nan)])
def test_a_bad_sample_passes_the_reading_through_and_restarts(reading, dt_s):
    wheel = ToothedWheelSpeed(TEETH, slope_window_s=0.005, extrapolation_max_s=0.05)
    for k in range(20):
        wheel.update(PERIOD_S, 100.0 - k)
    out = wheel.update(dt_s, reading)
    assert out == reading or (math.isnan(out) and math.isnan(reading))
    # A new history: its first reading is taken as it is.
    assert wheel.update(PERIOD_S, 42.0) == 42.0


@pytest.mark.parametrize("teeth, window, extrapolation", [
    (0, 0.005, 0.05), (2.5, 0.005, 0.05), (48, 0.0, 0.05), (48, math.nan, 0.05),
    (48, 0.005, -0.1)])
def test_bad_settings_are_named(teeth, window, extrapolation):
    with pytest.raises(ValueError, match="teeth|slope_window_s|extrapolation_max_s"):
        ToothedWheelSpeed(teeth, window, extrapolation)
