"""Wheel speed between the updates of a held wheel-speed signal (no rclpy).

A toothed-wheel sensor reports omega as one tooth angle over the time between the last two tooth
edges and holds that value until the next edge.  At low wheel speed the edges come tens of
milliseconds apart (a 48-tooth wheel of R = 0.25 m at R*omega = 1.5 m/s: one edge every 22 ms),
and a wheel running into lock keeps reading the speed it had an edge ago: the slip the
controller computes stays near the reference while the true slip climbs to 1.

:class:`HeldWheelSpeed` extrapolates the held value along the slope of its last two updates,
downwards only, until the next update:

    omega_hat(t) = max(0, omega_e + min(0, s) * (t - t_e)),   s = (omega_e - omega_p) / (t_e - t_p)

with (t_e, omega_e) the latest update (a sample whose value differs from the one before) and
(t_p, omega_p) the one before.  Only a falling wheel is extrapolated: reading the wheel slower
than it is makes the slip law release early, the safe side; reading it faster would brake into
a lock.  A signal that changes every sample (an ideal or noisy sensor) passes through unchanged.
"""

from __future__ import annotations

import math


class HeldWheelSpeed:
    """Extrapolates a sample-and-hold wheel speed downwards between its updates.

    Feed every sample in stamp order with :meth:`update`; :meth:`reset` forgets the history
    (a stamp that went back).
    """

    def __init__(self):
        #: Samples whose wheel speed was extrapolated (held for at least one sample while
        #: the wheel was slowing down); cumulative, :meth:`reset` keeps it.
        self.extrapolated_samples = 0
        self.reset()

    def reset(self) -> None:
        """Forget every update (the next sample starts a new history)."""
        self._previous_value: float | None = None
        self._update_time_s: float | None = None
        self._slope_rad_s2 = 0.0

    def update(self, time_s: float, omega_rad_s: float) -> float:
        """The wheel speed, rad/s, for the sample at ``time_s`` (s) whose signal reads
        ``omega_rad_s`` (rad/s; a non-finite value passes through and restarts the history).
        """
        if not math.isfinite(omega_rad_s) or not math.isfinite(time_s):
            self.reset()
            return omega_rad_s
        if self._previous_value is None or omega_rad_s != self._previous_value:
            if self._previous_value is not None and self._update_time_s is not None \
                    and time_s > self._update_time_s:
                self._slope_rad_s2 = ((omega_rad_s - self._previous_value)
                                      / (time_s - self._update_time_s))
            else:
                self._slope_rad_s2 = 0.0
            self._previous_value = omega_rad_s
            self._update_time_s = time_s
            return omega_rad_s
        held_s = time_s - self._update_time_s
        if self._slope_rad_s2 >= 0.0 or held_s <= 0.0:
            return omega_rad_s
        self.extrapolated_samples += 1
        return max(0.0, omega_rad_s + self._slope_rad_s2 * held_s)
