"""Online identification of what the slip law needs about an unknown vehicle (issue 17).

Told the wheel radius R exactly (slip needs it anyway) and only bounds on the rest, the law
identifies, from the signals it already gets (slip ratio lambda, vehicle speed v, measured brake
pressure P, its own commands u):

* the input gain constant g = R*K_b/I (m/(bar*s^2)), so b(v) = g/v, from the wheel's balance
  (docs/design.md §2: m*v_dot = F, I*omega_dot = -R*F - K_b*P, hence
  -delta_omega = (R*m/I)*delta_v + (K_b/I)*integral(P dt) over any window, whatever the tyre):
  :class:`WheelBalanceFit`, linear least squares without forgetting on sliding windows of
  ``balance_window_s`` (differences over a window, not 1 ms derivatives: what noise does to a
  1 ms difference is what made a prototype's estimate fall to 0.38 x the truth);
* the wheel/tyre pole p = (R^2*m/I + 1 - lambda)*|d(v_dot)/d(lambda)|/v (1/s), from a
  forgetting fit of the windowed deceleration against the slip (:class:`TyreSlopeFit`);
* the brake's first-order lag tau and transport delay d, by output error: a grid of
  candidate actuators is driven with the commands and compared with the measured pressure
  (:class:`BrakeModelFit`).  Output error is unbiased under white pressure noise, unlike an
  equation-error fit on pressure differences.

Every fit has an excitation monitor that freezes it (no pressure change over the window: no
update, so a long stop at steady pressure cannot move it), bounds, and a trust flag; the
:class:`VehicleIdentifier` combines them into a :class:`Schedule` and falls back to the safe
schedule when identification fails (no trusted gain ``trust_deadline_s`` into the braking, a
gain stuck at a bound, or no pressure measurement at all): the largest gain the data allow
(the upper bound without data) and the worst-case brake.  A gain trusted after the deadline
ends the fallback; one that left its bounds does not.

Units: rad/s, m/s, bar, bar/s, s.  No ROS import.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

#: How the schedule was chosen (Schedule.source).
SCHEDULE_IDENTIFIED = "identified"
SCHEDULE_STARTING_POINT = "starting_point"
SCHEDULE_SAFE = "safe_fallback"

#: Smallest residual standard deviation of the wheel-balance fit assumed, rad/s.
RESIDUAL_FLOOR_RAD_S = 2e-3


@dataclass(frozen=True)
class VehicleBounds:
    """What the law is told beside R: bounds on the rest (defaults wide, node parameters).

    Attributes:
        wheel_inertia_min_kg_m2, wheel_inertia_max_kg_m2: bounds on I, kg*m^2.
        brake_gain_min_nm_per_bar, brake_gain_max_nm_per_bar: bounds on K_b, N*m/bar.
        brake_lag_max_s: the largest first-order lag of the brake considered, s.
        brake_delay_max_s: the largest transport delay considered, s.
    """

    wheel_inertia_min_kg_m2: float = 0.3
    wheel_inertia_max_kg_m2: float = 50.0
    brake_gain_min_nm_per_bar: float = 5.0
    brake_gain_max_nm_per_bar: float = 80.0
    brake_lag_max_s: float = 0.04
    brake_delay_max_s: float = 0.008

    def __post_init__(self):
        for name in ("wheel_inertia_min_kg_m2", "wheel_inertia_max_kg_m2",
                     "brake_gain_min_nm_per_bar", "brake_gain_max_nm_per_bar"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        for low, high in (("wheel_inertia_min_kg_m2", "wheel_inertia_max_kg_m2"),
                          ("brake_gain_min_nm_per_bar", "brake_gain_max_nm_per_bar")):
            if not getattr(self, low) < getattr(self, high):
                raise ValueError(f"{low} must be below {high}, got {getattr(self, low)} >= "
                                 f"{getattr(self, high)}")
        for name in ("brake_lag_max_s", "brake_delay_max_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")

    def gain_constant_range(self, wheel_radius_m: float) -> tuple[float, float]:
        """(lowest, highest) R*K_b/I the bounds allow, m/(bar*s^2)."""
        return (wheel_radius_m * self.brake_gain_min_nm_per_bar / self.wheel_inertia_max_kg_m2,
                wheel_radius_m * self.brake_gain_max_nm_per_bar / self.wheel_inertia_min_kg_m2)


@dataclass(frozen=True)
class IdentificationSettings:
    """Constants of the identification (package defaults; not vehicle knowledge).

    Attributes:
        balance_window_s: window of the wheel-balance differences, s.
        excitation_pressure_bar: a window enters the balance fit only if P changed by at least
            this over it (the excitation monitor), bar.
        gain_trust_relative_std: the gain is trusted once its relative standard error is below
            this.
        trust_deadline_s: braking time (law samples) within which the gain must be trusted, else
            the safe schedule takes over, s.
        slope_memory_s: memory of the tyre-slope fit, s.
        slope_excitation_slip: a window enters the slope fit only if lambda changed by at least
            this over it, and the slope is re-estimated only while the remembered slips spread
            (standard deviation) by at least this.
        pole_max_per_s: upper bound of the pole estimate, 1/s.
        safe_gain_sigmas: the safe schedule's gain constant is the estimate plus this many
            standard errors (at most the upper bound).
        brake_anchor_s: time constant with which every candidate actuator's pressure is pulled
            to the measurement (so a pressure offset or a leak does not accumulate), s.
        brake_trust_ratio: the brake model is trusted once the best candidate's error energy is
            below this fraction of the worst's (the grid discriminates).
        brake_trust_excitation_bar: ... and the commands have moved the pressure by at least
            this in total, bar.
    """

    balance_window_s: float = 0.005
    excitation_pressure_bar: float = 0.2
    gain_trust_relative_std: float = 0.02
    trust_deadline_s: float = 0.3
    slope_memory_s: float = 0.1
    slope_excitation_slip: float = 0.002
    pole_max_per_s: float = 400.0
    safe_gain_sigmas: float = 3.0
    brake_anchor_s: float = 0.05
    brake_trust_ratio: float = 0.25
    brake_trust_excitation_bar: float = 20.0


class WheelBalanceFit:
    """Least squares of -delta_omega = a1*delta_v + a2*integral(P dt) over sliding windows.

    a1 = R*m/I (1/m), a2 = K_b/I (1/(bar*s^2)); the gain constant is R*a2.  No forgetting: the
    vehicle does not change within a stop, and without forgetting nothing drifts when the data
    stop informing.  A weak prior at the starting point (``prior_a``) makes the estimate defined
    from the first sample; its weight is that of a few ms of onset data.  The normal equations
    are 2 x 2: they are kept as plain floats and solved in closed form (a law update asks for the
    coefficients several times; numpy's per-call cost on a 2 x 2 system was most of the loop's).
    """

    def __init__(self, prior_a: tuple[float, float], prior_weight: tuple[float, float]):
        self._prior_info = (float(prior_weight[0]), float(prior_weight[1]))
        self._prior_vector = (self._prior_info[0] * prior_a[0],
                              self._prior_info[1] * prior_a[1])
        self.reset()

    def reset(self) -> None:
        #: the normal equations: information [[i11, i12], [i12, i22]], vector [v1, v2].
        self._i11, self._i22 = self._prior_info
        self._i12 = 0.0
        self._v1, self._v2 = self._prior_vector
        self._solve()
        self.residual_energy = 0.0
        self.samples = 0
        self.frozen_samples = 0

    def _solve(self) -> None:
        determinant = self._i11 * self._i22 - self._i12 * self._i12
        self._determinant = determinant
        self.coefficients = ((self._i22 * self._v1 - self._i12 * self._v2) / determinant,
                             (self._i11 * self._v2 - self._i12 * self._v1) / determinant)

    def add(self, speed_change_m_s: float, pressure_integral_bar_s: float,
            target_rad_s: float) -> None:
        """One window: regressor [delta_v m/s, integral(P dt) bar*s], target -delta_omega rad/s."""
        a1, a2 = self.coefficients
        prediction = speed_change_m_s * a1 + pressure_integral_bar_s * a2
        self.residual_energy += (target_rad_s - prediction) ** 2
        self._i11 += speed_change_m_s * speed_change_m_s
        self._i12 += speed_change_m_s * pressure_integral_bar_s
        self._i22 += pressure_integral_bar_s * pressure_integral_bar_s
        self._v1 += speed_change_m_s * target_rad_s
        self._v2 += pressure_integral_bar_s * target_rad_s
        self.samples += 1
        self._solve()

    def relative_std_of_a2(self) -> float:
        """Standard error of a2 over |a2| from the residuals (inf before three samples)."""
        if self.samples < 3:
            return math.inf
        a2 = self.coefficients[1]
        # The balance is exact only to the integration error of the samples: a floor of
        # (2 mrad/s)^2 keeps nearly collinear early windows from looking certain.
        variance = max(self.residual_energy / (self.samples - 2), RESIDUAL_FLOOR_RAD_S ** 2)
        # [1, 1] of the inverse information, times the residual variance.
        covariance_22 = self._i11 / self._determinant * variance
        return math.sqrt(max(covariance_22, 0.0)) / max(abs(a2), 1e-300)


class TyreSlopeFit:
    """Exponentially forgetting fit of v_dot = c0 + s*lambda (s = d(v_dot)/d(lambda), m/s^2).

    The memory decays every sample; a sample enters only when the slip moved (``excited``),
    and the slope is re-estimated only while the remembered slips spread by at least
    ``min_spread`` (standard deviation): otherwise the last estimate is held.
    """

    def __init__(self, min_spread: float):
        self.min_spread = min_spread
        self.reset()

    def reset(self) -> None:
        # sum w, sum w*x, sum w*x^2, sum w*y, sum w*x*y (x = lambda, y = v_dot)
        self._moments = (0.0, 0.0, 0.0, 0.0, 0.0)
        self.slope_m_s2: float | None = None

    def add(self, slip: float, deceleration_m_s2: float, forget: float, excited: bool) -> None:
        w, sx, sxx, sy, sxy = (moment * forget for moment in self._moments)
        if excited:
            w, sx, sxx, sy, sxy = (w + 1.0, sx + slip, sxx + slip * slip,
                                   sy + deceleration_m_s2, sxy + slip * deceleration_m_s2)
            spread = w * sxx - sx * sx
            if spread >= (self.min_spread * w) ** 2:
                self.slope_m_s2 = (w * sxy - sx * sy) / spread
        self._moments = (w, sx, sxx, sy, sxy)


@njit(cache=True)
def _advance_candidates(pressure_bar, applied_rate_bar_s, score, history, whole, fraction,
                        decay, lag_gain, measured_pressure_bar, command_bar_s, dt_s,
                        pressure_max_bar, anchor_s):
    """One sample of every candidate actuator of :class:`BrakeModelFit`, in place (compiled:
    a loop over a few hundred candidates, where numpy's per-call cost made the fit the
    slowest part of the controller).

    ``history`` holds the commands, newest first; ``command_bar_s`` enters it.  Returns
    (|median predicted - median previous| pressure bar, index of the least score (the first
    one), least score, largest score).
    """
    for i in range(history.size - 1, 0, -1):
        history[i] = history[i - 1]
    history[0] = command_bar_s
    predicted = np.empty(pressure_bar.size)
    for k in range(pressure_bar.size):
        delayed = ((1.0 - fraction[k]) * history[whole[k]]
                   + fraction[k] * history[whole[k] + 1])
        value = (pressure_bar[k] + delayed * dt_s
                 + (applied_rate_bar_s[k] - delayed) * lag_gain[k])
        predicted[k] = min(max(value, 0.0), pressure_max_bar)
        applied_rate_bar_s[k] = delayed + (applied_rate_bar_s[k] - delayed) * decay[k]
    excitation = abs(np.median(predicted) - np.median(pressure_bar))
    best, least, largest = 0, math.inf, -math.inf
    for k in range(pressure_bar.size):
        error = measured_pressure_bar - predicted[k]
        score[k] += error * error
        pressure_bar[k] = predicted[k] + (dt_s / anchor_s) * error
        if score[k] < least:
            best, least = k, score[k]
        largest = max(largest, score[k])
    return excitation, best, least, largest


class BrakeModelFit:
    """Output-error choice among candidate actuators (tau, delay) driven with the commands.

    Each candidate is the plant's actuator: the command delayed by d (in half samples: a
    fractional delay mixes two held commands), through tau*u_a_dot = u_d - u_a, integrated
    exactly over the period into P (clipped to [0, P_max]), and pulled towards the measured P
    with the time constant ``anchor_s``.  The score of each is the energy of its prediction
    error (measurement at t_k against the candidate propagated from t_{k-1}).  Candidates are
    ordered lag-major: index = lag index * number of delays + delay index.
    """

    LAGS_S = np.array([0.0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 12, 14, 16, 18, 20, 23, 26, 30, 35,
                       40]) * 1e-3
    #: At most this many delay candidates beyond 0, in half samples (8 ms at 1 ms; a shorter
    #: period covers a shorter delay range, and a degenerate one cannot size the grid).
    DELAY_STEPS_MAX = 16

    def __init__(self, lag_max_s: float, delay_max_s: float, pressure_max_bar: float,
                 anchor_s: float):
        self.lags_s = self.LAGS_S[self.LAGS_S <= lag_max_s + 1e-12]
        self.delay_max_s = delay_max_s
        self.pressure_max_bar = pressure_max_bar
        self.anchor_s = anchor_s
        self._period_s: float | None = None
        self.reset()

    def _build(self, period_s: float) -> None:
        half_samples = min(int(math.floor(min(2.0 * self.delay_max_s / period_s, 1e9) + 1e-9)),
                           self.DELAY_STEPS_MAX)
        self._delays_samples = np.arange(half_samples + 1) * 0.5
        lag, delay = np.meshgrid(self.lags_s, self._delays_samples, indexing="ij")
        self.lag_s, self.delay_samples = lag.ravel(), delay.ravel()
        self._whole = np.floor(self.delay_samples).astype(np.int64)
        self._fraction = self.delay_samples - self._whole
        with np.errstate(divide="ignore"):
            self._decay = np.where(self.lag_s > 0.0, np.exp(-period_s / np.maximum(
                self.lag_s, 1e-300)), 0.0)
        self._lag_gain = self.lag_s * (1.0 - self._decay)
        self._period_s = period_s
        self._history = np.zeros(int(self._whole.max()) + 2)

    def reset(self) -> None:
        self._period_s = None
        self.score = None
        self.pressure_bar = None
        self.applied_rate_bar_s = None
        self.excitation_bar = 0.0
        self.samples = 0
        self._synced = False
        #: index of the least score, and the least and the largest score.
        self.best: int | None = None
        self._least_score = self._largest_score = 0.0

    def resync(self) -> None:
        """The commands stopped reaching the brake through this law (a pause, a gap): the
        candidates start again from the next measurement; their scores stay.
        """
        self._synced = False

    def add(self, measured_pressure_bar: float, last_command_bar_s: float, dt_s: float) -> None:
        """The pressure measured now, after ``last_command_bar_s`` was sent dt_s ago."""
        if self._period_s is None or abs(dt_s - self._period_s) > 1e-9 * self._period_s:
            if self._period_s is not None:
                self.reset()   # another period: the grid in samples no longer holds
            self._build(dt_s)
            self.score = np.zeros(self.lag_s.shape)
            self.best = 0
        if not self._synced:
            # The brake's state is not known here: at rest, the measured pressure.
            self.pressure_bar = np.full(self.lag_s.shape, measured_pressure_bar)
            self.applied_rate_bar_s = np.zeros(self.lag_s.shape)
            self._history[:] = 0.0
            self._synced = True
            return
        excitation, self.best, self._least_score, self._largest_score = _advance_candidates(
            self.pressure_bar, self.applied_rate_bar_s, self.score, self._history, self._whole,
            self._fraction, self._decay, self._lag_gain, measured_pressure_bar,
            last_command_bar_s, dt_s, self.pressure_max_bar, self.anchor_s)
        self.excitation_bar += excitation
        self.samples += 1

    def discriminates(self, ratio: float) -> bool:
        if self.score is None or self.samples < 5:
            return False
        return self._largest_score > 0.0 and self._least_score <= ratio * self._largest_score

    def lag_and_delay(self) -> tuple[float, float]:
        """(tau s, delay s) of the best candidate; tau refined by a parabola over the lags at
        the best delay.
        """
        delays = self._delays_samples.size
        delay_index = self.best % delays
        row = self.score[delay_index::delays]   # every lag at the best delay
        i = self.best // delays
        lag = float(self.lags_s[i])
        if 0 < i < row.size - 1:
            x0, x1, x2 = (float(x) for x in self.lags_s[i - 1:i + 2])
            y0, y1, y2 = (float(y) for y in row[i - 1:i + 2])
            denominator = (x0 - x1) * (x0 - x2) * (x1 - x2)
            a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / denominator
            b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / denominator
            if a > 0.0:
                lag = float(min(max(-b / (2.0 * a), x0), x2))
        return lag, float(self._delays_samples[delay_index]) * self._period_s

    def applied_rate(self) -> float:
        """The best candidate's applied pressure rate u_a now, bar/s."""
        return float(self.applied_rate_bar_s[self.best])


class Schedule(NamedTuple):
    """What the law uses this sample.

    Attributes:
        gain_constant: R*K_b/I, m/(bar*s^2) (b(v) = gain_constant/v).
        pole_per_s: the wheel/tyre pole p, 1/s (0: no compensation).
        lag_s: the brake lag tau the law inverts (0: none), s.
        delay_s: the transport delay, s.
        invert_lag: whether the lag is inverted (a trusted brake model).
        source: SCHEDULE_IDENTIFIED, SCHEDULE_STARTING_POINT or SCHEDULE_SAFE.
    """

    gain_constant: float
    pole_per_s: float
    lag_s: float
    delay_s: float
    invert_lag: bool
    source: str


class VehicleIdentifier:
    """The three fits and the decision what to trust (see the module docstring).

    Args:
        wheel_radius_m: R, m (known exactly).
        wheel_inertia_kg_m2, brake_gain_nm_per_bar: the starting point (nominal belief).
        bounds: VehicleBounds.
        pressure_max_bar: P_max, bar (the candidate actuators clip to it).
        settings: IdentificationSettings.
    """

    def __init__(self, wheel_radius_m: float, wheel_inertia_kg_m2: float,
                 brake_gain_nm_per_bar: float, bounds: VehicleBounds, pressure_max_bar: float,
                 settings: IdentificationSettings | None = None, mass_kg: float = 275.0):
        self.radius_m = wheel_radius_m
        self.bounds = bounds
        self.settings = s = settings or IdentificationSettings()
        self.gain_range = bounds.gain_constant_range(wheel_radius_m)
        start_gain = wheel_radius_m * brake_gain_nm_per_bar / wheel_inertia_kg_m2
        self.starting_gain = min(max(start_gain, self.gain_range[0]), self.gain_range[1])
        # Prior: a1 = R*m/I at a nominal quarter-car mass, a2 = K_b/I.  Its weight is a
        # millionth of one onset window (delta_v ~ 0.05 m/s, integral P ~ 0.1 bar*s): it only
        # defines the estimate before data; the onset data are nearly collinear, so a heavier
        # prior on the (unknown) mass term would pull the gain along the weak direction.
        prior_a = (wheel_radius_m * mass_kg / wheel_inertia_kg_m2,
                   self.starting_gain / wheel_radius_m)
        self.balance = WheelBalanceFit(prior_a, (2.5e-9, 1e-8))
        self.slope = TyreSlopeFit(s.slope_excitation_slip)
        self.brake = BrakeModelFit(bounds.brake_lag_max_s, bounds.brake_delay_max_s,
                                   pressure_max_bar, s.brake_anchor_s)
        self._window: deque = deque()
        #: (step s, exp(-step/slope_memory_s)): the slope fit's forgetting factor of that step.
        self._forget = (math.nan, math.nan)
        self.reset()

    def reset(self) -> None:
        self.balance.reset()
        self.slope.reset()
        self.brake.reset()
        self._clear_window()
        self.braking_time_s = 0.0
        self.gain_trusted = False
        self.failed = False
        #: A trusted gain left its bounds in this stop (the failure then lasts).
        self.left_bounds = False
        self.pressure_seen = False
        self.last_schedule: Schedule | None = None

    def _clear_window(self) -> None:
        self._window.clear()
        self._window_span_s = 0.0

    def restart(self) -> None:
        """A pause or a gap in the samples: the windows start again, what was learned stays."""
        self._clear_window()
        self.brake.resync()

    def slip_rate_per_s(self) -> float:
        """d(lambda)/dt over the current window, 1/s (0 before two samples)."""
        rows, span = self._window, self._window_span_s
        return (rows[-1][4] - rows[0][4]) / span if len(rows) > 1 and span > 0.0 else 0.0

    # --- one sample ----------------------------------------------------------------------------
    def observe(self, slip_ratio: float, vehicle_speed_m_s: float, brake_pressure_bar: float,
                last_command_bar_s: float, dt_s: float) -> None:
        """The sample now (lambda, v m/s, measured P bar or NaN) and the command sent dt_s ago."""
        s = self.settings
        if not math.isfinite(slip_ratio):
            # Nothing to identify from (a caller that does not give the slip): the starting
            # point stays, and the deadline does not run.
            self._clear_window()
            return
        if dt_s > 0.0:
            self.braking_time_s += dt_s
        if not math.isfinite(brake_pressure_bar):
            self._clear_window()
            self._check_failure()
            return
        self.pressure_seen = True
        if dt_s > 0.0:
            self.brake.add(brake_pressure_bar, last_command_bar_s, dt_s)
        omega = (1.0 - slip_ratio) * vehicle_speed_m_s / self.radius_m
        window = self._window
        # The window's span is the sum of the steps of its rows but the first.
        span = self._window_span_s + dt_s if window else 0.0
        window.append((dt_s, omega, vehicle_speed_m_s, brake_pressure_bar, slip_ratio))
        while len(window) > 2 and span - window[1][0] >= s.balance_window_s - 1e-12:
            window.popleft()
            span -= window[0][0]
        self._window_span_s = span
        if span >= s.balance_window_s - 1e-12:
            self._add_window(window, span)
        self._update_trust()

    def _add_window(self, rows, span_s: float) -> None:
        s = self.settings
        first, last = rows[0], rows[-1]
        # The wheel-balance model holds while the wheel turns (a locked wheel is held at 0 by the
        # brake, not by the balance) and while the pressure is inside its limits.
        slips = [row[4] for row in rows]
        if min(slips) < -0.5 or max(slips) > 0.95:
            return
        speed_change = last[2] - first[2]
        if abs(last[3] - first[3]) >= s.excitation_pressure_bar:
            pressure_integral, previous = 0.0, first   # trapezoidal
            for row in itertools.islice(rows, 1, None):
                pressure_integral += 0.5 * (previous[3] + row[3]) * row[0]
                previous = row
            self.balance.add(speed_change, pressure_integral, first[1] - last[1])
        else:
            self.balance.frozen_samples += 1
        if last[0] != self._forget[0]:
            self._forget = (last[0], math.exp(-last[0] / s.slope_memory_s))
        self.slope.add(0.5 * (first[4] + last[4]), speed_change / span_s, self._forget[1],
                       abs(last[4] - first[4]) >= s.slope_excitation_slip)

    def _update_trust(self) -> None:
        s = self.settings
        gain = self.radius_m * self.balance.coefficients[1]
        inside = self.gain_range[0] < gain < self.gain_range[1]
        if not self.gain_trusted:
            self.gain_trusted = inside and \
                self.balance.relative_std_of_a2() <= s.gain_trust_relative_std
            # A gain trusted after the deadline ends the fallback (noise can keep the
            # standard error up for longer than the deadline; the safe schedule is for while
            # the data do not support a gain, not for the rest of the stop).  A gain that
            # left its bounds does not: the data contradicted the model.
            self.failed = self.failed and not (self.gain_trusted and not self.left_bounds)
        elif not inside:
            self.gain_trusted = False
            self.failed = self.left_bounds = True
        self._check_failure()

    def _check_failure(self) -> None:
        if not self.gain_trusted and self.braking_time_s > self.settings.trust_deadline_s:
            self.failed = True

    # --- what the law uses ---------------------------------------------------------------------
    @property
    def gain_constant(self) -> float:
        gain = self.radius_m * self.balance.coefficients[1]
        return min(max(gain, self.gain_range[0]), self.gain_range[1])

    @property
    def brake_trusted(self) -> bool:
        return self.brake.discriminates(self.settings.brake_trust_ratio) \
            and self.brake.excitation_bar >= self.settings.brake_trust_excitation_bar

    def pole(self, slip_ratio: float, vehicle_speed_m_s: float) -> float:
        """p = (R^2*m/I + 1 - lambda)*|d(v_dot)/d(lambda)|/v, clamped to [0, pole_max], 1/s."""
        slope = self.slope.slope_m_s2
        if slope is None or not (self.gain_trusted and math.isfinite(slip_ratio)):
            return 0.0
        inertia_ratio = max(self.radius_m * self.balance.coefficients[0], 0.0)
        pole = (inertia_ratio + 1.0 - slip_ratio) * max(-slope, 0.0) / vehicle_speed_m_s
        return min(pole, self.settings.pole_max_per_s)

    def safe_gain_constant(self) -> float:
        """The gain of the safe schedule, m/(bar*s^2): the largest the data allow, i.e. the
        estimate plus ``safe_gain_sigmas`` standard errors, at most the upper bound (a larger
        gain constant makes the law gentler: never more aggressive than the data support).
        Without data (no measured pressure, no excitation) it is the upper bound.
        """
        relative_std = self.balance.relative_std_of_a2()
        if not math.isfinite(relative_std):
            return self.gain_range[1]
        return min(self.gain_constant * (1.0 + self.settings.safe_gain_sigmas * relative_std),
                   self.gain_range[1])

    def schedule(self, slip_ratio: float, vehicle_speed_m_s: float) -> Schedule:
        if self.failed:
            schedule = Schedule(self.safe_gain_constant(), 0.0, self.bounds.brake_lag_max_s,
                                self.bounds.brake_delay_max_s, False, SCHEDULE_SAFE)
        else:
            if self.brake_trusted:
                lag, delay = self.brake.lag_and_delay()
                invert = lag > 0.0
            else:
                lag, delay, invert = 0.0, 0.0, False
            source = SCHEDULE_IDENTIFIED if self.gain_trusted else SCHEDULE_STARTING_POINT
            schedule = Schedule(self.gain_constant, self.pole(slip_ratio, vehicle_speed_m_s),
                                lag, delay, invert, source)
        self.last_schedule = schedule
        return schedule

    def applied_rate(self) -> float | None:
        """The trusted brake model's applied pressure rate now (bar/s), or None."""
        return self.brake.applied_rate() if self.brake_trusted else None
