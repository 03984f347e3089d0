"""Wheel slip, the one quantity every node of the graph computes the same way.

Pure Python (no rclpy, no vehicle model): the plant, the controller and the tools use it.
"""

from __future__ import annotations

import math


def slip_ratio(vehicle_speed_m_s: float, omega_rad_s: float, wheel_radius_m: float,
               standstill: float = math.nan) -> float:
    """Longitudinal slip lambda = (v - R*omega)/v of a braked wheel (0 rolling, 1 locked).

    Args:
        vehicle_speed_m_s: v, m/s.
        omega_rad_s: wheel speed, rad/s.
        wheel_radius_m: R, m.
        standstill: what to return where slip is undefined (v <= 0 or a non-finite input).
            The controller keeps NaN (a sample it must not act on); the plant's ground truth
            reports 0.0 at standstill.
    """
    if not (math.isfinite(omega_rad_s) and math.isfinite(vehicle_speed_m_s)) \
            or vehicle_speed_m_s <= 0.0:
        return standstill
    return (vehicle_speed_m_s - wheel_radius_m * omega_rad_s) / vehicle_speed_m_s
