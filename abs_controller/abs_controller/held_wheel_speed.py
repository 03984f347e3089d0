"""Wheel speed between the updates of a held wheel-speed signal (no rclpy).

A toothed-wheel sensor reports omega as one tooth angle over the time between the last two tooth
edges and holds that value until the next edge.  At low wheel speed the edges come tens of
milliseconds apart (a 48-tooth wheel of R = 0.25 m at R*omega = 1.5 m/s: one edge every 22 ms),
and a wheel running into lock keeps reading the speed it had an edge ago: the slip the
controller computes stays near the reference while the true slip climbs to 1.

:class:`HeldWheelSpeed` extrapolates the held value along the signal's recent slope, downwards
only, until the next update:

    omega_hat(t) = max(0, omega_e + min(0, s) * (t - t_e)),   s = (omega_e - omega_q) / (t_e - t_q)

with (t_e, omega_e) the latest update (a sample whose value differs from the one before) and
(t_q, omega_q) the latest earlier update at least ``slope_window_s`` before it (the oldest kept
if none is): a slope over one sample period between two close updates (two edges in one
period, or a sensor that lowers its reading each sample while an edge is overdue) would
extrapolate the noise of one period.  Only a falling wheel is extrapolated: reading the wheel
slower than it is makes the slip law release early, the safe side; reading it faster would
brake into a lock.  A signal that changes every sample (an ideal or noisy sensor) passes
through unchanged.
"""

from __future__ import annotations

import math
from collections import deque

#: Default slope window, s.
SLOPE_WINDOW_S = 0.005


class HeldWheelSpeed:
    """Extrapolates a sample-and-hold wheel speed downwards between its updates.

    Args:
        slope_window_s: least time between the two updates the slope is taken from, s (> 0).

    Feed every sample in stamp order with :meth:`update`; :meth:`reset` forgets the history
    (a stamp that went back).
    """

    def __init__(self, slope_window_s: float = SLOPE_WINDOW_S):
        if not (math.isfinite(slope_window_s) and slope_window_s > 0.0):
            raise ValueError(f"slope_window_s must be > 0, got {slope_window_s}")
        self.slope_window_s = slope_window_s
        #: Samples whose wheel speed was extrapolated (held for at least one sample while
        #: the wheel was slowing down); cumulative, :meth:`reset` keeps it.
        self.extrapolated_samples = 0
        self.reset()

    def reset(self) -> None:
        """Forget every update (the next sample starts a new history)."""
        # (time s, omega rad/s) of the updates, oldest first; the oldest is the one at least
        # slope_window_s before the latest (or the first ever).
        self._updates: deque[tuple[float, float]] = deque()
        self._slope_rad_s2 = 0.0

    def update(self, time_s: float, omega_rad_s: float) -> float:
        """The wheel speed, rad/s, for the sample at ``time_s`` (s) whose signal reads
        ``omega_rad_s`` (rad/s; a non-finite value passes through and restarts the history).
        """
        if not math.isfinite(omega_rad_s) or not math.isfinite(time_s):
            self.reset()
            return omega_rad_s
        updates = self._updates
        if not updates or omega_rad_s != updates[-1][1]:
            if updates and time_s <= updates[-1][0]:
                self.reset()      # time went back: a new history
            updates.append((time_s, omega_rad_s))
            while len(updates) > 2 and time_s - updates[1][0] >= self.slope_window_s:
                updates.popleft()
            first_s, first = updates[0]
            self._slope_rad_s2 = ((omega_rad_s - first) / (time_s - first_s)
                                  if time_s > first_s else 0.0)
            return omega_rad_s
        held_s = time_s - updates[-1][0]
        if self._slope_rad_s2 >= 0.0 or held_s <= 0.0:
            return omega_rad_s
        self.extrapolated_samples += 1
        return max(0.0, omega_rad_s + self._slope_rad_s2 * held_s)
