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

from abs_graph.kinematics import slip_ratio
from abs_plant.quarter_car import (PlantState, QuarterCar, VehicleParameters, clip_pressure_rate,
                                   free_rolling_state)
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
        measured_omega_rad_s, measured_vehicle_speed_m_s, measured_brake_pressure_bar: what
            wheel_state carried (the speed NaN without a speed sensor).
        measured_acceleration_m_s2: what imu carried (a_x, NaN without an accelerometer).
        applied_pressure_rate_bar_s: the brake's applied rate u_a at t_k (true state).
        pressure_rate_bar_s: the command given over [t_k, t_k + T_s) (after clipping; the
            brake applies it after its delay and lag).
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
    measured_brake_pressure_bar: np.ndarray
    measured_acceleration_m_s2: np.ndarray
    applied_pressure_rate_bar_s: np.ndarray
    pressure_rate_bar_s: np.ndarray
    stop_reason: str

    @property
    def steps(self) -> int:
        return int(self.time_s.size)


@dataclass(frozen=True)
class Sample:
    """Everything the plant knows at sample k (what the node publishes at t_k).

    Attributes:
        step_index: k.
        time_ns: t_k = k*T_s, integer nanoseconds.
        measurement: what wheel_state carries.
        state: the true state at t_k.
        slip_ratio, theta, friction_coefficient: ground truth at t_k.
        end_reason: None while the run goes on; "stopped" (v <= stop speed) or "time_limit"
            when this is the last sample of the run.
    """

    step_index: int
    time_ns: int
    measurement: WheelMeasurement
    state: PlantState
    slip_ratio: float
    theta: float
    friction_coefficient: float
    end_reason: str | None


class PlantRun:
    """A braking run of the quarter car, one sample and one command at a time.

    The graph's plant node and :func:`simulate` both drive this object, so the two give the same
    numbers.  Call :meth:`sample` once per step (the sensor models are stateful), then
    :meth:`advance` with the command for that sample, unless the sample ended the run.

    The scenario's ``vehicle`` values replace those of ``params`` (the plant's truth, issue
    16), and its brake model (lag, delay in whole samples of the period) sits between the
    command and the caliper.

    Args:
        scenario: road, initial speed, sensor models, true vehicle and brake.
        params: vehicle parameters (the scenario's ``vehicle`` block applied over them).
        period_ns: control period T_s in integer nanoseconds.
        substeps: integration sub-steps per period.
        stop_speed_m_s: the run ends at the first sample with v <= this.
        time_limit_s: the run ends at the first sample with t_k >= this.

    Raises:
        ValueError: the scenario's brake delay is not a whole number of periods.
    """

    def __init__(self, scenario: Scenario, params: VehicleParameters | None = None,
                 period_ns: int = 1_000_000, substeps: int = DEFAULT_SUBSTEPS,
                 stop_speed_m_s: float = DEFAULT_STOP_SPEED_M_S,
                 time_limit_s: float = DEFAULT_TIME_LIMIT_S):
        if period_ns <= 0:
            raise ValueError(f"period_ns must be > 0, got {period_ns}")
        self.scenario = scenario
        self.params = (params or VehicleParameters()).with_overrides(**scenario.vehicle)
        self.period_ns = int(period_ns)
        self.period_s = self.period_ns * 1e-9
        self.stop_speed_m_s = stop_speed_m_s
        self.last_step_index = int(time_limit_s * 1e9) // self.period_ns
        self.delay_samples = scenario.brake.delay_samples(self.period_s)
        self.car = QuarterCar(self.params, substeps=substeps, brake_lag_s=scenario.brake.lag_s)
        self.sensor = WheelSensor(scenario.sensors, self.period_s)
        self.state = free_rolling_state(scenario.initial_speed_m_s, self.params,
                                        self.delay_samples)
        self.step_index = 0

    def sample(self) -> Sample:
        """Measure the current state (once per step) and say whether the run ends here."""
        state = self.state
        end_reason = None
        if state.vehicle_speed_m_s <= self.stop_speed_m_s:
            end_reason = "stopped"
        elif self.step_index >= self.last_step_index:
            end_reason = "time_limit"
        return Sample(
            step_index=self.step_index, time_ns=self.step_index * self.period_ns,
            measurement=self.sensor.measure(state.omega_rad_s, state.brake_pressure_bar,
                                            state.vehicle_speed_m_s),
            state=state,
            # The ground truth reports 0 at standstill (the controller's NaN is for its input).
            slip_ratio=slip_ratio(state.vehicle_speed_m_s, state.omega_rad_s,
                                  self.params.wheel_radius_m, standstill=0.0),
            theta=self.scenario.theta_at(state.distance_m),
            friction_coefficient=self.car.friction_coefficient(state), end_reason=end_reason)

    def advance(self, pressure_rate_bar_s: float) -> float:
        """Hold the command over [t_k, t_k + T_s) and integrate; returns the clipped command.

        Raises ValueError for a non-finite command (the caller decides what to apply instead).
        """
        command = clip_pressure_rate(pressure_rate_bar_s, self.params)
        self.state = self.car.step(self.state, command, self.scenario, self.period_s)
        self.step_index += 1
        return command


def build_plant_run(scenario: Scenario, values: dict) -> PlantRun:
    """The plant node's PlantRun from its parameter values (``period_s``, ``substeps``,
    ``stop_speed_m_s``, ``time_limit_s`` and any VehicleParameters.as_dict() names; the node and
    the one-process loop of the benchmarks both build it here).

    Raises:
        ValueError: ``period_s`` is not a whole number of nanoseconds (stamps are exact ns), or
            the scenario's brake delay is not a whole number of periods.
    """
    period_ns = round(values["period_s"] * 1e9)
    if abs(period_ns - values["period_s"] * 1e9) > 1e-3:
        raise ValueError(f"parameter 'period_s' must be a whole number of nanoseconds, got "
                         f"{values['period_s']!r}")
    return PlantRun(scenario, VehicleParameters().with_values_from(values), period_ns=period_ns,
                    substeps=values["substeps"], stop_speed_m_s=values["stop_speed_m_s"],
                    time_limit_s=values["time_limit_s"])


def simulate(scenario: Scenario, controller: Controller,
             params: VehicleParameters | None = None, period_s: float = DEFAULT_PERIOD_S,
             substeps: int = DEFAULT_SUBSTEPS, stop_speed_m_s: float = DEFAULT_STOP_SPEED_M_S,
             time_limit_s: float = DEFAULT_TIME_LIMIT_S) -> Trajectory:
    """Run ``controller`` against the plant on ``scenario`` until the stop or the time limit.

    The controller is not asked for the last sample (the run has ended there); its command
    column holds 0 for it.
    """
    run = PlantRun(scenario, params, period_ns=int(round(period_s * 1e9)), substeps=substeps,
                   stop_speed_m_s=stop_speed_m_s, time_limit_s=time_limit_s)
    rows: list[tuple] = []
    while True:
        sample = run.sample()
        state, measured = sample.state, sample.measurement
        command = 0.0
        if sample.end_reason is None:
            command = run.advance(float(controller(sample.time_ns * 1e-9, measured, state)))
        rows.append((sample.time_ns * 1e-9, state.vehicle_speed_m_s, state.omega_rad_s,
                     sample.slip_ratio, state.bristle_deflection_m, state.brake_pressure_bar,
                     sample.theta, sample.friction_coefficient, state.distance_m,
                     measured.omega_rad_s, measured.vehicle_speed_m_s,
                     measured.brake_pressure_bar, measured.longitudinal_acceleration_m_s2,
                     state.applied_pressure_rate_bar_s, command))
        if sample.end_reason is not None:
            break
    columns = [np.array(column) for column in zip(*rows)]
    return Trajectory(*columns, stop_reason=sample.end_reason)
