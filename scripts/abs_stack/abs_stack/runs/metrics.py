"""Metrics of a run (a :class:`~abs_stack.runs.data.RunData`) and its summary dictionary.


Definitions used by :func:`summarize` (docs/design.md §2, §6):

- braking onset: the first stamp with ``brake_command.pressure_rate > 0`` or true
  ``plant_state.brake_pressure > 0`` (t = 0 in every shipped scenario);
- ``slip_rms_error``: RMS of lambda - lambda_d over the plant_state samples paired by stamp with
  slip_reference, from 0.2 s after the onset, while the true v > 3 m/s;
- ``theta_hat_settling_s``: per road segment (a run of equal true theta in plant_state, in the
  order driven), the time from entering the segment to the first judged sample after which
  |theta_hat - theta| / theta <= 5 % holds at every judged sample of the segment; judged samples
  are those with v > 3 m/s and a road_estimate of the same stamp.  ``None`` when the last judged
  sample is outside the band, or when the segment has no judged sample;
- ``speed_error_max`` and ``speed_error_rms`` (docs/field_conditions.md): max and RMS
  of |v_hat - v| / v over the plant_state samples paired with speed_estimate, from the onset,
  while the true v > 3 m/s (a NaN estimate counts as 1, 100 % off);
- ``theta_error_max``: max |theta_hat - theta| / theta over the samples with v > 3 m/s from
  0.5 s after the onset and 0.5 s after entering the current road segment
  (``THETA_JUDGED_AFTER_NS``).
"""

from __future__ import annotations

import math

import numpy as np

from abs_graph.timebase import NS_PER_S
from abs_plant.quarter_car import VehicleParameters
from abs_plant.road import Scenario
from abs_stack.runs.data import PER_STEP_SERIES, RunData, paired_indices
from abs_stack.runs.stops import LOCK_CHECK_MIN_SPEED_M_S, ideal_stop, stop_metrics

#: lambda - lambda_d is not judged during the first 0.2 s of braking (the pressure build-up).
SLIP_RMS_SKIP_NS = 200_000_000
#: theta_hat counts as settled within this relative error.
THETA_SETTLING_TOLERANCE = 0.05
#: theta_error_max judges theta_hat from this long after the onset and after each road change.
THETA_JUDGED_AFTER_NS = 500_000_000


def braking_onset_ns(run: RunData) -> int | None:
    """First stamp (ns) with a positive commanded pressure rate or a positive true brake
    pressure; None if the run never brakes.
    """
    candidates = [series.stamp_ns[np.flatnonzero(values > 0.0)[:1]]
                  for series, values in ((run.brake_command, run.brake_command.pressure_rate_bar_s),
                                         (run.plant_state, run.plant_state.brake_pressure_bar))]
    onsets = np.concatenate(candidates)
    return int(onsets.min()) if onsets.size else None


def slip_tracking_error(run: RunData) -> tuple[float | None, int]:
    """RMS of lambda - lambda_d (module docstring) and the number of samples it covers; the RMS
    is None when no sample qualifies (no slip_reference, no braking, or too short a run).
    """
    onset = braking_onset_ns(run)
    truth, reference = run.plant_state, run.slip_reference
    index_truth, index_reference = paired_indices(truth.stamp_ns, reference.stamp_ns)
    if onset is None or index_truth.size == 0:
        return None, 0
    judged = ((truth.stamp_ns[index_truth] >= onset + SLIP_RMS_SKIP_NS)
              & (truth.vehicle_speed_m_s[index_truth] > LOCK_CHECK_MIN_SPEED_M_S))
    error = (truth.slip_ratio[index_truth[judged]]
             - reference.slip_ratio[index_reference[judged]])
    if error.size == 0:
        return None, 0
    return float(np.sqrt(np.mean(error ** 2))), int(error.size)


def theta_settling(run: RunData) -> list[dict]:
    """Road segments driven (runs of equal true theta) with the estimator's settling time.

    Returns:
        one dict per segment, in the order driven: ``theta``, ``entered_s`` (time of its first
        sample, s), ``entered_distance_m`` and ``settling_s`` (s after entering; see the module
        docstring; None if it never settles or nothing is judged).
    """
    truth, estimate = run.plant_state, run.road_estimate
    if len(truth) == 0:
        return []
    theta_hat = np.full(len(truth), np.nan)
    index_truth, index_estimate = paired_indices(truth.stamp_ns, estimate.stamp_ns)
    theta_hat[index_truth] = estimate.theta_hat[index_estimate]
    within = np.abs(theta_hat - truth.theta) <= THETA_SETTLING_TOLERANCE * truth.theta
    judged = ~np.isnan(theta_hat) & (truth.vehicle_speed_m_s > LOCK_CHECK_MIN_SPEED_M_S)
    starts = np.concatenate(([0], np.flatnonzero(np.diff(truth.theta) != 0.0) + 1))
    ends = np.append(starts[1:], len(truth))
    segments = []
    for start, end in zip(starts, ends):
        judged_here = start + np.flatnonzero(judged[start:end])
        outside = judged_here[~within[judged_here]]
        settled_from = None
        if judged_here.size and (outside.size == 0 or outside[-1] != judged_here[-1]):
            settled_from = judged_here[0] if outside.size == 0 else \
                judged_here[np.searchsorted(judged_here, outside[-1]) + 1]
        segments.append({
            "theta": float(truth.theta[start]),
            "entered_s": float(truth.time_s[start]),
            "entered_distance_m": float(truth.distance_m[start]),
            "settling_s": None if settled_from is None else
            float((truth.stamp_ns[settled_from] - truth.stamp_ns[start]) / NS_PER_S),
        })
    return segments


def speed_estimate_error(run: RunData) -> tuple[float | None, float | None]:
    """(max, RMS) of |v_hat - v| / v (module docstring); (None, None) when nothing is judged
    (no speed_estimate, no braking).
    """
    onset = braking_onset_ns(run)
    truth, estimate = run.plant_state, run.speed_estimate
    index_truth, index_estimate = paired_indices(truth.stamp_ns, estimate.stamp_ns)
    if onset is None or index_truth.size == 0:
        return None, None
    speed = truth.vehicle_speed_m_s[index_truth]
    judged = (truth.stamp_ns[index_truth] >= onset) & (speed > LOCK_CHECK_MIN_SPEED_M_S)
    if not judged.any():
        return None, None
    error = np.abs(estimate.vehicle_speed_m_s[index_estimate[judged]] - speed[judged]) \
        / speed[judged]
    # A NaN estimate counts as 100 % off (finite, so the summary stays JSON).
    error = np.where(np.isnan(error), 1.0, error)
    return float(error.max()), float(np.sqrt(np.mean(error ** 2)))


def theta_estimate_error(run: RunData) -> float | None:
    """``theta_error_max`` of the module docstring; None when nothing is judged."""
    onset = braking_onset_ns(run)
    truth, estimate = run.plant_state, run.road_estimate
    index_truth, index_estimate = paired_indices(truth.stamp_ns, estimate.stamp_ns)
    if onset is None or index_truth.size == 0:
        return None
    stamps = truth.stamp_ns[index_truth]
    theta = truth.theta[index_truth]
    # Stamp at which each sample's road segment was entered.
    changes = np.concatenate(([0], np.flatnonzero(np.diff(theta) != 0.0) + 1))
    entered = stamps[changes][np.searchsorted(changes, np.arange(theta.size), side="right") - 1]
    judged = ((stamps >= onset + THETA_JUDGED_AFTER_NS)
              & (stamps >= entered + THETA_JUDGED_AFTER_NS)
              & (truth.vehicle_speed_m_s[index_truth] > LOCK_CHECK_MIN_SPEED_M_S))
    if not judged.any():
        return None
    error = np.abs(estimate.theta_hat[index_estimate[judged]] - theta[judged]) / theta[judged]
    return float(error.max())


def _check_scenario(run: RunData, scenario: Scenario):
    """The recorded road must be the scenario's (else its ideal stop means nothing)."""
    recorded = set(np.unique(run.plant_state.theta).tolist())
    expected = {segment.theta for segment in scenario.road}
    if not recorded <= expected:
        raise ValueError(f"{run.bag_dir}: the recorded road theta {sorted(recorded)} is not that "
                         f"of scenario '{scenario.name}' {sorted(expected)}")
    truth = run.plant_state
    if len(truth) and truth.stamp_ns[0] == 0 and not math.isclose(
            truth.vehicle_speed_m_s[0], scenario.initial_speed_m_s, rel_tol=1e-9):
        raise ValueError(f"{run.bag_dir}: the recorded v0 {truth.vehicle_speed_m_s[0]} m/s is "
                         f"not that of scenario '{scenario.name}' "
                         f"({scenario.initial_speed_m_s} m/s)")


def summarize(run: RunData, scenario: Scenario, wall_s: float | None = None,
              params: VehicleParameters | None = None) -> dict:
    """Metrics of a recorded run (docs/design.md §2; definitions in the module docstring).

    Args:
        run: from :func:`read_run`.
        scenario: the scenario the run drove (its road gives the closed-form ideal stop).
        wall_s: wall time of the run, s, if known (gives ``steps_per_s``).
        params: vehicle parameters of the run (default: the pinned ones).

    Returns:
        a JSON-ready dict: ``scenario``; ``stop_time_s``, ``stop_distance_m``, ``locked_time_s``
        (s with lambda > 0.99 while v > 3 m/s), from plant_state, None without it;
        ``ideal_stop_time_s``, ``ideal_stop_distance_m``, ``stop_distance_ratio`` (actual /
        ideal); ``braking_onset_s``; ``slip_rms_error`` and ``slip_rms_samples``;
        ``theta_hat_final`` and ``theta_hat_final_valid`` (last road_estimate);
        ``speed_error_max``, ``speed_error_rms`` and ``theta_error_max``;
        ``theta_hat_settling_s`` (list, one per entry of ``road_segments``, see
        :func:`theta_settling`); ``steps`` (run_status, else the plant_state count),
        ``end_reason`` (stopped, time_limit, error; None without run_status), ``end_detail``,
        ``wall_s``, ``steps_per_s``; ``topic_counts`` (every topic in the bag) and
        ``topics_not_matching_steps`` (per-step graph topics whose count is not ``steps``: the
        bag's topic name, or the graph name of a topic missing from the bag).

    Raises:
        ValueError: the recorded road (theta, v0) is not the scenario's.
    """
    _check_scenario(run, scenario)
    truth = run.plant_state
    ideal = ideal_stop(scenario, params)
    stop = (stop_metrics(truth.time_s, truth.vehicle_speed_m_s, truth.slip_ratio, truth.distance_m)
            if len(truth) else None)
    onset = braking_onset_ns(run)
    slip_rms, slip_samples = slip_tracking_error(run)
    segments = theta_settling(run)
    speed_error_max, speed_error_rms = speed_estimate_error(run)
    estimate = run.road_estimate
    steps = run.run_end.steps if run.run_end is not None else len(truth)
    return {
        "scenario": scenario.name,
        "bag": str(run.bag_dir),
        "stop_time_s": stop.stop_time_s if stop else None,
        "stop_distance_m": stop.stop_distance_m if stop else None,
        "locked_time_s": stop.locked_time_s if stop else None,
        "ideal_stop_time_s": ideal.stop_time_s,
        "ideal_stop_distance_m": ideal.stop_distance_m,
        "stop_distance_ratio": stop.stop_distance_m / ideal.stop_distance_m if stop else None,
        "braking_onset_s": None if onset is None else onset / NS_PER_S,
        "slip_rms_error": slip_rms,
        "slip_rms_samples": slip_samples,
        "theta_hat_final": float(estimate.theta_hat[-1]) if len(estimate) else None,
        "theta_hat_final_valid": bool(estimate.valid[-1]) if len(estimate) else None,
        "theta_hat_settling_s": [segment["settling_s"] for segment in segments],
        "speed_error_max": speed_error_max,
        "speed_error_rms": speed_error_rms,
        "theta_error_max": theta_estimate_error(run),
        "road_segments": segments,
        "steps": steps,
        "end_reason": run.run_end.reason if run.run_end else None,
        "end_detail": run.run_end.detail if run.run_end else "no run_status in the bag",
        "wall_s": wall_s,
        "steps_per_s": steps / wall_s if wall_s else None,
        "topic_counts": dict(run.topic_counts),
        "topics_not_matching_steps": sorted(
            run.topics.get(name, name) for name in PER_STEP_SERIES
            if getattr(run, name) is not None and len(getattr(run, name)) != steps),
    }
