"""Wheel speed between the updates of a held wheel-speed signal (no rclpy).

A toothed-wheel sensor reports omega as one tooth angle over the time between the last two tooth
edges and holds that value until the next edge.  At low wheel speed the edges come tens of
milliseconds apart (a 48-tooth wheel of R = 0.25 m at R*omega = 1.5 m/s: one edge every 22 ms),
and a wheel running into lock keeps reading the speed it had an edge ago: the slip the
controller computes stays near the reference while the true slip climbs to 1.

:class:`HeldWheelSpeed` extrapolates the held value along the signal's recent slope, downwards
only, until the next update:

    omega_hat(t) = max(0, y_e + min(0, s) * min(t - t_e, extrapolation_max_s)),
    s = (omega_e - y_q) / (t_e - t_q)

with t_e the time of the latest update, omega_e its value, y_e the mean of the samples held
since, and (t_q, y_q) the latest earlier hold at least ``slope_window_s`` before it (the oldest
kept if none is): a slope over one sample period between two close updates (two edges in one
period, or a sensor that lowers its reading each sample while an edge is overdue) would
extrapolate the noise of one period.  Only a falling wheel is extrapolated: reading the wheel
slower than it is makes the slip law release early, the safe side; reading it faster would
brake into a lock.  The cap bounds what a wrong slope can do: a real hold ends within one tooth
interval (the sensor lowers its reading once an edge is overdue), a hold seen in a signal that
barely moves may last as long as the wheel keeps its speed.

A noisy sensor adds noise to the held value, so no two samples are equal.  A sample is then
taken as held when it lies within ``noise_sigmas`` standard deviations of the hold's mean
(widened by the mean's own uncertainty, sqrt(1 + 1/n) for n samples held), and the hold is no
older than 1.5 tooth intervals of its speed, 1.5*(2*pi/N)/omega with N = ``encoder_teeth``: a
real hold ends within about one interval (the sensor lowers its reading once an edge is
overdue), while a signal that barely moves, a wheel at high speed with edges every sample,
would otherwise stay within its noise for tens of milliseconds, and its staircase of means and
extrapolations upset a light wheel's loop on ice.  Without the teeth (0) only an exact repeat
is a hold.

The standard deviation is estimated from the signal itself, over the last 64 samples (0 before
32): the median of the absolute second differences divided by 0.6745*sqrt(6) (white noise of
standard deviation sigma has second differences of standard deviation sqrt(6)*sigma; the median
ignores the steps at the edges).  It counts only while that median is at least the median of
the absolute first differences (about sqrt(3) times it for white noise): a signal whose changes
from sample to sample are larger than their own changes is smooth, not noisy (an ideal
sensor's signal, or a noisy one that moves by more than its noise every sample), and its
estimate is 0.  Without noise only an exact repeat is a hold, so a signal that changes every
sample passes unchanged, and a repeated value is used as it is.

With noise the extrapolation is rough, and a light wheel can lock within one tooth interval
between readings.  :func:`resolvable_wheel_speed_rad_s` is the slowest wheel speed at which it
cannot: the wheel reading is up to one interval theta/omega old (theta = 2*pi/N), and in that
time a wheel whose tyre force has collapsed (past the peak) loses up to alpha*theta/omega, with
alpha = K_b*P/I the deceleration of the brake torque alone.  Keeping that loss at most
``speed_loss_per_tooth_max`` times omega needs omega >= sqrt(alpha*theta/speed_loss_per_tooth_max).
"""

from __future__ import annotations

import bisect
import math
from collections import deque

#: Default slope window, s.
SLOPE_WINDOW_S = 0.005
#: Default tolerance of a hold, noise standard deviations.
NOISE_SIGMAS = 4.0
#: Default longest extrapolation from an update, s.
EXTRAPOLATION_MAX_S = 0.02
#: Default teeth of the toothed wheel (the field car's sensor, as the estimator's default).
ENCODER_TEETH = 48
#: Default most wheel speed the brake torque alone may take off within one tooth interval,
#: in units of the wheel speed (the net loss is a fraction of it: the tyre force falls by tens
#: of per cent past the peak, not to zero).
SPEED_LOSS_PER_TOOTH_MAX = 2.0
#: A noisy hold lasts at most this many tooth intervals.
HOLD_INTERVALS_MAX = 1.5
#: Samples the noise estimate is the median over (64 ms at 1 kHz).
NOISE_WINDOW_SAMPLES = 64
#: Median of |x| over the standard deviation, for Gaussian x.
_MEDIAN_ABS_PER_STD = 0.6745


def resolvable_wheel_speed_rad_s(tooth_angle_rad: float, brake_deceleration_rad_s2: float,
                                 speed_loss_per_tooth_max: float) -> float:
    """The slowest wheel speed, rad/s, at which the brake torque alone takes off at most
    ``speed_loss_per_tooth_max`` times the speed within one tooth interval (module docstring):
    sqrt(alpha*theta/loss); 0 for a wheel that is not braked or a loss that is not > 0 (off).

    Args:
        tooth_angle_rad: theta = 2*pi/N of the toothed wheel, rad.
        brake_deceleration_rad_s2: alpha = K_b*P/I, the wheel deceleration of the brake torque,
            rad/s^2.
        speed_loss_per_tooth_max: the loss allowed, in units of the wheel speed.
    """
    if not (speed_loss_per_tooth_max > 0.0 and brake_deceleration_rad_s2 > 0.0):
        return 0.0
    return math.sqrt(brake_deceleration_rad_s2 * tooth_angle_rad / speed_loss_per_tooth_max)


class HeldWheelSpeed:
    """Extrapolates a sample-and-hold wheel speed downwards between its updates.

    Args:
        slope_window_s: least time between the two holds the slope is taken from, s (> 0).
        noise_sigmas: a sample within this many noise standard deviations of the hold's mean
            is held (>= 0; 0: only an exact repeat is).
        extrapolation_max_s: longest extrapolation from an update, s (> 0).
        encoder_teeth: teeth N of the sensor's toothed wheel (>= 0; 0: not known, and only an
            exact repeat is a hold).

    Feed every sample in stamp order with :meth:`update`; :meth:`reset` forgets the history
    (a stamp that went back).
    """

    def __init__(self, slope_window_s: float = SLOPE_WINDOW_S,
                 noise_sigmas: float = NOISE_SIGMAS,
                 extrapolation_max_s: float = EXTRAPOLATION_MAX_S,
                 encoder_teeth: int = ENCODER_TEETH):
        if not (math.isfinite(slope_window_s) and slope_window_s > 0.0):
            raise ValueError(f"slope_window_s must be > 0, got {slope_window_s}")
        if not (math.isfinite(noise_sigmas) and noise_sigmas >= 0.0):
            raise ValueError(f"noise_sigmas must be >= 0, got {noise_sigmas}")
        if not (math.isfinite(extrapolation_max_s) and extrapolation_max_s > 0.0):
            raise ValueError(f"extrapolation_max_s must be > 0, got {extrapolation_max_s}")
        if int(encoder_teeth) != encoder_teeth or encoder_teeth < 0:
            raise ValueError(f"encoder_teeth must be a whole number >= 0, got {encoder_teeth}")
        self.tooth_angle_rad = 2.0 * math.pi / encoder_teeth if encoder_teeth else 0.0
        self.slope_window_s = slope_window_s
        self.noise_sigmas = noise_sigmas
        self.extrapolation_max_s = extrapolation_max_s
        #: Samples whose wheel speed was extrapolated (held for at least one sample while
        #: the wheel was slowing down); cumulative, :meth:`reset` keeps it.
        self.extrapolated_samples = 0
        self.reset()

    def reset(self) -> None:
        """Forget every update (the next sample starts a new history)."""
        # (start time s, mean omega rad/s) of the holds before the current one, oldest first;
        # the oldest is the one at least slope_window_s before the latest update.
        self._holds: deque[tuple[float, float]] = deque()
        self._hold_start_s = math.nan
        self._hold_first = math.nan
        # Sum of the held samples' deviations from the first: the mean of exact repeats is
        # then the repeated value itself, to the bit.
        self._hold_deviation_sum = 0.0
        self._hold_samples = 0
        self._slope_rad_s2 = 0.0
        self._last_two: deque[float] = deque(maxlen=2)
        # |first| and |second differences| of the latest samples, in arrival order and sorted.
        self._differences = (_RunningMedian(), _RunningMedian())
        self._noise_std_rad_s = 0.0

    def noise_std_rad_s(self) -> float:
        """The signal's noise standard deviation as estimated at the latest sample, rad/s."""
        return self._noise_std_rad_s

    def update(self, time_s: float, omega_rad_s: float) -> float:
        """The wheel speed, rad/s, for the sample at ``time_s`` (s) whose signal reads
        ``omega_rad_s`` (rad/s; a non-finite value passes through and restarts the history).
        """
        if not math.isfinite(omega_rad_s) or not math.isfinite(time_s):
            self.reset()
            return omega_rad_s
        if self._hold_samples and time_s <= self._hold_start_s:
            self.reset()      # time went back: a new history
        self._track_noise(omega_rad_s)
        if self._hold_samples and self._is_held(time_s, omega_rad_s):
            self._hold_deviation_sum += omega_rad_s - self._hold_first
            self._hold_samples += 1
            held = self._hold_mean()
            if self._slope_rad_s2 >= 0.0:
                return held
            self.extrapolated_samples += 1
            held_s = min(time_s - self._hold_start_s, self.extrapolation_max_s)
            return max(0.0, held + self._slope_rad_s2 * held_s)
        self._start_hold(time_s, omega_rad_s)
        return omega_rad_s

    def _is_held(self, time_s: float, omega_rad_s: float) -> bool:
        tolerance = self.noise_sigmas * self.noise_std_rad_s()
        if tolerance == 0.0 or self.tooth_angle_rad == 0.0:
            return omega_rad_s == self._hold_first
        mean = self._hold_mean()
        if mean <= 0.0 or (time_s - self._hold_start_s) * mean \
                > HOLD_INTERVALS_MAX * self.tooth_angle_rad:
            return False
        return abs(omega_rad_s - mean) <= tolerance * math.sqrt(1.0 + 1.0 / self._hold_samples)

    def _start_hold(self, time_s: float, omega_rad_s: float) -> None:
        holds = self._holds
        if self._hold_samples:
            holds.append((self._hold_start_s, self._hold_mean()))
        while len(holds) > 1 and time_s - holds[1][0] >= self.slope_window_s:
            holds.popleft()
        if holds:
            first_s, first = holds[0]
            self._slope_rad_s2 = (omega_rad_s - first) / (time_s - first_s)
        else:
            self._slope_rad_s2 = 0.0
        self._hold_start_s, self._hold_first = time_s, omega_rad_s
        self._hold_deviation_sum, self._hold_samples = 0.0, 1

    def _hold_mean(self) -> float:
        return self._hold_first + self._hold_deviation_sum / self._hold_samples

    def _track_noise(self, omega_rad_s: float) -> None:
        last_two = self._last_two
        if len(last_two) == 2:
            first, second = self._differences
            first.add(abs(omega_rad_s - last_two[1]))
            second.add(abs(omega_rad_s - 2.0 * last_two[1] + last_two[0]))
            first_median, second_median = first.median(), second.median()
            counts = len(second) >= NOISE_WINDOW_SAMPLES // 2 and second_median > 0.0 \
                and second_median >= first_median
            self._noise_std_rad_s = (second_median / (_MEDIAN_ABS_PER_STD * math.sqrt(6.0))
                                     if counts else 0.0)
        last_two.append(omega_rad_s)


class _RunningMedian:
    """Median of the latest NOISE_WINDOW_SAMPLES values added."""

    def __init__(self):
        self._arrivals: deque[float] = deque()
        self._sorted: list[float] = []

    def add(self, value: float) -> None:
        self._arrivals.append(value)
        bisect.insort(self._sorted, value)
        if len(self._arrivals) > NOISE_WINDOW_SAMPLES:
            del self._sorted[bisect.bisect_left(self._sorted, self._arrivals.popleft())]

    def __len__(self) -> int:
        return len(self._sorted)

    def median(self) -> float:
        return self._sorted[len(self._sorted) // 2] if self._sorted else 0.0
