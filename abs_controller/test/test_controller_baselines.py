"""Unit behaviour of the comparison laws (abs_controller.baselines)."""

from __future__ import annotations

import math

import pytest

from abs_controller.baselines import BangBangSlipLaw, PidGains, PidSlipLaw
from abs_controller.slip_control import ActuatorLimits, VehicleConstants

pytestmark = pytest.mark.unit

U_MAX = ActuatorLimits().pressure_rate_max_bar_s


def test_bang_bang_commands_full_rate_by_the_sign_of_the_error():
    law = BangBangSlipLaw(hysteresis_slip=0.0)
    assert law.update(0.01, 20.0, 0.0, 50.0) == U_MAX
    assert law.update(-0.01, 20.0, 1e-3, 50.0) == -U_MAX
    assert not law.saturated


def test_bang_bang_keeps_its_command_inside_the_hysteresis_band():
    law = BangBangSlipLaw(hysteresis_slip=0.005)
    assert law.update(0.01, 20.0, 0.0, 50.0) == U_MAX
    assert law.update(-0.004, 20.0, 1e-3, 50.0) == U_MAX    # inside the band: keep
    assert law.update(-0.006, 20.0, 1e-3, 50.0) == -U_MAX   # out of it: switch
    assert law.update(0.004, 20.0, 1e-3, 50.0) == -U_MAX


def test_bang_bang_flags_a_pressure_limit_as_saturation():
    law = BangBangSlipLaw()
    assert law.update(0.05, 20.0, 0.0, 200.0) == U_MAX
    assert law.saturated
    assert law.update(-0.05, 20.0, 1e-3, 0.0) == -U_MAX
    assert law.saturated


def test_bang_bang_restart_forgets_the_previous_direction():
    law = BangBangSlipLaw(hysteresis_slip=0.005)
    law.update(0.05, 20.0, 0.0, 50.0)
    law.restart()
    assert law.update(-0.001, 20.0, 0.0, 50.0) == -U_MAX


def test_bang_bang_refuses_a_negative_hysteresis():
    with pytest.raises(ValueError, match="hysteresis"):
        BangBangSlipLaw(hysteresis_slip=-0.01)


def test_pid_is_scheduled_by_the_inverse_input_gain():
    vehicle = VehicleConstants()
    gains = PidGains(integral_per_s3=0.0, derivative_per_s=0.0)
    law = PidSlipLaw(vehicle=vehicle, gains=gains)
    command = law.update(0.001, 10.0, 0.0, 50.0)
    assert command == pytest.approx(gains.proportional_per_s2 * 0.001
                                    * vehicle.pressure_rate_per_slip_acceleration(10.0))


def test_pid_integrates_the_error_with_the_actual_time_step():
    law = PidSlipLaw(gains=PidGains(derivative_per_s=0.0))
    law.update(0.001, 10.0, 0.0, 50.0)
    law.update(0.001, 10.0, 2e-3, 50.0)
    law.update(0.001, 10.0, 5e-3, 50.0)
    assert law.error_integral_s == pytest.approx(0.001 * 7e-3)


def test_pid_anti_windup_stops_the_integral_while_saturated():
    law = PidSlipLaw()
    law.update(0.2, 30.0, 0.0, 50.0)          # a large error: the command saturates at +U_max
    assert law.saturated
    for _ in range(100):
        assert law.update(0.2, 30.0, 1e-3, 50.0) == U_MAX
    assert law.error_integral_s == 0.0
    law.update(-0.2, 30.0, 1e-3, 50.0)        # the error reverses: integrating unwinds again
    assert law.error_integral_s == pytest.approx(-0.2e-3)


def test_pid_derivative_filter_follows_a_ramp():
    """A ramp of the error at 1/s: the filtered derivative converges to 1/s."""
    law = PidSlipLaw()
    for k in range(200):
        law.update(-0.05 + 1e-3 * k, 30.0, 0.0 if k == 0 else 1e-3, 50.0)  # 1 ms steps
    assert law.error_rate_per_s == pytest.approx(1.0, rel=1e-6)


def test_pid_refuses_negative_gains():
    with pytest.raises(ValueError, match="integral_per_s3"):
        PidGains(integral_per_s3=-1.0)
    with pytest.raises(ValueError, match="derivative_filter_s"):
        PidGains(derivative_filter_s=math.nan)
