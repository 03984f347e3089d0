"""The wheel speed between the updates of a held signal (abs_controller.held_wheel_speed) and
its use in the command stage, without ROS.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from abs_controller.baselines import PidSlipLaw
from abs_controller.command_stage import BrakeCommandStage, PairingSettings
from abs_controller.dafc import DafcSlipLaw
from abs_controller.held_wheel_speed import HeldWheelSpeed, resolvable_wheel_speed_rad_s
from abs_controller.slip_control import GuardSettings, SlipController, VehicleConstants

pytestmark = pytest.mark.unit

PERIOD_S = 1e-3


def held(signal, every: int):
    """``signal`` sampled and held: each value repeated until the next multiple of ``every``."""
    return [signal[(k // every) * every] for k in range(len(signal))]


def run(values, start_s=0.0):
    predictor = HeldWheelSpeed()
    return [predictor.update(start_s + k * PERIOD_S, value) for k, value in enumerate(values)]


def test_a_signal_that_changes_every_sample_by_more_than_its_noise_passes_unchanged():
    """An ideal sensor (no noise) and a noisy one whose every step is far above its noise."""
    ideal = list(80.0 - 300.0 * np.arange(300) * PERIOD_S)
    assert run(ideal) == ideal
    rng = np.random.default_rng(3)
    noisy = list(80.0 - 300.0 * np.arange(300) * PERIOD_S + 0.01 * rng.standard_normal(300))
    assert run(noisy) == noisy


def toothed(true, teeth: int = 48):
    """A toothed wheel's reading of the wheel speed ``true`` (rad/s, one value per period):
    one tooth angle over the time between the last two edges, held until the next edge.
    """
    tooth = 2.0 * math.pi / teeth
    angle = np.concatenate(([0.0], np.cumsum(true[1:]) * PERIOD_S))
    edges = np.floor(angle / tooth)
    readings, last_edge_s, reading = [], None, true[0]
    for k in range(len(true)):
        if k and edges[k] > edges[k - 1]:
            edge_s = k * PERIOD_S - (angle[k] - edges[k] * tooth) / true[k]
            if last_edge_s is not None:
                reading = tooth / (edge_s - last_edge_s)
            last_edge_s = edge_s
        readings.append(reading)
    return np.array(readings)


def test_noisy_holds_of_a_falling_toothed_wheel_are_extrapolated():
    """A 48-tooth wheel slowing from 20 to 4 rad/s (edges 7 to 30 ms apart) read with
    0.05 rad/s of white noise on the held value: no two samples are equal, so exact repeats
    find no hold; within the noise the holds are found (the noise estimate is within 30 % of
    the truth) and extrapolated.  The speed used then lags the wheel by about half of what
    the raw reading does (what is left is the reading's own age: it is the mean over the last
    tooth interval), and at worst by less than half.
    """
    true = 20.0 - 200.0 * np.arange(80) * PERIOD_S
    rng = np.random.default_rng(11)
    reading = toothed(true) + 0.05 * rng.standard_normal(true.size)
    late = slice(35, 80)   # the noise estimate counts from 32 samples on
    lag = {}
    for sigmas in (0.0, 4.0):
        predictor = HeldWheelSpeed(noise_sigmas=sigmas)
        estimate = np.array([predictor.update(k * PERIOD_S, value)
                             for k, value in enumerate(reading)])
        lag[sigmas] = estimate[late] - true[late]
        extrapolated = predictor.extrapolated_samples
    assert predictor.noise_std_rad_s() == pytest.approx(0.05, rel=0.3)
    assert extrapolated > 40
    raw_lag = reading[late] - true[late]
    np.testing.assert_array_equal(lag[0.0], raw_lag)
    assert np.mean(raw_lag) > 2.0
    assert 0.0 < np.mean(lag[4.0]) < 0.6 * np.mean(raw_lag)
    assert np.max(lag[4.0]) < 0.5 * np.max(raw_lag)


def test_a_slowly_moving_noisy_signal_is_not_held_beyond_its_tooth_interval():
    """A wheel at 95 rad/s slowing at 6 rad/s^2 (ice), 0.05 rad/s of noise on its reading: its
    changes are far below the noise, so without the teeth a "hold" would last until the drift
    left the tolerance (tens of ms) and be extrapolated along a noisy slope.  With 48 teeth
    (an edge every 1.4 ms) no hold outlasts 1.5 intervals: the estimate stays on the reading
    on average, and with no teeth given only exact repeats are holds.
    """
    true = 95.0 - 6.0 * np.arange(400) * PERIOD_S
    reading = true + 0.05 * np.random.default_rng(4).standard_normal(true.size)
    late = slice(100, 400)
    for teeth in (48, 0):
        predictor = HeldWheelSpeed(encoder_teeth=teeth)
        estimate = np.array([predictor.update(k * PERIOD_S, value)
                             for k, value in enumerate(reading)])
        assert abs(np.mean(estimate[late] - reading[late])) < 0.01
        if teeth == 0:
            np.testing.assert_array_equal(estimate, reading)
    drifting = HeldWheelSpeed(encoder_teeth=1)    # one tooth: holds of up to 100 ms allowed
    estimate = np.array([drifting.update(k * PERIOD_S, value) for k, value in enumerate(reading)])
    assert np.mean(estimate[late] - reading[late]) < -0.02   # the staircase the teeth prevent


def test_an_exact_repeat_is_the_only_hold_with_zero_sigmas():
    values = [30.0, 29.0, 29.0 + 1e-9, 29.0 + 2e-9]
    predictor = HeldWheelSpeed(noise_sigmas=0.0)
    estimate = [predictor.update(k * PERIOD_S, v) for k, v in enumerate(values)]
    assert estimate == values


def test_the_extrapolation_is_capped():
    """A hold that lasts (a wheel that keeps its speed under a noisy signal, or a steep slope)
    is extrapolated for at most extrapolation_max_s.
    """
    values = [30.0] * 10 + [29.0] * 200
    predictor = HeldWheelSpeed(extrapolation_max_s=0.02)
    estimate = [predictor.update(k * PERIOD_S, v) for k, v in enumerate(values)]
    assert min(estimate) == pytest.approx(29.0 - 100.0 * 0.02)
    assert estimate[-1] == pytest.approx(29.0 - 100.0 * 0.02)


def test_a_held_falling_wheel_is_extrapolated_along_its_slope():
    """A wheel slowing at 400 rad/s^2 whose signal updates every 10 ms (longer than the 5 ms
    window): between the updates the extrapolation follows the line exactly (after the first
    two updates), the held value lags.
    """
    true = [40.0 - 400.0 * k * PERIOD_S for k in range(80)]
    estimate = run(held(true, 10))
    after_two_updates = slice(11, 80)
    np.testing.assert_allclose(estimate[after_two_updates], true[after_two_updates], atol=1e-9)
    assert max(abs(h - t) for h, t in zip(held(true, 10)[11:], true[11:])) > 3.5


def test_the_slope_is_taken_over_the_window_not_over_one_period():
    """Two updates one period apart (two edges in one period, or a sensor lowering an overdue
    reading) after a long hold: the slope reaches back to the update at least the window
    before, so one period's step is not extrapolated as a rate.
    """
    values = [30.0] * 10 + [29.0] * 9 + [28.9, 28.8] + [28.8] * 5
    estimate = run(values)
    # From (10 ms, 29.0) back to (0 ms, 30.0): -100 rad/s^2 until the next update; from
    # (20 ms, 28.8) back to (10 ms, 29.0), not to (19 ms, 28.9): -20 rad/s^2.
    assert estimate[18] == pytest.approx(29.0 - 100.0 * 8 * PERIOD_S)
    assert estimate[25] == pytest.approx(28.8 - 20.0 * 5 * PERIOD_S)
    one_period = HeldWheelSpeed(slope_window_s=PERIOD_S)
    short = [one_period.update(k * PERIOD_S, value) for k, value in enumerate(values)]
    assert short[25] == pytest.approx(28.8 - 100.0 * 5 * PERIOD_S)   # the 1 ms step as a rate


@pytest.mark.parametrize("window_s", [0.0, -1.0, math.nan, math.inf])
def test_a_bad_window_is_refused(window_s):
    with pytest.raises(ValueError, match="slope_window_s"):
        HeldWheelSpeed(window_s)


@pytest.mark.parametrize("field, value", [("noise_sigmas", -1.0), ("noise_sigmas", math.nan),
                                          ("extrapolation_max_s", 0.0),
                                          ("extrapolation_max_s", math.inf),
                                          ("encoder_teeth", -1), ("encoder_teeth", 2.5)])
def test_a_bad_tolerance_or_cap_is_refused(field, value):
    with pytest.raises(ValueError, match=field):
        HeldWheelSpeed(**{field: value})


def test_a_held_rising_wheel_is_not_extrapolated():
    true = [10.0 + 400.0 * k * PERIOD_S for k in range(60)]
    assert run(held(true, 10)) == held(true, 10)


def test_the_extrapolation_never_goes_below_zero():
    values = [5.0] * 5 + [1.0] * 100          # one update falling at 800 rad/s^2, then held
    estimate = run(values)
    assert min(estimate) == 0.0 and estimate[-1] == 0.0
    assert all(e >= 0.0 for e in estimate)


def test_a_non_finite_sample_passes_through_and_restarts_the_history():
    predictor = HeldWheelSpeed()
    for k, value in enumerate([20.0, 19.0, 19.0]):
        predictor.update(k * PERIOD_S, value)
    assert math.isnan(predictor.update(3 * PERIOD_S, math.nan))
    # Without history the next value has no slope: held values stay as they are.
    assert [predictor.update((4 + k) * PERIOD_S, 18.0) for k in range(3)] == [18.0] * 3


def test_a_stamp_going_back_does_not_extrapolate_backwards():
    predictor = HeldWheelSpeed()
    for k, value in enumerate([20.0, 19.0, 19.0]):
        predictor.update(k * PERIOD_S, value)
    assert predictor.update(0.0, 19.0) == 19.0


def stage(extrapolate: bool) -> BrakeCommandStage:
    return BrakeCommandStage(SlipController(DafcSlipLaw()), 0.25, PairingSettings(),
                             extrapolate_held_wheel_speed=extrapolate)


def test_the_stage_computes_the_slip_from_the_extrapolated_wheel_speed():
    """The same inputs (a wheel slowing at 20 rad/s^2, its signal updated every 10 ms): with
    the extrapolation the held samples see a larger slip, so the law commands less pressure
    rate (by about 200 bar/s per sample here); until the first extrapolated sample both agree.
    """
    speed_m_s, radius_m = 10.0, 0.25
    true = [0.9 * speed_m_s / radius_m - 20.0 * k * PERIOD_S for k in range(60)]
    commands = {}
    for flag in (True, False):
        core = stage(flag)
        out = []
        for k, omega in enumerate(held(true, 10)):
            out += core.on_wheel_state(k * 1_000_000, omega, 50.0, speed_m_s, 0.0)
            out += core.on_slip_reference(k * 1_000_000, 0.115, 0.0)
        commands[flag] = [o.pressure_rate_bar_s for o in out]
        extrapolated = core.diagnostic_values()["extrapolated_wheel_speeds"]
        # 9 held samples after each update but the first (which has no slope yet): 5 x 9.
        assert extrapolated == (45 if flag else 0)
    assert commands[True][:11] == commands[False][:11]
    assert sum(commands[True][11:]) < sum(commands[False][11:]) - 5000.0


@pytest.mark.parametrize("deceleration_rad_s2, loss", [(1250.0, 2.0), (97.0, 2.0), (500.0, 0.5)])
def test_at_the_resolvable_wheel_speed_the_brake_takes_the_allowed_share_per_tooth(
        deceleration_rad_s2, loss):
    tooth_rad = 2.0 * math.pi / 48
    omega = resolvable_wheel_speed_rad_s(tooth_rad, deceleration_rad_s2, loss)
    interval_s = tooth_rad / omega
    assert deceleration_rad_s2 * interval_s == pytest.approx(loss * omega, rel=1e-12)


@pytest.mark.parametrize("deceleration_rad_s2, loss", [(0.0, 2.0), (-50.0, 2.0), (500.0, 0.0)])
def test_no_resolvable_wheel_speed_without_brake_torque_or_with_the_limit_off(
        deceleration_rad_s2, loss):
    assert resolvable_wheel_speed_rad_s(2.0 * math.pi / 48, deceleration_rad_s2, loss) == 0.0


LIGHT_WHEEL = VehicleConstants(wheel_radius_m=0.25, brake_gain_nm_per_bar=25.0,
                               wheel_inertia_kg_m2=1.0)


def references_seen(law, noise_std_rad_s: float, pressure_bar: float = 50.0,
                    loss: float = 2.0, speed_m_s: float = 3.0,
                    omega_rad_s: float = 8.0) -> tuple[list[float], int]:
    """The references the controller is given in 100 samples of a wheel at ``omega_rad_s``
    (8 rad/s: slip 0.33 at 3 m/s) read with ``noise_std_rad_s`` of noise, lambda_d 0.6; and
    the count of limited ones.
    """
    core = BrakeCommandStage(SlipController(law), 0.25, PairingSettings(),
                             noisy_wheel_speed_loss_per_tooth_max=loss)
    seen = []
    step = core.controller.step

    def recording_step(slip, reference, *args, **kwargs):
        seen.append(reference)
        return step(slip, reference, *args, **kwargs)

    core.controller.step = recording_step
    rng = np.random.default_rng(11)
    for k in range(100):
        omega = omega_rad_s + noise_std_rad_s * rng.standard_normal()
        core.on_wheel_state(k * 1_000_000, omega, pressure_bar, speed_m_s, 0.0)
        core.on_slip_reference(k * 1_000_000, 0.6, 0.0)
    return seen, core.diagnostic_values()["sensor_limited_references"]


def test_a_noisy_toothed_wheel_lowers_the_dafc_reference_to_what_it_reads_in_time():
    """A light wheel (I 1 kg m^2, K_b*P/I = 1250 rad/s^2 at 50 bar): the slowest wheel read
    in time is about 9 rad/s, so lambda_d 0.6 at 3 m/s (4.8 rad/s) is lowered to about 0.25.
    """
    law = DafcSlipLaw(LIGHT_WHEEL)
    seen, limited = references_seen(law, noise_std_rad_s=0.05)
    # The noise is known from 32 samples on; from then on every sample is limited.
    assert 60 <= limited < 100
    expected = 1.0 - resolvable_wheel_speed_rad_s(
        2.0 * math.pi / 48, law.brake_deceleration_rad_s2(50.0), 2.0) * 0.25 / 3.0
    assert seen[-1] == pytest.approx(expected, rel=1e-12)
    assert 0.2 < seen[-1] < 0.3
    assert seen[0] == 0.6


@pytest.mark.parametrize("case", ["ideal signal", "pid", "no pressure", "off", "heavy wheel"])
def test_the_reference_is_kept_where_the_limit_does_not_apply(case):
    law = PidSlipLaw(LIGHT_WHEEL) if case == "pid" else DafcSlipLaw(
        VehicleConstants(0.25, 25.0, 12.891) if case == "heavy wheel" else LIGHT_WHEEL)
    seen, limited = references_seen(
        law, noise_std_rad_s=0.0 if case == "ideal signal" else 0.05,
        pressure_bar=math.nan if case == "no pressure" else 50.0,
        loss=0.0 if case == "off" else 2.0)
    assert limited == 0
    assert seen == [0.6] * len(seen)


def test_the_limited_reference_is_never_below_the_fallback_slip():
    """A slow car (1.2 m/s, 4.8 rad/s of wheel speed at no slip): the limit would be < 0."""
    seen, limited = references_seen(DafcSlipLaw(LIGHT_WHEEL), noise_std_rad_s=0.05,
                                    speed_m_s=1.2, omega_rad_s=3.5)
    assert limited > 60
    assert seen[-1] == GuardSettings().fallback_slip_ratio


def test_a_negative_speed_loss_is_refused():
    with pytest.raises(ValueError, match="noisy_wheel_speed_loss_per_tooth_max"):
        BrakeCommandStage(SlipController(DafcSlipLaw()), 0.25, PairingSettings(),
                          noisy_wheel_speed_loss_per_tooth_max=-1.0)
