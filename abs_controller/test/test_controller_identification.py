"""The self-tuning DAFC's identification (abs_controller.identification, issue 17): it converges
on a plant with a known gain, freezes without excitation, falls back to the safe schedule when
it fails and says so in /diagnostics; bad bounds are refused.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from abs_controller.command_stage import BrakeCommandStage
from abs_controller.dafc import DafcSlipLaw
from abs_controller.identification import (BrakeModelFit, SCHEDULE_SAFE, VehicleBounds,
                                           VehicleIdentifier)
from abs_controller.slip_control import SlipController, VehicleConstants

pytestmark = pytest.mark.unit

RADIUS_M, MASS_KG = 0.3, 300.0
TRUE_INERTIA, TRUE_BRAKE_GAIN = 2.0, 40.0        # the nominal belief is 12.891, 25
TRUE_GAIN = RADIUS_M * TRUE_BRAKE_GAIN / TRUE_INERTIA
PERIOD_S = 1e-3


def wheel_balance_samples(pressure_bar: np.ndarray, deceleration_m_s2: np.ndarray,
                          speed0_m_s: float = 30.0):
    """(slip, v, P) per sample of a wheel obeying I*omega_dot = -R*m*v_dot - K_b*P exactly
    (trapezoidal in P and v_dot, so the windowed balance holds to rounding).
    """
    speed = speed0_m_s + np.concatenate(([0.0], np.cumsum(
        0.5 * (deceleration_m_s2[1:] + deceleration_m_s2[:-1]) * PERIOD_S)))
    omega_rate = (-RADIUS_M * MASS_KG * deceleration_m_s2 - TRUE_BRAKE_GAIN * pressure_bar) \
        / TRUE_INERTIA
    omega = speed0_m_s / RADIUS_M * 0.98 + np.concatenate(([0.0], np.cumsum(
        0.5 * (omega_rate[1:] + omega_rate[:-1]) * PERIOD_S)))
    slip = 1.0 - RADIUS_M * omega / speed
    return slip, speed, pressure_bar


def onset_signals(samples: int = 400):
    """A brake onset: P ramps and oscillates, the deceleration follows the tyre."""
    t = np.arange(samples) * PERIOD_S
    # Near the balance K_b*P = R*m*|v_dot| (20 bar), so the wheel keeps turning.
    pressure = np.minimum(2000.0 * t, 20.0) + 3.0 * np.sin(2 * math.pi * 15.0 * t)
    deceleration = -9.0 * (1.0 - np.exp(-t / 0.03)) - 0.5 * np.sin(2 * math.pi * 7.0 * t)
    return pressure, deceleration


def identifier() -> VehicleIdentifier:
    return VehicleIdentifier(RADIUS_M, 12.891, 25.0, VehicleBounds(), pressure_max_bar=200.0)


def feed(ident: VehicleIdentifier, slip, speed, pressure, commands=None) -> None:
    for k in range(len(slip)):
        command = 0.0 if commands is None else commands[k]
        ident.observe(float(slip[k]), float(speed[k]), float(pressure[k]), command,
                      0.0 if k == 0 else PERIOD_S)


def test_the_gain_converges_on_a_plant_with_a_known_gain():
    ident = identifier()
    slip, speed, pressure = wheel_balance_samples(*onset_signals())
    assert ident.gain_constant == pytest.approx(RADIUS_M * 25.0 / 12.891)   # starting point
    feed(ident, slip[:60], speed[:60], pressure[:60])
    # within 1 % after 60 ms of onset, trusted, and not failed
    assert ident.gain_constant == pytest.approx(TRUE_GAIN, rel=0.01)
    assert ident.gain_trusted and not ident.failed
    ident.observe(float(slip[60]), float(speed[60]), float(pressure[60]), 0.0, PERIOD_S)
    assert ident.schedule(float(slip[60]), float(speed[60])).source == "identified"


def test_the_gain_freezes_without_excitation():
    """After the onset, a long stretch at constant pressure whose balance is wrong (a wheel
    sensor drifting: the balance no longer holds) leaves the estimate exactly where it was.
    """
    ident = identifier()
    pressure, deceleration = onset_signals()
    slip, speed, pressure = wheel_balance_samples(pressure, deceleration)
    feed(ident, slip, speed, pressure)
    steady = 5000
    drifting_slip = slip[-1] + np.linspace(0.0, 0.05, steady)
    speed_steady = speed[-1] - 9.0 * PERIOD_S * np.arange(1, steady + 1)
    learned = entered = None
    for k in range(steady):
        if k == 10:   # the windows that still reach into the onset are behind
            learned, entered = ident.gain_constant, ident.balance.samples
        ident.observe(float(drifting_slip[k]), float(speed_steady[k]), 20.0, 0.0, PERIOD_S)
    assert ident.gain_constant == learned
    assert ident.balance.samples == entered
    assert ident.balance.frozen_samples >= steady - 20
    assert ident.gain_trusted and not ident.failed


def test_without_a_pressure_measurement_it_falls_back_and_says_so():
    """A stack with no measured pressure (NaN): nothing to identify the gain from, so after the
    trust deadline the law runs the safe schedule (gain at its upper bound: never more
    aggressive than designed, worst-case lag, no lag inversion) and /diagnostics says so.
    """
    law = DafcSlipLaw()
    stage = BrakeCommandStage(SlipController(law), wheel_radius_m=0.25)
    values = stage.diagnostic_values()
    assert values["control_schedule"] == "starting_point"
    assert not values["identification_failed"]
    controller = stage.controller
    for k in range(400):
        controller.step(0.05, 0.1, 20.0, 0.0 if k == 0 else PERIOD_S, math.nan)
    values = stage.diagnostic_values()
    assert values["control_schedule"] == SCHEDULE_SAFE
    assert values["identification_failed"] and not values["identification_trusted"]
    assert values["identification_fallbacks"] > 0
    assert values["schedule_gain_constant_m_per_bar_s2"] == pytest.approx(
        VehicleBounds().gain_constant_range(0.25)[1])
    assert values["bandwidth_rad_s"] < 20.0   # the worst-case lag's bandwidth


def test_a_gain_that_never_becomes_trusted_falls_back():
    """Pressure measured but never changing (no excitation at all): no trusted gain by the
    deadline, the safe schedule.
    """
    ident = identifier()
    for k in range(400):
        ident.observe(0.05, 20.0, 30.0, 0.0, 0.0 if k == 0 else PERIOD_S)
    assert ident.failed
    assert ident.schedule(0.05, 20.0).source == SCHEDULE_SAFE


def test_the_brake_model_finds_a_lag_and_a_delay():
    fit = BrakeModelFit(lag_max_s=0.04, delay_max_s=0.008, pressure_max_bar=200.0,
                        anchor_s=0.05)
    lag_s, delay_samples = 0.012, 3
    commands = np.concatenate((np.full(40, 2000.0), np.full(30, -800.0), np.full(30, 500.0),
                               300.0 * np.sin(np.arange(200) * 0.2)))
    decay = math.exp(-PERIOD_S / lag_s)
    pressure, applied = 0.0, 0.0
    queue = [0.0] * delay_samples
    fit.add(pressure, 0.0, PERIOD_S)
    for command in commands:
        queue.append(command)
        delayed = queue.pop(0)
        pressure = min(max(pressure + delayed * PERIOD_S
                           + (applied - delayed) * lag_s * (1.0 - decay), 0.0), 200.0)
        applied = delayed + (applied - delayed) * decay
        fit.add(pressure, command, PERIOD_S)
    lag, delay = fit.lag_and_delay()
    assert delay == pytest.approx(delay_samples * PERIOD_S)
    assert lag == pytest.approx(lag_s, rel=0.1)
    assert fit.discriminates(0.25)


@pytest.mark.parametrize("field, value", [("wheel_inertia_min_kg_m2", 0.0),
                                          ("brake_gain_max_nm_per_bar", math.nan),
                                          ("brake_lag_max_s", -0.01),
                                          ("brake_delay_max_s", math.inf)])
def test_bad_bounds_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        VehicleBounds(**{field: value})


def test_a_lower_bound_above_the_upper_is_refused():
    with pytest.raises(ValueError, match="wheel_inertia_min_kg_m2 must be below"):
        VehicleBounds(wheel_inertia_min_kg_m2=60.0)
    with pytest.raises(ValueError, match="brake_gain_min_nm_per_bar must be below"):
        VehicleBounds(brake_gain_min_nm_per_bar=90.0)


def test_the_starting_point_is_clamped_into_the_bounds():
    law = DafcSlipLaw(vehicle=VehicleConstants(), bounds=VehicleBounds(
        wheel_inertia_max_kg_m2=10.0, brake_gain_min_nm_per_bar=30.0))
    low, _ = law.bounds.gain_constant_range(0.25)
    assert low > 0.25 * 25.0 / 12.891   # the nominal constants are outside the bounds
    assert law.identifier.gain_constant == pytest.approx(low)


def test_a_failed_identification_with_data_falls_back_to_the_gain_the_data_allow():
    """Noisy balance data never reach the trust criterion by the deadline: the safe schedule's
    gain is the estimate plus three standard errors (gentler than the estimate, never above the
    upper bound), not the upper bound itself, and it is above the truth.
    """
    ident = identifier()
    slip, speed, pressure = wheel_balance_samples(*onset_signals())
    rng = np.random.default_rng(3)
    noisy_slip = slip + 0.02 * rng.standard_normal(slip.size)   # omega noise ~ 2 rad/s
    feed(ident, noisy_slip, speed, pressure)
    assert ident.failed and not ident.gain_trusted
    schedule = ident.schedule(float(slip[-1]), float(speed[-1]))
    assert schedule.source == SCHEDULE_SAFE
    relative_std = ident.balance.relative_std_of_a2()
    assert math.isfinite(relative_std)
    assert schedule.gain_constant == pytest.approx(ident.gain_constant * (1.0 + 3.0 * relative_std))
    assert TRUE_GAIN < schedule.gain_constant < VehicleBounds().gain_constant_range(RADIUS_M)[1]


def test_a_gain_trusted_after_the_deadline_ends_the_fallback():
    """Noise keeps the standard error above the trust criterion past the deadline (the safe
    schedule runs); clean windows that follow bring it under, and the identified schedule
    takes over again.
    """
    ident = identifier()
    pressure, deceleration = onset_signals(1500)
    slip, speed, pressure = wheel_balance_samples(pressure, deceleration)
    noisy = slip.copy()
    noisy[:350] += 0.002 * np.random.default_rng(5).standard_normal(350)   # omega ~0.2 rad/s
    feed(ident, noisy[:350], speed[:350], pressure[:350])
    assert ident.failed and not ident.gain_trusted
    assert ident.schedule(float(slip[349]), float(speed[349])).source == SCHEDULE_SAFE
    for k in range(350, 1500):   # trusted again after about 0.9 s
        ident.observe(float(slip[k]), float(speed[k]), float(pressure[k]), 0.0, PERIOD_S)
        if ident.gain_trusted:
            break
    assert ident.gain_trusted and not ident.failed
    assert ident.gain_constant == pytest.approx(TRUE_GAIN, rel=0.05)
    assert ident.schedule(float(slip[k]), float(speed[k])).source == "identified"


def test_the_law_identifies_from_the_measured_slip_not_the_extrapolated_one():
    """The guard passes the slip of the wheel speed as sensed (measured_slip_ratio) to the
    law's identification; the slip the error is of may be an extrapolated one (the command
    stage's held-speed guess, here 0.03 off) and must not bias the gain.
    """
    slip, speed, pressure = wheel_balance_samples(*onset_signals())
    gains = {}
    for name, control_slip in (("measured", slip), ("extrapolated", slip + 0.03)):
        law = DafcSlipLaw(VehicleConstants(wheel_radius_m=RADIUS_M))
        controller = SlipController(law)
        for k in range(60):
            controller.step(float(control_slip[k]), 0.1, float(speed[k]),
                            0.0 if k == 0 else PERIOD_S, float(pressure[k]),
                            measured_slip_ratio=float(slip[k]))
        gains[name] = law.identifier.gain_constant
    assert gains["measured"] == pytest.approx(TRUE_GAIN, rel=0.01)
    assert gains["extrapolated"] == gains["measured"]
