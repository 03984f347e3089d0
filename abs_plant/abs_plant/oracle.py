"""Reference controllers with full state knowledge (for tests and benchmarks, not for the graph).

:class:`FullStateSlipTracker` is the "oracle" of the benchmarks: it knows v, omega, P, the tyre
force and the true road, and tracks a slip reference (by default the true lambda*(theta, v)) as
closely as the actuator limits allow.  Its law inverts the slip dynamics

    lambda_dot = R*(R*F + K_b*P)/(I*v) + (1 - lambda)*F/(m*v)

for the pressure that makes lambda_dot = -k_slip*(lambda - lambda_d), and drives P there with a
first-order pressure loop of bandwidth k_pressure (the command is the pressure rate u).

With a brake actuator (abs_plant.road.BrakeModel: d samples of delay, then the lag tau on the
applied rate u_a) it inverts both from the state it sees (u_a and the queued commands): it
predicts u_a and P at the instant the new command reaches the lag (d periods ahead, the queued
commands through the exact lag, P within its limits), asks the pressure loop for the rate
u* = k_pressure*(P_wanted - P_predicted), and commands the rate c that brings the lagged u_a to
u* by the end of that period: u* = c + (u_a - c)*exp(-T/tau).  Without lag and delay this is
the law above, number for number.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from abs_graph.kinematics import slip_ratio
from abs_plant.quarter_car import PlantState, VehicleParameters
from abs_plant.road import Scenario
from abs_plant.sensors import WheelMeasurement
from abs_plant.tire import LuGreParameters, optimal_slip


def _speed_grid(max_speed_m_s: float, speed_step_m_s: float) -> np.ndarray:
    """The table's speeds, m/s: from 0.2 to 2 m/s above the largest speed of the run."""
    return np.arange(0.2, max_speed_m_s + 2.0, speed_step_m_s)


@lru_cache(maxsize=256)
def _optimal_slip_on_grid(theta: float, max_speed_m_s: float, speed_step_m_s: float,
                          tire: LuGreParameters) -> np.ndarray:
    """lambda*(theta, v) on :func:`_speed_grid`, read-only.

    Cached: the peak search takes 11-26 ms per theta (v0 10-40 m/s), and a sweep builds tables
    for the same (theta, v0) pairs again and again (bench_sweep: 924 grids, 105 different).
    """
    slip, _ = optimal_slip(theta, _speed_grid(max_speed_m_s, speed_step_m_s), tire)
    slip.flags.writeable = False
    return slip


class OptimalSlipTable:
    """lambda*(theta, v) of the lumped model for the few theta values of one scenario.

    The peak finder is vectorised but too slow to call every millisecond; the table samples it
    on a fine speed grid per road theta and interpolates linearly in v.
    """

    def __init__(self, thetas, params: VehicleParameters, max_speed_m_s: float,
                 speed_step_m_s: float = 0.05):
        self._slip = {theta: _optimal_slip_on_grid(theta, max_speed_m_s, speed_step_m_s,
                                                   params.tire)
                      for theta in sorted({float(t) for t in thetas})}
        self.speeds_m_s = _speed_grid(max_speed_m_s, speed_step_m_s)

    def __call__(self, theta: float, vehicle_speed_m_s: float) -> float:
        return float(np.interp(vehicle_speed_m_s, self.speeds_m_s, self._slip[float(theta)]))


class FullStateSlipTracker:
    """Tracks a slip reference with full knowledge of the plant state and the road.

    Args:
        scenario: the road (theta(x) is read at the true distance) and the brake; its
            ``vehicle`` values are applied over ``params`` (the plant's truth).
        params: the plant's parameters (exact, it is an oracle).
        slip_reference: None for the true lambda*(theta, v), or a constant slip ratio.
        slip_bandwidth_per_s: k_slip, 1/s.
        pressure_bandwidth_per_s: k_pressure, 1/s.
    """

    def __init__(self, scenario: Scenario, params: VehicleParameters | None = None,
                 slip_reference: float | None = None, slip_bandwidth_per_s: float = 60.0,
                 pressure_bandwidth_per_s: float = 400.0, period_s: float = 1e-3):
        self.params = (params or VehicleParameters()).with_overrides(**scenario.vehicle)
        self.scenario = scenario
        self.period_s = period_s
        lag_s = scenario.brake.lag_s
        # Over one period T the lag keeps exp(-T/tau) of u_a's distance to its input, and P
        # gains c*T + (u_a - c)*tau*(1 - exp(-T/tau)) (abs_plant.quarter_car's discretisation).
        self._lag_decay = math.exp(-period_s / lag_s) if lag_s > 0.0 else 0.0
        self._lag_gain_s = lag_s * (1.0 - self._lag_decay)
        self.constant_slip = slip_reference
        self.table = None if slip_reference is not None else OptimalSlipTable(
            [segment.theta for segment in scenario.road], self.params,
            scenario.initial_speed_m_s)
        self.slip_bandwidth_per_s = slip_bandwidth_per_s
        self.pressure_bandwidth_per_s = pressure_bandwidth_per_s

    def slip_target(self, state: PlantState) -> float:
        if self.table is None:
            return self.constant_slip
        return self.table(self.scenario.theta_at(state.distance_m), state.vehicle_speed_m_s)

    def __call__(self, time_s: float, measured: WheelMeasurement, state: PlantState) -> float:
        p = self.params
        v = max(state.vehicle_speed_m_s, 0.1)
        slip = slip_ratio(v, state.omega_rad_s, p.wheel_radius_m, standstill=0.0)
        force = state.friction_force_n
        wanted_slip_rate = -self.slip_bandwidth_per_s * (slip - self.slip_target(state))
        # Solve lambda_dot = wanted for P (see the module docstring).
        brake_torque = (p.wheel_inertia_kg_m2 * v / p.wheel_radius_m
                        * (wanted_slip_rate - (1.0 - slip) * force / (p.mass_kg * v))
                        - p.wheel_radius_m * force)
        wanted_pressure = min(max(brake_torque / p.brake_gain_nm_per_bar, 0.0), p.pressure_max_bar)
        if self.scenario.brake.lag_s == 0.0 and not state.queued_pressure_rates_bar_s:
            return self.pressure_bandwidth_per_s * (wanted_pressure - state.brake_pressure_bar)
        pressure, applied = self._predicted_brake(state)
        wanted_rate = self.pressure_bandwidth_per_s * (wanted_pressure - pressure)
        return (wanted_rate - self._lag_decay * applied) / (1.0 - self._lag_decay)

    def _predicted_brake(self, state: PlantState) -> tuple[float, float]:
        """(P bar, u_a bar/s) when the command given now reaches the lag: the queued commands
        played through the lag, P kept within [0, P_max].
        """
        pressure, applied = state.brake_pressure_bar, state.applied_pressure_rate_bar_s
        for command in state.queued_pressure_rates_bar_s:
            pressure += command * self.period_s + (applied - command) * self._lag_gain_s
            pressure = min(max(pressure, 0.0), self.params.pressure_max_bar)
            applied = command + (applied - command) * self._lag_decay
        return pressure, applied


def constant_pressure_rate(pressure_rate_bar_s: float):
    """Open-loop controller that always commands the same pressure rate (e.g. +U_max: lock)."""
    def controller(time_s: float, measured: WheelMeasurement, state: PlantState) -> float:
        return pressure_rate_bar_s
    return controller
