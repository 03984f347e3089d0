"""The wheel speed between the updates of a held signal (abs_controller.held_wheel_speed) and
its use in the command stage, without ROS.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from abs_controller.command_stage import BrakeCommandStage, PairingSettings
from abs_controller.dafc import DafcSlipLaw
from abs_controller.held_wheel_speed import HeldWheelSpeed
from abs_controller.slip_control import SlipController

pytestmark = pytest.mark.unit

PERIOD_S = 1e-3


def held(signal, every: int):
    """``signal`` sampled and held: each value repeated until the next multiple of ``every``."""
    return [signal[(k // every) * every] for k in range(len(signal))]


def run(values, start_s=0.0):
    predictor = HeldWheelSpeed()
    return [predictor.update(start_s + k * PERIOD_S, value) for k, value in enumerate(values)]


def test_a_signal_that_changes_every_sample_passes_unchanged():
    rng = np.random.default_rng(3)
    noisy = list(80.0 - 3.0 * np.arange(300) * PERIOD_S * 100 + 0.05 * rng.standard_normal(300))
    assert run(noisy) == noisy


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
