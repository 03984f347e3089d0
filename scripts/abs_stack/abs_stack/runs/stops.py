"""Braking metrics of a run and the closed-form ideal stop of a road (docs/design.md §2-§3).

The ideal stop brakes at the peak friction mu*(theta, v) of the lumped steady state at every
speed, with no transients:  x_min = integral v dv / (mu*(v)*F_z/m),  t_min = integral dv /
(mu*(v)*F_z/m), from the stop speed to v0.  On a road whose theta changes with distance the
integral is taken segment by segment.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.integrate import cumulative_trapezoid

from abs_plant.quarter_car import VehicleParameters
from abs_plant.road import Scenario
from abs_plant.tire import optimal_slip

LOCKED_SLIP = 0.99
LOCK_CHECK_MIN_SPEED_M_S = 3.0


@dataclass(frozen=True)
class StopMetrics:
    """Stopping time (s) and distance (m) to the stop speed, and time (s) with a locked wheel
    (slip > 0.99) while v > 3 m/s.
    """

    stop_time_s: float
    stop_distance_m: float
    locked_time_s: float


def stop_metrics(time_s, vehicle_speed_m_s, slip_ratio, distance_m,
                 stop_speed_m_s: float = 0.5) -> StopMetrics:
    """Metrics of a sampled run (arrays of equal length, uniform sample period).

    The stop is the first sample with v <= stop speed; a run that never gets there reports its
    last sample (a time-limited run).
    """
    time_s, speed = np.asarray(time_s, float), np.asarray(vehicle_speed_m_s, float)
    slip, distance = np.asarray(slip_ratio, float), np.asarray(distance_m, float)
    stopped = np.flatnonzero(speed <= stop_speed_m_s)
    last = int(stopped[0]) if stopped.size else speed.size - 1
    period = float(time_s[1] - time_s[0]) if time_s.size > 1 else 0.0
    locked = (slip[:last] > LOCKED_SLIP) & (speed[:last] > LOCK_CHECK_MIN_SPEED_M_S)
    return StopMetrics(stop_time_s=float(time_s[last]), stop_distance_m=float(distance[last]),
                       locked_time_s=float(np.count_nonzero(locked) * period))


@dataclass(frozen=True)
class IdealStop:
    """Closed-form ideal stop: time (s) and distance (m) from v0 down to the stop speed."""

    stop_time_s: float
    stop_distance_m: float


@lru_cache(maxsize=256)
def _stop_profile(theta: float, initial_speed_m_s: float, stop_speed_m_s: float,
                  speed_points: int, params: VehicleParameters):
    """X(v), T(v) on one road theta: distance and time to brake at mu*(theta, v) from v down to
    the stop speed, on ``speeds`` = linspace(stop, initial, speed_points).  Read-only arrays.

    Cached: the golden-section search over 4001 speeds takes about 75 ms, and a sweep asks for
    the same (theta, v0) pairs again and again (924 profiles, 105 different, in bench_sweep).
    """
    speeds = np.linspace(stop_speed_m_s, initial_speed_m_s, speed_points)
    _, mu_peak = optimal_slip(theta, speeds, params.tire)
    deceleration = mu_peak * (params.normal_force_n / params.mass_kg)
    profile = (speeds, cumulative_trapezoid(speeds / deceleration, speeds, initial=0.0),
               cumulative_trapezoid(1.0 / deceleration, speeds, initial=0.0))
    for array in profile:
        array.flags.writeable = False
    return profile


def ideal_stop(scenario: Scenario, params: VehicleParameters | None = None,
               stop_speed_m_s: float = 0.5, speed_points: int = 4001) -> IdealStop:
    """Ideal stop of ``scenario`` at mu*(theta, v) everywhere (see the module docstring)."""
    params = params or VehicleParameters()
    profiles = {theta: _stop_profile(theta, scenario.initial_speed_m_s, stop_speed_m_s,
                                     speed_points, params)
                for theta in {segment.theta for segment in scenario.road}}
    speed, position, elapsed = scenario.initial_speed_m_s, 0.0, 0.0
    bounds = [segment.from_x_m for segment in scenario.road[1:]] + [np.inf]
    for segment, end_x in zip(scenario.road, bounds):
        speeds, distance_to_stop, time_to_stop = profiles[segment.theta]
        x_here = float(np.interp(speed, speeds, distance_to_stop))
        t_here = float(np.interp(speed, speeds, time_to_stop))
        if position + x_here <= end_x:
            return IdealStop(stop_time_s=elapsed + t_here, stop_distance_m=position + x_here)
        # Leave the segment at the speed where the remaining stop distance is x_here - length.
        remaining = x_here - (end_x - position)
        speed = float(np.interp(remaining, distance_to_stop, speeds))
        elapsed += t_here - float(np.interp(speed, speeds, time_to_stop))
        position = end_x
    raise AssertionError("the last road segment is unbounded")
