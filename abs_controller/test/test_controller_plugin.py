"""Plug-in check: the DAFC with its default gains on a vehicle that is not the project's plant.

The plant below is written here and shares nothing with abs_plant: a quarter car with a static
mu-lambda tyre curve (Burckhardt, or Pacejka's magic formula), a real-size wheel (I = 1.2
kg*m^2 instead of the pinned 12.891), another mass, radius and brake gain, its own actuator
limits, its own clock (stamps in integer nanoseconds from an arbitrary start, period 2 or 5 ms)
and its own integrator (semi-implicit Euler on fixed sub-steps).  The controller is told only
R, K_b and I; lambda_d is a constant 0.12.  Target (issue 6): RMS(lambda - lambda_d) <= 0.02 after
the first 0.2 s while v > 3 m/s, and the wheel never locks while v > 3 m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pytest

from abs_controller.dafc import DafcGains, DafcSlipLaw
from abs_controller.slip_control import SlipController, VehicleConstants
from abs_graph.kinematics import slip_ratio

pytestmark = pytest.mark.unit

SLIP_REFERENCE = 0.12
GRAVITY_M_S2 = 9.81


def burckhardt(c1: float, c2: float, c3: float, c4: float) -> Callable[[float, float], float]:
    """Burckhardt tyre mu(lambda, v) = (c1*(1 - exp(-c2*lambda)) - c3*lambda)*exp(-c4*lambda*v)."""
    def mu(slip: float, speed_m_s: float) -> float:
        return (c1 * (1.0 - math.exp(-c2 * slip)) - c3 * slip) * math.exp(-c4 * slip * speed_m_s)
    return mu


def magic_formula(b: float, c: float, d: float, e: float) -> Callable[[float, float], float]:
    """Pacejka's magic formula mu(lambda) = D*sin(C*atan(x - E*(x - atan(x)))), x = B*lambda."""
    def mu(slip: float, speed_m_s: float) -> float:
        x = b * slip
        return d * math.sin(c * math.atan(x - e * (x - math.atan(x))))
    return mu


TYRES = {
    # Burckhardt's published coefficients (peaks: dry ~0.17, wet ~0.13).
    "burckhardt_dry_asphalt": burckhardt(1.2801, 23.99, 0.52, 0.03),
    "burckhardt_wet_asphalt": burckhardt(0.857, 33.822, 0.347, 0.03),
    "magic_formula_dry": magic_formula(10.0, 1.9, 1.0, 0.97),
}


@dataclass(frozen=True)
class OtherCar:
    mass_kg: float = 350.0
    wheel_radius_m: float = 0.31
    wheel_inertia_kg_m2: float = 1.2
    brake_gain_nm_per_bar: float = 15.0
    pressure_rate_max_bar_s: float = 1500.0
    pressure_max_bar: float = 180.0
    initial_speed_m_s: float = 27.8
    stop_speed_m_s: float = 0.5
    substep_s: float = 5e-5
    #: tau of a leaking brake line, dP/dt = u - P/tau (s); inf: no leak.
    brake_leak_time_constant_s: float = math.inf
    #: hydraulics: the rate command reaches the caliper this much later (s, a whole number of
    #: sub-steps) and through a first-order lag of this time constant (s); 0: none.
    brake_delay_s: float = 0.0
    brake_lag_s: float = 0.0


def brake_other_car(controller: SlipController, tyre, car: OtherCar, period_ns: int,
                    start_ns: int = 1_234_567_000_000):
    """Run the other car from free rolling until it stops; rows of (t, v, lambda, norm)."""
    normal_force_n = car.mass_kg * GRAVITY_M_S2
    speed, omega = car.initial_speed_m_s, car.initial_speed_m_s / car.wheel_radius_m
    pressure = 0.0
    substeps = round(period_ns * 1e-9 / car.substep_s)
    h = period_ns * 1e-9 / substeps
    rows = []
    stamp_ns, previous_ns = start_ns, None
    # The rate commands on their way to the caliper, one per sub-step, and the applied rate.
    in_flight = [0.0] * round(car.brake_delay_s / car.substep_s)
    applied = 0.0
    lag_decay = math.exp(-h / car.brake_lag_s) if car.brake_lag_s > 0.0 else 0.0
    while speed > car.stop_speed_m_s and len(rows) < 20 * 10**9 // period_ns:
        slip = slip_ratio(speed, omega, car.wheel_radius_m)
        dt_s = 0.0 if previous_ns is None else (stamp_ns - previous_ns) * 1e-9
        command = controller.step(slip, SLIP_REFERENCE, speed, dt_s, pressure)
        rows.append(((stamp_ns - start_ns) * 1e-9, speed, slip,
                     controller.diagnostics.adaptation_norm))
        rate = min(max(command, -car.pressure_rate_max_bar_s), car.pressure_rate_max_bar_s)
        for _ in range(substeps):
            tyre_slip = min(max((speed - car.wheel_radius_m * omega) / speed, 0.0), 1.0)
            force = tyre(tyre_slip, speed) * normal_force_n
            speed = max(speed - force / car.mass_kg * h, 0.0)
            omega = max(omega + (car.wheel_radius_m * force - car.brake_gain_nm_per_bar
                                 * pressure) / car.wheel_inertia_kg_m2 * h, 0.0)
            in_flight.append(rate)
            delayed = in_flight.pop(0)
            applied = delayed + (applied - delayed) * lag_decay
            leak = pressure / car.brake_leak_time_constant_s
            pressure = min(max(pressure + (applied - leak) * h, 0.0), car.pressure_max_bar)
        previous_ns, stamp_ns = stamp_ns, stamp_ns + period_ns
    return np.array(rows)


CASES = [("burckhardt_dry_asphalt", 5_000_000), ("burckhardt_dry_asphalt", 2_000_000),
         ("burckhardt_wet_asphalt", 5_000_000), ("magic_formula_dry", 2_000_000)]


def law_for(car: OtherCar, **gains) -> DafcSlipLaw:
    """The DAFC told only the other car's R, K_b and I (default gains unless overridden)."""
    return DafcSlipLaw(vehicle=VehicleConstants(
        wheel_radius_m=car.wheel_radius_m, brake_gain_nm_per_bar=car.brake_gain_nm_per_bar,
        wheel_inertia_kg_m2=car.wheel_inertia_kg_m2), gains=DafcGains(**gains))


def tracking_rms(rows) -> float:
    tracked = (rows[:, 0] >= 0.2) & (rows[:, 1] > 3.0)
    assert np.count_nonzero(tracked) > 200
    return math.sqrt(float(np.mean((rows[tracked, 2] - SLIP_REFERENCE) ** 2)))


@pytest.fixture(scope="module")
def plugin_runs():
    car = OtherCar()
    runs = {}
    for tyre_name, period_ns in CASES:
        law = law_for(car)
        runs[tyre_name, period_ns] = (brake_other_car(SlipController(law), TYRES[tyre_name], car,
                                                      period_ns), law)
    return runs


@pytest.mark.parametrize("tyre_name, period_ns", CASES)
def test_default_gains_track_on_another_vehicle(plugin_runs, tyre_name, period_ns):
    rows, _ = plugin_runs[tyre_name, period_ns]
    assert rows[-1, 1] <= OtherCar().stop_speed_m_s + 0.5  # it stopped, not the row limit
    assert tracking_rms(rows) <= 0.02


@pytest.mark.parametrize("tyre_name, period_ns", CASES)
def test_default_gains_never_lock_another_vehicle(plugin_runs, tyre_name, period_ns):
    rows, _ = plugin_runs[tyre_name, period_ns]
    assert rows[rows[:, 1] > 3.0, 2].max() < 0.99


@pytest.mark.parametrize("tyre_name, period_ns", CASES)
def test_adaptation_bounded_on_another_vehicle(plugin_runs, tyre_name, period_ns):
    rows, law = plugin_runs[tyre_name, period_ns]
    assert rows[:, 3].max() <= law.adaptation_bound * (1.0 + 1e-12)


def test_adaptation_learns_an_unmodelled_load():
    """A leaking brake line (tau = 0.5 s) needs a steady pressure rate the linear law does not
    give: the adaptation learns it within the stop and cuts the tracking error at least in half
    (kappa = 0 is the same controller with its rule consequents frozen).
    """
    car = OtherCar(brake_leak_time_constant_s=0.5)
    frozen = tracking_rms(brake_other_car(SlipController(law_for(car, adaptation_rate_per_s3=0.0)),
                                          TYRES["burckhardt_dry_asphalt"], car, 5_000_000))
    adapted = tracking_rms(brake_other_car(SlipController(law_for(car)),
                                           TYRES["burckhardt_dry_asphalt"], car, 5_000_000))
    assert adapted <= 0.5 * frozen
    assert adapted <= 0.02


LAGGED_CAR = OtherCar(brake_lag_s=0.010, brake_delay_s=0.002)


def law_told_only_the_radius(car: OtherCar) -> DafcSlipLaw:
    """The self-tuning DAFC told the other car's R and nothing else (I, K_b, limits, bounds:
    the package defaults -- the pinned vehicle's 12.891 kg*m^2 and 25 N*m/bar as the start).
    """
    return DafcSlipLaw(vehicle=VehicleConstants(wheel_radius_m=car.wheel_radius_m))


def tracking_rms_after(rows, start_s: float) -> float:
    tracked = (rows[:, 0] >= start_s) & (rows[:, 1] > 3.0)
    assert np.count_nonzero(tracked) > 200
    return math.sqrt(float(np.mean((rows[tracked, 2] - SLIP_REFERENCE) ** 2)))


@pytest.fixture(scope="module")
def radius_only_runs():
    runs = {}
    for tyre_name, period_ns in CASES:
        law = law_told_only_the_radius(LAGGED_CAR)
        runs[tyre_name, period_ns] = (brake_other_car(SlipController(law), TYRES[tyre_name],
                                                      LAGGED_CAR, period_ns), law)
    return runs


@pytest.mark.parametrize("tyre_name, period_ns", CASES)
def test_told_only_the_radius_tracks_a_lagged_brake(radius_only_runs, tyre_name, period_ns):
    """Issue 17: told only R, with a 10 ms lag and a 2 ms delay in the other car's brake, the
    self-tuning DAFC tracks lambda_d: RMS <= 0.01 after 0.3 s, no lock above 3 m/s, and it
    identified the input gain R*K_b/I (3.875 m/(bar*s^2), eight times the starting point's).
    """
    rows, law = radius_only_runs[tyre_name, period_ns]
    assert rows[-1, 1] <= LAGGED_CAR.stop_speed_m_s + 0.5
    assert tracking_rms_after(rows, 0.3) <= 0.01
    assert rows[rows[:, 1] > 3.0, 2].max() < 0.99
    identified = law.identification_values()
    assert identified["identification_trusted"]
    true_gain = (LAGGED_CAR.wheel_radius_m * LAGGED_CAR.brake_gain_nm_per_bar
                 / LAGGED_CAR.wheel_inertia_kg_m2)
    assert identified["identified_gain_constant_m_per_bar_s2"] == pytest.approx(true_gain,
                                                                                rel=0.02)


def main() -> None:
    """Print the measured numbers (the tests assert them):
    ``python abs_controller/test/test_controller_plugin.py`` after ``. scripts/env.sh``.
    """
    car = OtherCar()
    for tyre_name, period_ns in CASES:
        law = law_for(car)
        rows = brake_other_car(SlipController(law), TYRES[tyre_name], car, period_ns)
        print(f"{tyre_name:24s} {period_ns / 1e6:3.0f} ms  RMS {tracking_rms(rows):.4f}  "
              f"max slip (v > 3) {rows[rows[:, 1] > 3.0, 2].max():.3f}  "
              f"max|theta_c| {rows[:, 3].max():.1f} / bound {law.adaptation_bound:.1f}")
    leaking = OtherCar(brake_leak_time_constant_s=0.5)
    for label, gains in (("frozen (kappa = 0)", {"adaptation_rate_per_s3": 0.0}),
                         ("adapted (default)", {})):
        rows = brake_other_car(SlipController(law_for(leaking, **gains)),
                               TYRES["burckhardt_dry_asphalt"], leaking, 5_000_000)
        print(f"leaking brake tau 0.5 s, {label:18s}: RMS {tracking_rms(rows):.4f}")
    for tyre_name, period_ns in CASES:
        law = law_told_only_the_radius(LAGGED_CAR)
        rows = brake_other_car(SlipController(law), TYRES[tyre_name], LAGGED_CAR, period_ns)
        print(f"told only R, 10 ms + 2 ms brake: {tyre_name:24s} {period_ns / 1e6:3.0f} ms  RMS "
              f"(after 0.3 s) {tracking_rms_after(rows, 0.3):.4f}  max slip (v > 3) "
              f"{rows[rows[:, 1] > 3.0, 2].max():.3f}  {law.identification_values()}")


if __name__ == "__main__":
    main()
