"""Excitation handling of the theta observer (issue 4): theta is not observable while the
relative velocity is small (free rolling, standstill) or the wheel is locked, so the adaptation
freezes there; `valid` comes from the observer's own excited time and output residual only.
"""

from __future__ import annotations

import numpy as np
import pytest

from abs_estimator.observer import ObserverParameters, ThetaObserver, estimate_run
from abs_plant.oracle import FullStateSlipTracker, constant_pressure_rate
from abs_plant.road import load_scenario
from abs_plant.simulation import simulate

pytestmark = pytest.mark.unit


def observe(trajectory, omega=None, observer=None):
    observer = observer or ThetaObserver()
    omega = trajectory.measured_omega_rad_s if omega is None else omega
    return observer, estimate_run(observer, trajectory.time_s, omega,
                                  trajectory.brake_pressure_bar)


@pytest.mark.parametrize("road", ["dry", "ice"])
def test_free_rolling_never_adapts_and_is_never_valid(road):
    trajectory = simulate(load_scenario(road), constant_pressure_rate(0.0), time_limit_s=2.0)
    observer, estimate = observe(trajectory)
    np.testing.assert_array_equal(estimate.theta_hat, observer.params.theta_initial)
    assert not estimate.excited.any()
    assert not estimate.valid.any(), "two seconds of rolling must not make the estimate valid"


def test_standstill_with_the_brake_on_never_adapts():
    observer = ThetaObserver()
    for _ in range(2000):
        out = observer.step(0.0, 80.0, 1e-3)
    assert out.theta_hat == observer.params.theta_initial
    assert not out.valid and out.vehicle_speed_hat_m_s == 0.0


@pytest.mark.parametrize("road", ["dry", "ice"])
def test_locked_wheel_freezes_the_estimate_and_keeps_the_speed(road):
    scenario = load_scenario(road)
    trajectory = simulate(scenario, constant_pressure_rate(2000.0), time_limit_s=3.0)
    observer, estimate = observe(trajectory)
    lock = int(np.argmax(trajectory.omega_rad_s == 0.0))
    assert lock > 0
    frozen = estimate.theta_hat[lock:]
    np.testing.assert_array_equal(frozen, frozen[0])
    theta = scenario.road[0].theta
    assert abs(frozen[0] - theta) / theta < 0.05, "it had converged before the lock"
    moving = trajectory.vehicle_speed_m_s > 3.0
    speed_error = estimate.vehicle_speed_hat_m_s - trajectory.vehicle_speed_m_s
    assert np.max(np.abs(speed_error[moving])) < 0.1
    # A locked wheel says nothing about a road that may change: valid lapses after stale_time_s.
    stale = int(round((observer.params.stale_time_s + 0.01) / 1e-3))
    assert estimate.valid[lock] and not estimate.valid[lock + stale:][moving[lock + stale:]].any()


def test_an_inconsistent_wheel_speed_makes_the_estimate_invalid():
    scenario = load_scenario("dry")
    trajectory = simulate(scenario, FullStateSlipTracker(scenario))
    fault = int(np.argmax(trajectory.time_s >= 0.8))
    omega = trajectory.measured_omega_rad_s.copy()
    omega[fault:] += 3.0  # a wheel-speed sensor offset the model cannot explain
    _, estimate = observe(trajectory, omega=omega)
    assert estimate.valid[fault - 1]
    assert not estimate.valid[fault:fault + 30].all()
    assert estimate.residual_rms_rad_s[fault:fault + 30].max() > 0.25


def test_valid_needs_the_excited_time_not_the_elapsed_time():
    # Same run, observer started with a longer required excitation: valid comes later by that.
    scenario = load_scenario("wet")
    trajectory = simulate(scenario, FullStateSlipTracker(scenario), time_limit_s=1.0)
    first_valid = []
    for needed_s in (0.2, 0.4):
        observer = ThetaObserver(params=ObserverParameters(valid_excited_time_s=needed_s))
        _, estimate = observe(trajectory, observer=observer)
        excited_from = trajectory.time_s[np.argmax(estimate.excited)]
        first_valid.append(trajectory.time_s[np.argmax(estimate.valid)] - excited_from)
    assert first_valid[0] == pytest.approx(0.2, abs=2e-3)
    assert first_valid[1] == pytest.approx(0.4, abs=2e-3)
