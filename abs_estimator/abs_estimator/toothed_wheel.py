"""The wheel speed at the sample time from a toothed wheel's reading (no rclpy).

A wheel-speed sensor with N teeth reports one tooth angle alpha = 2*pi/N over the time between
the last two tooth edges, and holds that value until the next edge.  The reading is therefore
the mean of omega over the last tooth interval, which ended at the last edge: it is late by the
edge's age plus half the interval (about one tooth interval when an edge comes every sample;
alpha/omega is 1 ms at R*omega = 33 m/s and 6.5 ms at 5 m/s for N = 48, R = 0.25 m).  Taken
as omega at the sample, the lag reads as slip that is not there while the wheel decelerates:
at low slip, where the tyre force is steep in the slip, it is a force the accelerometer fusion
cannot explain, and its bias state absorbs it.

:class:`ToothedWheelSpeed` undoes the lag.  A changed reading y_k (a new edge in the period
(t_{k-1}, t_k]) puts its edge alpha/y_k after the previous one; an edge that this places before
the period means the sensor skipped edges (two in one period report only the last interval), and
whole intervals are added until it lies in the period; one placed after t_k is put at t_k.  The
reading is the wheel speed at the middle of its interval, m_k = t_e - alpha/(2*y_k) (of the part
after the previous edge, should the edge have been moved to t_k), and the speed
at the sample is extrapolated along the slope s from the latest earlier reading at least
``slope_window_s`` before it (the oldest kept if none is; one period between two readings would
extrapolate the noise of one period):

    omega_hat(t_k) = max(0, y + s * min(t_k - m, extrapolation_max_s))

with (m, y) the latest reading, also between edges while it is held.  The cap matters at low
speed: a wheel spinning back up after a near-lock holds one reading for tens of milliseconds, and
a slope carried that far overshoots.  A reading that the sensor lowers because no edge came (at
most one tooth since the last edge) places its edge at t_k, which is what it is: the mean over
the time since the last edge.  Unlike the controller's
:mod:`abs_controller.held_wheel_speed`, which extrapolates only downwards because reading the wheel
too fast brakes it into a lock, this estimate goes both ways: the fusion needs the speed itself,
not a safe side of it.
"""

from __future__ import annotations

import math
from collections import deque


class ToothedWheelSpeed:
    """omega at the sample time from the held reading of an N-tooth wheel.

    Args:
        teeth: N, teeth of the toothed wheel (>= 1).
        slope_window_s: least time between the middles of the two readings the slope is taken
            from, s (> 0).
        extrapolation_max_s: longest extrapolation from a reading's middle, s (>= 0).

    Feed every sample in time order with :meth:`update`; :meth:`reset` forgets the history.
    """

    def __init__(self, teeth: int, slope_window_s: float, extrapolation_max_s: float):
        if int(teeth) != teeth or teeth < 1:
            raise ValueError(f"teeth must be a whole number >= 1, got {teeth}")
        if not (math.isfinite(slope_window_s) and slope_window_s > 0.0):
            raise ValueError(f"slope_window_s must be > 0, got {slope_window_s}")
        if not (math.isfinite(extrapolation_max_s) and extrapolation_max_s >= 0.0):
            raise ValueError(f"extrapolation_max_s must be >= 0, got {extrapolation_max_s}")
        self.tooth_angle_rad = 2.0 * math.pi / int(teeth)
        self.slope_window_s = float(slope_window_s)
        self.extrapolation_max_s = float(extrapolation_max_s)
        self.reset()

    def reset(self) -> None:
        """Forget the readings (the next one starts a new history, taken as fresh)."""
        self._time_s = 0.0
        self._edge_s = 0.0
        # (middle of the tooth interval s, reading rad/s), oldest first; the oldest is the
        # latest one at least slope_window_s before the newest (or the first of the history);
        # the newest is the reading held now.
        self._readings: deque[tuple[float, float]] = deque()
        self._slope_rad_s2 = 0.0

    def update(self, dt_s: float, reading_rad_s: float) -> float:
        """The wheel speed, rad/s, at the sample ``dt_s`` (s, > 0; ignored for the first
        sample of a history) after the previous one, whose sensor reads ``reading_rad_s``
        (rad/s).  A reading that is not a finite number > 0 (a stopped wheel, a fault), or a
        dt that is not a finite number > 0, passes the reading through and restarts the history.
        """
        first = not self._readings
        if not (math.isfinite(reading_rad_s) and reading_rad_s > 0.0
                and (first or (math.isfinite(dt_s) and dt_s > 0.0))):
            self.reset()
            return reading_rad_s
        if first:
            self._edge_s = self._time_s
            self._readings.append((self._time_s, reading_rad_s))
            return reading_rad_s
        period_start_s = self._time_s
        self._time_s += dt_s
        now_s = self._time_s
        if reading_rad_s != self._readings[-1][1]:
            self._new_reading(reading_rad_s, period_start_s, now_s)
        middle_s, reading = self._readings[-1]
        age_s = min(now_s - middle_s, self.extrapolation_max_s)
        return max(0.0, reading + self._slope_rad_s2 * age_s)

    def _new_reading(self, reading_rad_s: float, period_start_s: float, now_s: float) -> None:
        interval_s = self.tooth_angle_rad / reading_rad_s
        edge_s = self._edge_s + interval_s
        if edge_s <= period_start_s:
            # Edges the reading does not show: whole intervals until the edge is in the period.
            edge_s += interval_s * (math.floor((period_start_s - edge_s) / interval_s) + 1)
        edge_s = min(edge_s, now_s)
        # The interval cannot have begun before the previous edge (it is the one after it, or a
        # later one): this keeps the middles in time order whatever the reading.
        middle_s = 0.5 * (edge_s + max(edge_s - interval_s, self._edge_s))
        readings = self._readings
        readings.append((middle_s, reading_rad_s))
        while len(readings) > 2 and middle_s - readings[1][0] >= self.slope_window_s:
            readings.popleft()
        first_s, first = readings[0]
        self._slope_rad_s2 = (reading_rad_s - first) / (middle_s - first_s)
        self._edge_s = edge_s
