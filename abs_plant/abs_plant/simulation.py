"""One-process closed loop: the quarter car, a scenario and any controller, without ROS.

The graph's plant node runs the same :class:`~abs_plant.quarter_car.QuarterCar` and
:class:`~abs_plant.sensors.WheelSensor`; this loop is what the offline tests, the benchmarks and
the sweeps use.  Sample k is taken at t_k = k*T_s, the controller answers with the pressure rate
held over [t_k, t_k + T_s), and the run ends at the first sample with v <= the stop speed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from abs_plant.quarter_car import (PlantState, QuarterCar, VehicleParameters, clip_pressure_rate,
                                   free_rolling_state, slip_ratio)
from abs_plant.road import Scenario
from abs_plant.sensors import WheelMeasurement, WheelSensor

DEFAULT_PERIOD_S = 1e-3
DEFAULT_SUBSTEPS = 10
DEFAULT_STOP_SPEED_M_S = 0.5
DEFAULT_TIME_LIMIT_S = 60.0

#: controller(time_s, measurement, true_state) -> pressure rate u (bar/s).  The true state is
#: there for oracles; a real controller reads only the measurement.
Controller = Callable[[float, WheelMeasurement, PlantState], float]


@dataclass
class Trajectory:
    """Samples of one run, all arrays of length ``steps`` (sample k at t_k = k*T_s).

    Attributes:
        time_s, vehicle_speed_m_s, omega_rad_s, slip_ratio, bristle_deflection_m,
        brake_pressure_bar, theta, friction_coefficient, distance_m: true state at t_k
            (friction_coefficient is the mean mu over the sub-step ending at t_k).
        measured_omega_rad_s, measured_vehicle_speed_m_s: what wheel_state carried.
        pressure_rate_bar_s: the command applied over [t_k, t_k + T_s) (after clipping).
        stop_reason: "stopped" (v <= stop speed) or "time_limit".
    """

    time_s: np.ndarray
    vehicle_speed_m_s: np.ndarray
    omega_rad_s: np.ndarray
    slip_ratio: np.ndarray
    bristle_deflection_m: np.ndarray
    brake_pressure_bar: np.ndarray
    theta: np.ndarray
    friction_coefficient: np.ndarray
    distance_m: np.ndarray
    measured_omega_rad_s: np.ndarray
    measured_vehicle_speed_m_s: np.ndarray
    pressure_rate_bar_s: np.ndarray
    stop_reason: str

    @property
    def steps(self) -> int:
        return int(self.time_s.size)


def simulate(scenario: Scenario, controller: Controller,
             params: VehicleParameters | None = None, period_s: float = DEFAULT_PERIOD_S,
             substeps: int = DEFAULT_SUBSTEPS, stop_speed_m_s: float = DEFAULT_STOP_SPEED_M_S,
             time_limit_s: float = DEFAULT_TIME_LIMIT_S) -> Trajectory:
    """Run ``controller`` against the plant on ``scenario`` until the stop or the time limit."""
    params = params or VehicleParameters()
    car = QuarterCar(params, substeps=substeps)
    sensor = WheelSensor(scenario.sensors, period_s)
    state = free_rolling_state(scenario.initial_speed_m_s, params)
    rows: list[tuple] = []
    max_steps = int(round(time_limit_s / period_s))
    stop_reason = "time_limit"
    for k in range(max_steps + 1):
        time_s = k * period_s
        measured = sensor.measure(state.omega_rad_s, state.brake_pressure_bar,
                                  state.vehicle_speed_m_s)
        stopped = state.vehicle_speed_m_s <= stop_speed_m_s
        command = 0.0 if stopped else clip_pressure_rate(
            float(controller(time_s, measured, state)), params)
        rows.append((time_s, state.vehicle_speed_m_s, state.omega_rad_s,
                     slip_ratio(state.vehicle_speed_m_s, state.omega_rad_s, params.wheel_radius_m),
                     state.bristle_deflection_m, state.brake_pressure_bar,
                     scenario.theta_at(state.distance_m), car.friction_coefficient(state),
                     state.distance_m, measured.omega_rad_s, measured.vehicle_speed_m_s, command))
        if stopped:
            stop_reason = "stopped"
            break
        if k < max_steps:
            state = car.step(state, command, scenario.theta_at, period_s)
    columns = [np.array(column) for column in zip(*rows)]
    return Trajectory(*columns, stop_reason=stop_reason)
