"""Physics checks of the quarter car against closed forms (docs/design.md §2-§3)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from abs_stack.runs.stops import _stop_profile, ideal_stop, stop_metrics
from abs_plant.oracle import FullStateSlipTracker, OptimalSlipTable, constant_pressure_rate
from abs_plant.quarter_car import QuarterCar, VehicleParameters, free_rolling_state
from abs_plant.road import RoadSegment, Scenario, load_scenario, shipped_scenario_names
from abs_plant.simulation import simulate
from abs_plant.tire import optimal_slip, steady_state_mu_lumped

pytestmark = pytest.mark.unit

PARAMS = VehicleParameters()
G_EFF = PARAMS.normal_force_n / PARAMS.mass_kg


def road(*segments: tuple[float, float]) -> Scenario:
    """A scenario with the road (from_x m, theta), ... for QuarterCar.step."""
    return Scenario(name="road", road=tuple(RoadSegment(x, theta) for x, theta in segments))


@pytest.mark.parametrize("road", ["dry", "wet", "ice"])
def test_locked_wheel_decelerates_at_the_locked_steady_state_friction(road):
    scenario = load_scenario(road)
    run = simulate(scenario, constant_pressure_rate(PARAMS.pressure_rate_max_bar_s))
    locked = np.flatnonzero((run.omega_rad_s == 0.0) & (run.vehicle_speed_m_s > 5.0))
    assert locked.size > 200, "the wheel should lock under full pressure"
    # Skip the first 50 ms after locking: the bristles settle in well under that.
    window = locked[50:]
    deceleration = -np.gradient(run.vehicle_speed_m_s, run.time_s)[window]
    theta = scenario.road[0].theta
    expected = steady_state_mu_lumped(1.0, run.vehicle_speed_m_s[window], theta,
                                      PARAMS.tire) * G_EFF
    np.testing.assert_allclose(deceleration, expected, rtol=5e-3)


# (road, slip, settling time s): beyond the peak (0.2 on snow and ice) the first overshoot takes
# the heavy wheel ~1.2 s to recover, so those cases are compared later.
@pytest.mark.parametrize("road, slip, settle_s", [
    ("dry", 0.05, 0.5), ("dry", 0.1, 0.5), ("dry", 0.2, 0.5),
    ("snow", 0.05, 0.5), ("snow", 0.1, 0.5), ("snow", 0.2, 1.5),
    ("ice", 0.05, 0.5), ("ice", 0.1, 0.5), ("ice", 0.2, 1.5)])
def test_run_held_at_constant_slip_reaches_the_lumped_steady_state(road, slip, settle_s):
    scenario = load_scenario(road)
    run = simulate(scenario, FullStateSlipTracker(scenario, slip_reference=slip))
    settled = (run.time_s > settle_s) & (run.vehicle_speed_m_s > 5.0)
    assert settled.sum() > 100
    np.testing.assert_allclose(run.slip_ratio[settled], slip, atol=1e-3)
    expected = steady_state_mu_lumped(run.slip_ratio[settled], run.vehicle_speed_m_s[settled],
                                      scenario.road[0].theta, PARAMS.tire)
    np.testing.assert_allclose(run.friction_coefficient[settled], expected, rtol=5e-3)


def test_free_rolling_keeps_zero_slip_and_constant_speed():
    scenario = load_scenario("dry")
    run = simulate(scenario, constant_pressure_rate(0.0), time_limit_s=2.0)
    assert run.stop_reason == "time_limit"
    assert np.max(np.abs(run.slip_ratio)) < 1e-9
    assert np.ptp(run.vehicle_speed_m_s) < 1e-6
    assert np.all(run.brake_pressure_bar == 0.0)


# Uniform roads only: at a theta jump the bristle state is far from its new equilibrium, and the
# sigma1*z_dot term of the lumped LuGre model (not passive for large z_dot) then returns a few
# joules of bristle energy faster than it dissipates them; that is the model, not the integrator.
@pytest.mark.parametrize("road", ["dry", "wet", "snow", "ice"])
def test_energy_is_dissipated_never_created(road):
    scenario = load_scenario(road)
    run = simulate(scenario, FullStateSlipTracker(scenario))
    bristle_energy = (0.5 * PARAMS.normal_force_n * PARAMS.tire.sigma0_per_m
                      * run.bristle_deflection_m ** 2)
    energy = (0.5 * PARAMS.mass_kg * run.vehicle_speed_m_s ** 2
              + 0.5 * PARAMS.wheel_inertia_kg_m2 * run.omega_rad_s ** 2 + bristle_energy)
    # Allow 1 mJ per step of rounding; the energy falls by ~100 J per step while braking.
    assert np.all(np.diff(energy) <= 1e-3)
    assert energy[-1] < 0.01 * energy[0]


@settings(max_examples=40, deadline=None)
@given(commands=st.lists(st.floats(-1e5, 1e5), min_size=5, max_size=40),
       theta=st.floats(0.3, 12.0))
def test_state_stays_finite_and_within_limits_for_any_finite_command(commands, theta):
    car = QuarterCar(PARAMS)
    state = free_rolling_state(33.33, PARAMS)
    for command in commands:
        for _ in range(20):
            state = car.step(state, command, road((0.0, theta)), 1e-3)
        values = [state.vehicle_speed_m_s, state.omega_rad_s, state.bristle_deflection_m,
                  state.brake_pressure_bar, state.distance_m]
        assert all(math.isfinite(value) for value in values)
        assert state.omega_rad_s >= 0.0 and state.vehicle_speed_m_s >= 0.0
        assert 0.0 <= state.brake_pressure_bar <= PARAMS.pressure_max_bar


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_step_refuses_a_non_finite_pressure_rate(bad):
    car = QuarterCar(PARAMS)
    with pytest.raises(ValueError, match="finite"):
        car.step(free_rolling_state(30.0, PARAMS), bad, road((0.0, 1.0)), 1e-3)


def test_pressure_rate_is_clipped_to_the_actuator_limit():
    car = QuarterCar(PARAMS)
    state = car.step(free_rolling_state(30.0, PARAMS), 1e6, road((0.0, 1.0)), 1e-3)
    assert state.brake_pressure_bar == pytest.approx(PARAMS.pressure_rate_max_bar_s * 1e-3)


def test_brake_holds_a_stopped_wheel_without_turning_it_backwards():
    car = QuarterCar(PARAMS)
    state = free_rolling_state(10.0, PARAMS)
    for _ in range(2000):
        state = car.step(state, PARAMS.pressure_rate_max_bar_s, road((0.0, 1.0)), 1e-3)
    assert state.omega_rad_s == 0.0
    assert state.vehicle_speed_m_s < 10.0


def test_the_sub_steps_take_theta_where_the_wheel_is():
    """Across a jump at 2 m the state follows the uniform first road until a sub-step starts at
    or past the jump, and the second road's from there on."""
    car = QuarterCar(PARAMS)
    jump, first, second = road((0.0, 0.425), (2.0, 8.0)), road((0.0, 0.425)), road((0.0, 8.0))
    on_jump = on_first = free_rolling_state(30.0, PARAMS)
    starts = []
    while on_jump == on_first and len(starts) < 1000:
        starts.append(on_jump.distance_m)
        on_jump = car.step(on_jump, 1000.0, jump, 1e-3)
        on_first = car.step(on_first, 1000.0, first, 1e-3)
    # A step that started at or past 2 m would have read theta 8 in its first sub-step; the one
    # that differs is the first to reach it (a step travels < 30 mm).
    assert max(starts[:-1]) < 2.0 <= on_jump.distance_m
    assert starts[-1] > 2.0 - 0.03
    for _ in range(300):
        on_jump = car.step(on_jump, 0.0, jump, 1e-3)
    following = car.step(on_jump, 0.0, second, 1e-3)
    assert car.step(on_jump, 0.0, jump, 1e-3) == following
    assert car.friction_coefficient(following) < 0.5 * car.friction_coefficient(on_first)


def test_a_scenario_needs_a_road():
    with pytest.raises(ValueError, match="no segment"):
        Scenario(name="nowhere", road=())


@pytest.mark.parametrize("road", ["dry", "wet", "snow", "ice"])
def test_ideal_stop_matches_direct_quadrature_on_a_uniform_road(road):
    scenario = load_scenario(road)
    theta = scenario.road[0].theta
    speeds = np.linspace(0.5, scenario.initial_speed_m_s, 20001)
    _, mu_peak = optimal_slip(theta, speeds, PARAMS.tire)
    distance = np.trapezoid(speeds / (mu_peak * G_EFF), speeds)
    ideal = ideal_stop(scenario)
    assert ideal.stop_distance_m == pytest.approx(distance, rel=1e-4)


@pytest.mark.parametrize("road", shipped_scenario_names())
def test_oracle_stops_no_shorter_than_the_ideal_and_never_locks(road):
    scenario = load_scenario(road)
    run = simulate(scenario, FullStateSlipTracker(scenario))
    metrics = stop_metrics(run.time_s, run.vehicle_speed_m_s, run.slip_ratio, run.distance_m)
    ideal = ideal_stop(scenario)
    assert metrics.stop_distance_m >= ideal.stop_distance_m
    assert metrics.locked_time_s == 0.0


def test_ideal_stop_profiles_are_shared_read_only_and_follow_the_parameters():
    # The per-(theta, v0) profiles are cached: a second call reuses them and agrees exactly,
    # a caller cannot change them, and other vehicle parameters get their own.
    first = ideal_stop(load_scenario("dry_to_ice"))
    assert ideal_stop(load_scenario("dry_to_ice")) == first
    profile = _stop_profile(0.425, load_scenario("dry_to_ice").initial_speed_m_s, 0.5, 4001,
                            PARAMS)
    with pytest.raises(ValueError, match="read-only"):
        profile[1][0] = 0.0
    heavier = PARAMS.with_overrides(mass_kg=2.0 * PARAMS.mass_kg)
    assert ideal_stop(load_scenario("dry_to_ice"), heavier).stop_distance_m \
        > first.stop_distance_m


def test_oracle_tables_are_shared_read_only_and_follow_the_tyre():
    # The per-(theta, v0) lambda* grids are cached like the ideal's profiles: a second table of
    # the same road reads the same array, nobody can change it, and another tyre gets its own.
    first = OptimalSlipTable([0.425, 8.0], PARAMS, 33.33)
    second = OptimalSlipTable([8.0, 0.425], PARAMS, 33.33)
    assert first._slip[8.0] is second._slip[8.0]
    with pytest.raises(ValueError, match="read-only"):
        first._slip[8.0][0] = 0.0
    expected, _ = optimal_slip(8.0, first.speeds_m_s, PARAMS.tire)
    np.testing.assert_array_equal(first._slip[8.0], expected)
    stickier = PARAMS.with_overrides(**{"tire.mu_static": 2.0 * PARAMS.tire.mu_static})
    other = OptimalSlipTable([8.0], stickier, 33.33)
    assert other(8.0, 20.0) != first(8.0, 20.0)
    np.testing.assert_array_equal(other._slip[8.0],
                                  optimal_slip(8.0, other.speeds_m_s, stickier.tire)[0])


def test_ideal_stop_on_a_road_with_a_jump_lies_between_the_two_uniform_roads():
    dry, ice = ideal_stop(load_scenario("dry")), ideal_stop(load_scenario("ice"))
    jump = ideal_stop(load_scenario("dry_to_ice"))
    assert dry.stop_distance_m < jump.stop_distance_m < ice.stop_distance_m
    # The first 10 m are dry: the stop is the ice stop from the speed left after 10 m of dry.
    assert jump.stop_distance_m > 10.0
