"""Bad input to the guarded slip controller (abs_controller.slip_control.SlipController).

Each kind of bad sample gets a test: the command is finite and within the actuator limits, it
is the documented safe command, and the sample is counted in the diagnostics.  Every law
(DAFC, bang-bang, PID) runs behind the same guard, so each test runs with all three.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from abs_controller.baselines import BangBangSlipLaw, PidSlipLaw
from abs_controller.dafc import DafcSlipLaw
from abs_controller.slip_control import (ActuatorLimits, GuardSettings, STATUS_LOW_SPEED,
                                         STATUS_REJECTED, STATUS_STANDSTILL, SlipController)
from abs_graph.kinematics import slip_ratio

pytestmark = pytest.mark.unit

LAWS = {"dafc": DafcSlipLaw, "bang_bang": BangBangSlipLaw, "pid": PidSlipLaw}
U_MAX = ActuatorLimits().pressure_rate_max_bar_s
PERIOD_S = 1e-3


@pytest.fixture(params=sorted(LAWS))
def controller(request):
    return SlipController(LAWS[request.param]())


def run_good(controller: SlipController, samples: int = 50, error: float = 0.03) -> float:
    """A few normal samples at 20 m/s, slip below its reference (the law is raising pressure)."""
    command = math.nan
    for k in range(samples):
        command = controller.step(0.10, 0.10 + error, 20.0, 0.0 if k == 0 else PERIOD_S, 60.0)
    return command


def assert_safe(command: float):
    assert math.isfinite(command)
    assert -U_MAX <= command <= U_MAX


@pytest.mark.parametrize("slip", [math.nan, math.inf, -math.inf, 1.5, -3.0])
def test_bad_slip_holds_the_last_command_without_raising_pressure(controller, slip):
    raising = run_good(controller)
    assert raising > 0.0
    command = controller.step(slip, 0.12, 20.0, PERIOD_S, 60.0)
    assert_safe(command)
    assert command == 0.0  # the last command was a pressure increase: hold the pressure instead
    diag = controller.diagnostics
    assert diag.rejected_samples == 1 and diag.last_status == STATUS_REJECTED


def test_bad_slip_keeps_a_pressure_release(controller):
    releasing = run_good(controller, error=-0.05)
    assert releasing < 0.0
    command = controller.step(math.nan, 0.12, 20.0, PERIOD_S, 60.0)
    assert command == releasing
    assert controller.diagnostics.rejected_samples == 1


@pytest.mark.parametrize("speed", [math.nan, math.inf, -math.inf, -0.1, -30.0, 150.1, 1.7e308])
def test_bad_vehicle_speed_is_rejected(controller, speed):
    run_good(controller)
    command = controller.step(0.1, 0.12, speed, PERIOD_S, 60.0)
    assert_safe(command)
    assert command <= 0.0
    assert controller.diagnostics.rejected_samples == 1


@pytest.mark.parametrize("speed", [0.01, 0.3, 0.999])
def test_below_the_control_speed_the_brake_goes_to_full_pressure(controller, speed):
    # Released first (slip far above its reference), so a held pressure would stay low.
    assert run_good(controller, error=-0.05) < 0.0
    for wheel_speed_fraction in (1.0, 0.5, 0.0):  # rolling, slipping, locked
        slip = slip_ratio(speed, wheel_speed_fraction * speed / 0.25, 0.25)
        command = controller.step(slip, 0.12, speed, PERIOD_S, 60.0)
        assert command == U_MAX
    diag = controller.diagnostics
    assert diag.low_speed_samples == 3 and diag.rejected_samples == 0
    assert diag.last_status == STATUS_LOW_SPEED


def test_at_standstill_the_pressure_is_held(controller):
    run_good(controller)
    command = controller.step(slip_ratio(0.0, 0.0, 0.25), 0.12, 0.0, PERIOD_S, 60.0)
    assert command == 0.0  # the slip is undefined at v = 0: nothing to check the wheel against
    diag = controller.diagnostics
    assert diag.low_speed_samples == 1 and diag.rejected_samples == 0
    assert diag.last_status == STATUS_STANDSTILL


def test_a_slow_car_with_a_fast_wheel_is_rejected_not_braked(controller):
    # 0.5 m/s with the wheel at 20 m/s: a glitch of the speed signal, full brake would lock the
    # wheel of a car that is in fact fast.
    raising = run_good(controller)
    assert raising > 0.0
    command = controller.step(slip_ratio(0.5, 80.0, 0.25), 0.12, 0.5, PERIOD_S, 60.0)
    assert command == 0.0
    assert controller.diagnostics.rejected_samples == 1
    assert controller.diagnostics.low_speed_samples == 0


@pytest.mark.parametrize("dt_s", [0.0, -PERIOD_S, -10.0, math.nan, -math.inf])
def test_time_going_backwards_resets_the_law(controller, dt_s):
    run_good(controller, samples=200)
    fresh = SlipController(type(controller.law)())
    expected = fresh.step(0.10, 0.13, 20.0, 0.0, 60.0)
    command = controller.step(0.10, 0.13, 20.0, dt_s, 60.0)
    assert_safe(command)
    # After the reset the law answers like a new one given the same first sample.
    assert command == pytest.approx(expected)
    assert controller.diagnostics.time_resets == 1


def test_dafc_reset_on_backwards_time_forgets_the_adaptation():
    controller = SlipController(DafcSlipLaw(limits=ActuatorLimits(1e9, 1e9)))
    run_good(controller, samples=300, error=0.01)
    law = controller.law
    assert not np.allclose(law.consequents, law.initial_consequents)
    controller.step(0.1, 0.11, 20.0, -PERIOD_S, 60.0)
    np.testing.assert_array_equal(law.consequents, law.initial_consequents)


@pytest.mark.parametrize("dt_s", [0.06, 5.0, math.inf])
def test_gap_in_time_restarts_without_integrating(controller, dt_s):
    run_good(controller, samples=100)
    command = controller.step(0.10, 0.13, 20.0, dt_s, 60.0)
    assert_safe(command)
    diag = controller.diagnostics
    if math.isinf(dt_s):
        assert diag.time_resets == 1  # not a finite step: treated as a clock fault
    else:
        assert diag.time_gaps == 1 and diag.time_resets == 0


@pytest.mark.parametrize("reference", [None, math.nan, math.inf, -0.01, 1.01, -5.0, 42.0])
def test_missing_or_impossible_reference_tracks_the_fallback_slip(reference):
    for name, factory in LAWS.items():
        with_bad, with_fallback = SlipController(factory()), SlipController(factory())
        fallback = with_bad.settings.fallback_slip_ratio
        for k in range(30):
            dt_s = 0.0 if k == 0 else PERIOD_S
            bad = with_bad.step(0.05, reference, 20.0, dt_s, 60.0)
            good = with_fallback.step(0.05, fallback, 20.0, dt_s, 60.0)
            assert_safe(bad)
            assert bad == good, name
        assert with_bad.diagnostics.reference_fallbacks == 30
        assert with_bad.diagnostics.invalid_references == (0 if reference is None else 30)
        assert with_fallback.diagnostics.reference_fallbacks == 0


@pytest.mark.parametrize("reference", [0.0, 1.0])
def test_references_at_the_ends_of_the_range_are_accepted(controller, reference):
    controller.step(0.5, reference, 20.0, 0.0, 60.0)
    assert controller.diagnostics.reference_fallbacks == 0


def test_bad_pressure_measurement_is_ignored(controller):
    for pressure in (math.nan, math.inf, -math.inf):
        command = controller.step(0.1, 0.12, 20.0, PERIOD_S, pressure)
        assert_safe(command)
    assert controller.diagnostics.rejected_samples == 0


def test_guard_settings_are_validated():
    with pytest.raises(ValueError, match="fallback_slip_ratio"):
        GuardSettings(fallback_slip_ratio=1.5)
    with pytest.raises(ValueError, match="min_control_speed_m_s"):
        GuardSettings(min_control_speed_m_s=0.0)
    with pytest.raises(ValueError, match="max_step_s"):
        GuardSettings(max_step_s=math.nan)
    with pytest.raises(ValueError, match="max_vehicle_speed_m_s"):
        GuardSettings(max_vehicle_speed_m_s=0.5)


def test_slip_ratio_is_undefined_at_standstill_and_for_bad_inputs():
    assert slip_ratio(20.0, 80.0, 0.25) == pytest.approx(0.0)
    assert slip_ratio(20.0, 0.0, 0.25) == 1.0
    for omega, speed in ((80.0, 0.0), (80.0, -1.0), (math.nan, 20.0), (80.0, math.inf)):
        assert math.isnan(slip_ratio(speed, omega, 0.25))


anything = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                     st.sampled_from([0.0, -0.0, 1.0, -1.0, 0.12, 20.0, 150.0, 1e-300, 1e300,
                                     1.7e308]))


@settings(max_examples=300, deadline=None)
@given(samples=st.lists(st.tuples(anything, st.one_of(st.none(), anything), anything, anything,
                                  anything), min_size=1, max_size=40),
       name=st.sampled_from(sorted(LAWS)))
def test_no_input_sequence_gives_a_non_finite_or_out_of_range_command(samples, name):
    controller = SlipController(LAWS[name]())
    for slip, reference, speed, dt_s, pressure in samples:
        assert_safe(controller.step(slip, reference, speed, dt_s, pressure))
    diag = controller.diagnostics
    assert diag.samples == len(samples)
    assert math.isfinite(diag.adaptation_norm)
