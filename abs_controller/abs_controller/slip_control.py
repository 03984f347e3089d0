"""What every slip controller of this package shares: vehicle constants, actuator limits, the
law protocol, and the guard that turns raw samples into safe commands.

No ROS import and no import of the plant: a stack that publishes the wheel speed, the vehicle
speed and a slip reference can use these objects unchanged.

Units: slip ratio lambda is dimensionless, speeds m/s, times s, pressure bar, the command
u = dP/dt in bar/s.  The slip dynamics the laws are written for (docs/design.md §5) are

    lambda_ddot = f + b(v)*u + d,        b(v) = R*K_b/(I*v) > 0   (1/(bar*s)),

so a law expressed as a wanted slip acceleration a (1/s^2) commands u = a / b(v).  This is the
only place the vehicle enters a law, which is why the default gains carry over to another vehicle
once R, K_b and I are set.

Layers:

* a :class:`SlipLaw` (the DAFC of :mod:`abs_controller.dafc`, the baselines of
  :mod:`abs_controller.baselines`) maps a clean sample -- a finite slip error, a speed above the
  control threshold and a positive time step -- to a pressure rate; it applies the actuator
  limits itself through :func:`limit_pressure_rate` because it must know when it is saturated
  (adaptation freeze, anti-windup);
* the :class:`SlipController` guard validates each sample, picks the reference (or the fallback
  slip), handles the time step, hands the brake back to full pressure at low speed, counts every
  anomaly, and never returns anything but a finite command inside the limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

#: Pinned vehicle of docs/design.md §2 (the defaults of every node parameter below).
DEFAULT_WHEEL_RADIUS_M = 0.25
DEFAULT_BRAKE_GAIN_NM_PER_BAR = 25.0
DEFAULT_WHEEL_INERTIA_KG_M2 = 12.891
DEFAULT_PRESSURE_RATE_MAX_BAR_S = 2000.0
DEFAULT_PRESSURE_MAX_BAR = 200.0


@dataclass(frozen=True)
class VehicleConstants:
    """The three vehicle numbers a slip law needs: they set the input gain b(v).

    Attributes:
        wheel_radius_m: rolling radius R, m (> 0).
        brake_gain_nm_per_bar: brake torque per brake pressure K_b, N*m/bar (> 0).
        wheel_inertia_kg_m2: wheel moment of inertia I, kg*m^2 (> 0).
    """

    wheel_radius_m: float = DEFAULT_WHEEL_RADIUS_M
    brake_gain_nm_per_bar: float = DEFAULT_BRAKE_GAIN_NM_PER_BAR
    wheel_inertia_kg_m2: float = DEFAULT_WHEEL_INERTIA_KG_M2

    def __post_init__(self):
        for name in ("wheel_radius_m", "brake_gain_nm_per_bar", "wheel_inertia_kg_m2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")

    def pressure_rate_per_slip_acceleration(self, vehicle_speed_m_s: float) -> float:
        """1/b(v) = I*v/(R*K_b), bar/s per 1/s^2 of slip acceleration (v > 0, m/s)."""
        return (self.wheel_inertia_kg_m2 * vehicle_speed_m_s
                / (self.wheel_radius_m * self.brake_gain_nm_per_bar))


@dataclass(frozen=True)
class ActuatorLimits:
    """Limits of the brake actuator.

    Attributes:
        pressure_rate_max_bar_s: U_max, the command is clipped to [-U_max, U_max], bar/s.
        pressure_max_bar: P_max, bar; with a measured pressure at P_max a positive command has
            no effect (and at 0 bar a negative one), which counts as saturation.
    """

    pressure_rate_max_bar_s: float = DEFAULT_PRESSURE_RATE_MAX_BAR_S
    pressure_max_bar: float = DEFAULT_PRESSURE_MAX_BAR

    def __post_init__(self):
        for name in ("pressure_rate_max_bar_s", "pressure_max_bar"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")


def limit_pressure_rate(pressure_rate_bar_s: float, limits: ActuatorLimits,
                        brake_pressure_bar: float = math.nan) -> tuple[float, float]:
    """Apply the actuator limits to a wanted pressure rate.

    Args:
        pressure_rate_bar_s: the law's wanted u, bar/s (finite).
        limits: actuator limits.
        brake_pressure_bar: measured brake pressure, bar; NaN when unknown (then only the rate
            limit is known).

    Returns:
        (command, effective): the command to send, clipped to [-U_max, U_max], bar/s; and the
        rate that actually reaches the brake -- 0 when the pressure sits at a limit the command
        pushes against.  A law is saturated exactly when effective != wanted.
    """
    limit = limits.pressure_rate_max_bar_s
    command = min(max(pressure_rate_bar_s, -limit), limit)
    effective = command
    if math.isfinite(brake_pressure_bar):
        if (brake_pressure_bar >= limits.pressure_max_bar and command > 0.0) \
                or (brake_pressure_bar <= 0.0 and command < 0.0):
            effective = 0.0
    return command, effective


class SlipLaw(Protocol):
    """A slip-tracking law: what :class:`SlipController` needs from the DAFC and the baselines.

    ``update`` is only called with clean inputs: a finite slip error, a finite slip reference, a
    vehicle speed above the guard's control threshold, and 0 < dt_s <= the guard's maximum step
    (dt_s is the actual time since the previous update; the first update after construction,
    ``reset`` or ``restart`` gets dt_s = 0 and must not integrate).
    """

    #: The actuator limits the law clips to; the guard's low-speed full brake is +U_max of them.
    limits: ActuatorLimits

    def update(self, slip_error: float, vehicle_speed_m_s: float, dt_s: float,
               brake_pressure_bar: float, slip_ratio: float = math.nan,
               measured_slip_ratio: float = math.nan) -> float:
        """Pressure-rate command (bar/s, within the limits) for the error e = lambda_d - lambda;
        ``slip_ratio`` is that lambda itself, ``measured_slip_ratio`` the slip of the wheel
        speed as sensed, before the command stage's held-speed extrapolation (a self-tuning law
        identifies the vehicle from it, the speed and the pressure: the extrapolation is a
        guess of the control side, not data; NaN: not given, slip_ratio is the data).
        """

    def reset(self) -> None:
        """Back to the state after construction (adaptation included)."""

    def restart(self) -> None:
        """Forget the error history (observer, integrators, filters) but keep what was learned;
        used after a gap in time or a low-speed phase.
        """

    def retune(self, gains) -> None:
        """Take new gains (the law's own kind, abs_controller.laws.law_gains) between two
        updates, keeping the state that still means something under them.
        """

    @property
    def saturated(self) -> bool:
        """Whether the last update hit an actuator limit."""

    @property
    def adaptation_norm(self) -> float:
        """Norm of the adapted parameters (||theta_c|| for the DAFC, 0 for fixed laws)."""


@dataclass(frozen=True)
class GuardSettings:
    """Settings of :class:`SlipController` (the defaults are the node's parameter defaults).

    Attributes:
        fallback_slip_ratio: slip tracked when no usable reference is given (missing, stale,
            non-finite or outside [0, 1]).  0.08 is at or just below the peak-friction slip of the
            pinned roads at speed (ice 0.07 at 33 m/s, higher everywhere else) and in the usual
            ABS band; a low slip keeps the wheel far from lock and keeps lateral grip.
        min_control_speed_m_s: below this vehicle speed the slip ratio is ill-conditioned
            (lambda = (v - R*omega)/v divides by v): the law is paused and the brake pressure
            rises at the full rate (+U_max) to P_max -- slip control ends, the car must stop --
            m/s.
        max_step_s: a time step longer than this (a gap in the samples) is not integrated: the
            law restarts its error state from the new sample, s.
        max_vehicle_speed_m_s: a vehicle speed above this is a sensor fault (no road vehicle is
            that fast) and the sample is rejected, m/s.
    """

    fallback_slip_ratio: float = 0.08
    min_control_speed_m_s: float = 1.0
    max_step_s: float = 0.05
    max_vehicle_speed_m_s: float = 150.0

    def __post_init__(self):
        if not 0.0 <= self.fallback_slip_ratio <= 1.0:
            raise ValueError("fallback_slip_ratio must be in [0, 1], got "
                             f"{self.fallback_slip_ratio}")
        if not (math.isfinite(self.min_control_speed_m_s) and self.min_control_speed_m_s > 0.0):
            raise ValueError(f"min_control_speed_m_s must be > 0, got {self.min_control_speed_m_s}")
        if not (math.isfinite(self.max_step_s) and self.max_step_s > 0.0):
            raise ValueError(f"max_step_s must be > 0, got {self.max_step_s}")
        if not (math.isfinite(self.max_vehicle_speed_m_s)
                and self.max_vehicle_speed_m_s > self.min_control_speed_m_s):
            raise ValueError("max_vehicle_speed_m_s must be finite and above "
                             f"min_control_speed_m_s, got {self.max_vehicle_speed_m_s}")


#: What the last sample was, for diagnostics (``ControllerDiagnostics.last_status``).
STATUS_OK = "ok"
STATUS_REJECTED = "rejected_sample"
STATUS_LOW_SPEED = "low_speed_full_brake"
STATUS_STANDSTILL = "standstill_hold"


@dataclass
class ControllerDiagnostics:
    """Counters and the latest state of a :class:`SlipController` (all counts since reset).

    Attributes:
        samples: samples stepped.
        rejected_samples: samples with a vehicle speed that is not finite, negative or above
            ``max_vehicle_speed_m_s``, or a non-finite or impossible slip ratio (outside
            [-1, 1]); answered with a held command.
        low_speed_samples: samples below the control speed (full brake, or at standstill the
            pressure held).
        reference_fallbacks: samples that used the fallback slip (reference missing, stale,
            non-finite or outside [0, 1]).
        invalid_references: of those, the samples whose reference was given but non-finite or
            outside [0, 1].
        time_resets: samples whose time step was <= 0 or not finite (time went backwards): the
            law was reset.
        time_gaps: samples after a gap longer than ``max_step_s``: the law was restarted.
        saturated_samples: samples on which the law hit an actuator limit.
        saturated: whether the last sample did.
        adaptation_norm: the law's adaptation norm after the last sample.
        last_status: one of STATUS_OK, STATUS_REJECTED, STATUS_LOW_SPEED, STATUS_STANDSTILL.
        last_command_bar_s: the last command returned, bar/s.
    """

    samples: int = 0
    rejected_samples: int = 0
    low_speed_samples: int = 0
    reference_fallbacks: int = 0
    invalid_references: int = 0
    time_resets: int = 0
    time_gaps: int = 0
    saturated_samples: int = 0
    saturated: bool = False
    adaptation_norm: float = 0.0
    last_status: str = STATUS_OK
    last_command_bar_s: float = 0.0


@dataclass
class SlipController:
    """Guarded slip controller: any :class:`SlipLaw` behind input checks and fallbacks.

    Call :meth:`step` once per sample, in stamp order, with the time since the previous sample.

    What it does with each kind of sample (each is counted in :attr:`diagnostics`):

    * vehicle speed or slip not finite, speed < 0 or above max_vehicle_speed_m_s, slip outside
      [-1, 1] (a wheel turning backwards or twice as fast as the car is a sensor fault): the
      last command is held, except that a pressure increase becomes 0 -- raising the brake
      pressure blind is the one way a bad sample could lock the wheel;
    * 0 < speed < min_control_speed_m_s with a plausible slip: command +U_max, the pressure rises
      to P_max (slip control has ended, what is left is to stop: holding the pressure would let
      a car whose brake had just been released for a mu drop roll on); the law pauses and
      restarts from the next sample above the threshold;
    * speed 0 (standstill; the slip is undefined, so the wheel cannot be checked against it):
      command 0, the pressure is held;
    * slip reference None, non-finite or outside [0, 1]: the fallback slip is tracked;
    * dt_s <= 0 or non-finite (a looped replay, a clock reset): the law is reset and the sample is
      answered without integration; dt_s > max_step_s: the law restarts (keeps what it learned).

    Args:
        law: the slip law.
        settings: guard settings.
    """

    law: SlipLaw
    settings: GuardSettings = field(default_factory=GuardSettings)
    diagnostics: ControllerDiagnostics = field(default_factory=ControllerDiagnostics)
    _resume: bool = field(default=True, init=False, repr=False)

    def reset(self) -> None:
        """Reset the law and the counters (a new run)."""
        self.law.reset()
        self.diagnostics = ControllerDiagnostics()
        self._resume = True

    def step(self, slip_ratio: float, slip_reference: float | None, vehicle_speed_m_s: float,
             dt_s: float, brake_pressure_bar: float = math.nan,
             measured_slip_ratio: float = math.nan) -> float:
        """Pressure-rate command for one sample, bar/s (always finite and within the limits).

        Args:
            slip_ratio: measured slip lambda (dimensionless), the one the error is of.
            slip_reference: wanted slip lambda_d, or None when there is none.
            vehicle_speed_m_s: vehicle speed v, m/s.
            dt_s: time since the previous sample, s (any value for the first sample).
            brake_pressure_bar: measured brake pressure, bar, or NaN if not measured.
            measured_slip_ratio: the slip of the wheel speed as sensed, where slip_ratio is of
                an extrapolated one (passed to the law's identification; NaN: the same).
        """
        diag = self.diagnostics
        diag.samples += 1
        first = diag.samples == 1
        if not first and not (math.isfinite(dt_s) and dt_s > 0.0):
            diag.time_resets += 1
            self.law.reset()
            self._resume = True
        elif not first and dt_s > self.settings.max_step_s:
            diag.time_gaps += 1
            self._resume = True

        if not 0.0 <= vehicle_speed_m_s <= self.settings.max_vehicle_speed_m_s:
            return self._hold_rejected()  # NaN fails the comparison too
        if vehicle_speed_m_s == 0.0:
            return self._below_control_speed(0.0, STATUS_STANDSTILL)
        # Checked before the low-speed branch: a wheel far faster than a slow car is a glitch
        # of the speed signal, and full brake on it would lock a wheel at speed.
        if not math.isfinite(slip_ratio) or not -1.0 <= slip_ratio <= 1.0:
            return self._hold_rejected()
        if vehicle_speed_m_s < self.settings.min_control_speed_m_s:
            return self._below_control_speed(self.law.limits.pressure_rate_max_bar_s,
                                             STATUS_LOW_SPEED)

        reference = slip_reference
        if reference is None or not 0.0 <= reference <= 1.0:  # NaN fails the comparison too
            diag.reference_fallbacks += 1
            diag.invalid_references += int(reference is not None)
            reference = self.settings.fallback_slip_ratio
        if not math.isfinite(brake_pressure_bar):
            brake_pressure_bar = math.nan

        if self._resume:
            self.law.restart()
            self._resume = False
            dt_s = 0.0
        command = self.law.update(reference - slip_ratio, vehicle_speed_m_s, dt_s,
                                  brake_pressure_bar, slip_ratio, measured_slip_ratio)
        return self._finish(command, STATUS_OK, saturated=self.law.saturated)

    def _below_control_speed(self, command: float, status: str) -> float:
        """The law pauses (and restarts from the next sample above the threshold)."""
        self.diagnostics.low_speed_samples += 1
        self._resume = True
        return self._finish(command, status, saturated=False)

    def _hold_rejected(self) -> float:
        self.diagnostics.rejected_samples += 1
        return self._finish(min(self.diagnostics.last_command_bar_s, 0.0), STATUS_REJECTED,
                            saturated=False)

    def _finish(self, command: float, status: str, saturated: bool) -> float:
        diag = self.diagnostics
        diag.saturated = saturated
        diag.saturated_samples += int(saturated)
        diag.adaptation_norm = self.law.adaptation_norm
        diag.last_status = status
        diag.last_command_bar_s = command
        return command
