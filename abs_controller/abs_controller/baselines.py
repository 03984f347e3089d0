"""Fixed-slip baseline laws for comparison with the DAFC, same protocol (:class:`SlipLaw`).

* :class:`BangBangSlipLaw`, in the style of the MathWorks ABS example (sldemo_absbrake): the brake
  pressure rises or falls at the full rate depending on the sign of the slip error,
  u = +U_max if e > h, -U_max if e < -h, the previous command in between (hysteresis h; h = 0
  is the plain sign law).  The example feeds sign(e) through a hydraulic lag into a pressure
  integrator; here the actuator is the rate command itself, so the lag is left to the plant.
* :class:`PidSlipLaw`: PID on the slip error whose output is a wanted slip acceleration,
  scheduled by the same 1/b(v) as the DAFC, u = (1/b(v))*(k_p*e + k_i*int(e) + k_d*de/dt), with
  a first-order filter on the derivative and conditional-integration anti-windup (the integral
  stops while the actuator is saturated in the direction the error pushes).  With the same
  k_p, k_d as the DAFC's K_c it differs from the DAFC only by the observer, the fuzzy
  interpolation and the adaptation, which is the point of the comparison.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from abs_controller.slip_control import ActuatorLimits, VehicleConstants, limit_pressure_rate

#: Default hysteresis of the bang-bang law, slip (see BangBangSlipLaw).
DEFAULT_HYSTERESIS_SLIP = 0.002


def checked_hysteresis(hysteresis_slip: float) -> float:
    """``hysteresis_slip`` if it is a valid half-width (finite, >= 0); ValueError otherwise."""
    if not (math.isfinite(hysteresis_slip) and hysteresis_slip >= 0.0):
        raise ValueError(f"hysteresis_slip must be finite and >= 0, got {hysteresis_slip}")
    return hysteresis_slip


class BangBangSlipLaw:
    """Bang-bang pressure-rate law with hysteresis.

    Args:
        limits: actuator limits (the command is +-U_max).
        hysteresis_slip: h, half-width of the band in which the previous command is kept
            (slip, >= 0).  The default 0.002 stops the sign from flipping every sample on the
            noise of a measured slip while costing little tracking.
    """

    def __init__(self, limits: ActuatorLimits | None = None,
                 hysteresis_slip: float = DEFAULT_HYSTERESIS_SLIP):
        self.limits = limits or ActuatorLimits()
        self.retune(hysteresis_slip)
        self.reset()

    def retune(self, hysteresis_slip: float) -> None:
        """A new hysteresis half-width while braking; the current direction is kept."""
        self.hysteresis_slip = checked_hysteresis(hysteresis_slip)

    def reset(self) -> None:
        self.restart()

    def restart(self) -> None:
        self._direction = 0.0
        self._saturated = False

    @property
    def saturated(self) -> bool:
        return self._saturated

    @property
    def adaptation_norm(self) -> float:
        return 0.0

    def update(self, slip_error: float, vehicle_speed_m_s: float, dt_s: float,
               brake_pressure_bar: float, slip_ratio: float = math.nan,
               measured_slip_ratio: float = math.nan) -> float:
        """+-U_max by the sign of e = lambda_d - lambda (bar/s), kept inside the band."""
        if slip_error > self.hysteresis_slip:
            self._direction = 1.0
        elif slip_error < -self.hysteresis_slip:
            self._direction = -1.0
        elif self._direction == 0.0:
            # First sample inside the band: no previous command to keep, go by the sign.
            self._direction = math.copysign(1.0, slip_error) if slip_error else 0.0
        wanted = self._direction * self.limits.pressure_rate_max_bar_s
        command, effective = limit_pressure_rate(wanted, self.limits, brake_pressure_bar)
        # Full rate is this law's normal operation, not saturation; only a pressure limit is.
        self._saturated = effective != command
        return command


@dataclass(frozen=True)
class PidGains:
    """Gains of :class:`PidSlipLaw`, in slip-acceleration units like the DAFC's.

    Attributes:
        proportional_per_s2: k_p (the DAFC's k2).
        integral_per_s3: k_i; 14400 puts the PI zero at k_i/k_p = 4 1/s, well below the
            60 rad/s of the PD part, so the integral trims the steady error without overshoot.
        derivative_per_s: k_d (the DAFC's k1).
        derivative_filter_s: time constant of the first-order filter on de/dt, s (2.5 ms: a
            400 rad/s corner, almost seven times the 60 rad/s loop, so it costs little phase there
            while it stops the raw difference quotient from passing sample noise at full gain).
    """

    proportional_per_s2: float = 3600.0
    integral_per_s3: float = 14400.0
    derivative_per_s: float = 120.0
    derivative_filter_s: float = 0.0025

    def __post_init__(self):
        for name in ("proportional_per_s2", "integral_per_s3", "derivative_per_s",
                     "derivative_filter_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")


class PidSlipLaw:
    """PID on the slip error with a filtered derivative and conditional-integration anti-windup.

    Args:
        vehicle: R, K_b, I (set 1/b(v)).
        limits: actuator limits.
        gains: PID gains.
    """

    def __init__(self, vehicle: VehicleConstants | None = None,
                 limits: ActuatorLimits | None = None, gains: PidGains | None = None):
        self.vehicle = vehicle or VehicleConstants()
        self.limits = limits or ActuatorLimits()
        self.gains = gains or PidGains()
        self.reset()

    def retune(self, gains: PidGains) -> None:
        """New gains while braking; the integral and the filtered derivative carry over."""
        self.gains = gains

    def reset(self) -> None:
        self.restart()

    def restart(self) -> None:
        #: integral of the slip error, s.
        self.error_integral_s = 0.0
        #: filtered de/dt, 1/s.
        self.error_rate_per_s = 0.0
        self._last_error: float | None = None
        self._last_direction = 0.0
        self._saturated = False

    @property
    def saturated(self) -> bool:
        return self._saturated

    @property
    def adaptation_norm(self) -> float:
        return 0.0

    def update(self, slip_error: float, vehicle_speed_m_s: float, dt_s: float,
               brake_pressure_bar: float, slip_ratio: float = math.nan,
               measured_slip_ratio: float = math.nan) -> float:
        """Pressure-rate command (bar/s) for e = slip_error after dt_s (s)."""
        g = self.gains
        if self._last_error is not None and dt_s > 0.0:
            raw_rate = (slip_error - self._last_error) / dt_s
            # Exact discretisation of the first-order filter for any dt.
            blend = 1.0 - math.exp(-dt_s / g.derivative_filter_s) if g.derivative_filter_s > 0 \
                else 1.0
            self.error_rate_per_s += blend * (raw_rate - self.error_rate_per_s)
            # Conditional integration: not while saturated in the direction e pushes.
            if not (self._saturated and slip_error * self._last_direction > 0.0):
                self.error_integral_s += slip_error * dt_s
        self._last_error = slip_error
        slip_acceleration = (g.proportional_per_s2 * slip_error
                             + g.integral_per_s3 * self.error_integral_s
                             + g.derivative_per_s * self.error_rate_per_s)
        wanted = slip_acceleration * self.vehicle.pressure_rate_per_slip_acceleration(
            vehicle_speed_m_s)
        command, effective = limit_pressure_rate(wanted, self.limits, brake_pressure_bar)
        self._saturated = effective != wanted
        self._last_direction = math.copysign(1.0, wanted)
        return command
