"""Measurement models of the plant's wheel_state and imu outputs.

Everything is off by default (ideal sensors, the speed sensor on, no accelerometer).  The noise
generators are seeded by the scenario, so a run with noise is as repeatable as one without.  The
omega and vehicle-speed noise share the scenario seed's generator (as before the pressure noise
and the accelerometer existed); the pressure noise and the accelerometer noise each draw from a
generator of their own (seeded with (seed, 1) and (seed, 2)), so adding either leaves the other
sequences as they were.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from abs_plant.road import SensorModel

#: REP 145: covariance[0] = -1 marks an estimate an Imu message does not carry.
UNKNOWN_COVARIANCE = (-1.0,) + (0.0,) * 8

#: Sub-seeds of the generators added after the first one (see the module docstring).
_PRESSURE_STREAM, _ACCELEROMETER_STREAM = 1, 2


@dataclass(frozen=True)
class WheelMeasurement:
    """What the plant publishes on wheel_state and imu.

    Attributes:
        omega_rad_s: measured wheel speed, rad/s.
        brake_pressure_bar: measured brake pressure, bar.
        vehicle_speed_m_s: measured (reference) vehicle speed, m/s; NaN without a speed sensor.
        longitudinal_acceleration_m_s2: accelerometer reading a_x, m/s^2 (negative while
            braking); NaN without an accelerometer.
        longitudinal_acceleration_variance_m2_s4: variance of a_x's white noise, m^2/s^4; NaN
            without an accelerometer.
    """

    omega_rad_s: float
    brake_pressure_bar: float
    vehicle_speed_m_s: float
    longitudinal_acceleration_m_s2: float = math.nan
    longitudinal_acceleration_variance_m2_s4: float = math.nan


def linear_acceleration_covariance(measurement: WheelMeasurement) -> tuple[float, ...]:
    """The Imu ``linear_acceleration_covariance`` (row-major 3x3, m^2/s^4) of a measurement:
    the noise variance on the diagonal (all zeros for a noise-free accelerometer: exact), or
    :data:`UNKNOWN_COVARIANCE` (no data) without an accelerometer.
    """
    variance = measurement.longitudinal_acceleration_variance_m2_s4
    if math.isnan(variance):
        return UNKNOWN_COVARIANCE
    return (variance, 0.0, 0.0, 0.0, variance, 0.0, 0.0, 0.0, variance)


class WheelSensor:
    """Turns the true state at each sample into a :class:`WheelMeasurement`.

    With ``encoder_teeth = N > 0`` omega comes from a toothed wheel: the wheel angle is integrated
    between samples, the time of each tooth edge is interpolated inside the period, and the
    measurement is (2*pi/N) / (time between the last two edges), held until the next edge.

    The accelerometer reads at sample k the mean acceleration over the period ending at t_k,
    (v_k - v_{k-1})/T_s (0 at k = 0, the car cruising), plus its bias and white noise.

    Args:
        model: the scenario's sensor model.
        period_s: sample period, s.
    """

    def __init__(self, model: SensorModel, period_s: float):
        self.model = model
        self.period_s = period_s
        self._rng = np.random.default_rng(model.seed)
        self._pressure_rng = np.random.default_rng((model.seed, _PRESSURE_STREAM))
        self._accelerometer_rng = np.random.default_rng((model.seed, _ACCELEROMETER_STREAM))
        self._previous_speed_m_s: float | None = None
        self._tooth_angle_rad = 2.0 * math.pi / model.encoder_teeth if model.encoder_teeth else 0.0
        self._angle_rad = 0.0
        self._time_s = 0.0
        self._last_edge_s: float | None = None
        self._held_omega_rad_s: float | None = None
        self._previous_omega_rad_s: float | None = None

    def measure(self, omega_rad_s: float, brake_pressure_bar: float,
                vehicle_speed_m_s: float) -> WheelMeasurement:
        """Measurement of the sample whose true values are given (call once per sample)."""
        omega = self._encoder(omega_rad_s) if self.model.encoder_teeth else omega_rad_s
        if self.model.omega_noise_std_rad_s > 0.0:
            omega = omega + self.model.omega_noise_std_rad_s * self._rng.standard_normal()
        speed = vehicle_speed_m_s
        if self.model.vehicle_speed_noise_std_m_s > 0.0:
            speed = speed + self.model.vehicle_speed_noise_std_m_s * self._rng.standard_normal()
        if not self.model.vehicle_speed:
            speed = math.nan
        pressure = brake_pressure_bar
        if self.model.pressure_noise_std_bar > 0.0:
            pressure = (pressure + self.model.pressure_noise_std_bar
                        * self._pressure_rng.standard_normal())
        acceleration = variance = math.nan
        accelerometer = self.model.accelerometer
        if accelerometer is not None:
            mean_acceleration = (0.0 if self._previous_speed_m_s is None else
                                 (vehicle_speed_m_s - self._previous_speed_m_s) / self.period_s)
            acceleration = mean_acceleration + accelerometer.bias_m_s2
            if accelerometer.noise_std_m_s2 > 0.0:
                acceleration += (accelerometer.noise_std_m_s2
                                 * self._accelerometer_rng.standard_normal())
            variance = accelerometer.noise_std_m_s2 ** 2
        self._previous_speed_m_s = vehicle_speed_m_s
        return WheelMeasurement(omega_rad_s=omega, brake_pressure_bar=pressure,
                                vehicle_speed_m_s=speed,
                                longitudinal_acceleration_m_s2=acceleration,
                                longitudinal_acceleration_variance_m2_s4=variance)

    def _encoder(self, omega_rad_s: float) -> float:
        if self._previous_omega_rad_s is None:
            # First sample: no edge seen yet; report the true speed (sensor initialised rolling).
            self._previous_omega_rad_s = omega_rad_s
            self._held_omega_rad_s = omega_rad_s
            return omega_rad_s
        start_angle = self._angle_rad
        mean_omega = 0.5 * (self._previous_omega_rad_s + omega_rad_s)
        end_angle = start_angle + mean_omega * self.period_s
        tooth = self._tooth_angle_rad
        first_edge = math.floor(start_angle / tooth) + 1
        last_edge = math.floor(end_angle / tooth)
        if last_edge >= first_edge and mean_omega > 0.0:
            for edge in (last_edge - 1, last_edge):
                if edge < first_edge:
                    continue
                edge_time = self._time_s + (edge * tooth - start_angle) / mean_omega
                if self._last_edge_s is not None and edge_time > self._last_edge_s:
                    self._held_omega_rad_s = tooth / (edge_time - self._last_edge_s)
                self._last_edge_s = edge_time
        self._angle_rad = end_angle
        self._time_s += self.period_s
        self._previous_omega_rad_s = omega_rad_s
        if self._last_edge_s is not None and self._time_s > self._last_edge_s:
            # No edge for a while: the wheel is at most as fast as one tooth in that time
            # (a stopping wheel reads as slowing down instead of holding a stale speed).
            bound = tooth / (self._time_s - self._last_edge_s)
            self._held_omega_rad_s = min(self._held_omega_rad_s, bound)
        return self._held_omega_rad_s
