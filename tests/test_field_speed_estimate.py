"""The speed and road estimates of the shipped field scenarios meet issue 16's bounds in the
one-process loop: while v > 3 m/s, |v_hat - v|/v <= 4 % at every sample and <= 2.5 % RMS, and
theta_hat within 10 % from 0.5 s after the onset and after each road change
(abs_stack.runs.metrics; docs/field_conditions.md).

The 48-tooth wheel's reading lags the wheel; on dry, where the stop lasts 1.4 s and the bias
learnt at the onset integrates into v_hat for all of it, the fusion meets the bound only
because it brings the reading to the sample time (abs_estimator.toothed_wheel).
"""

from __future__ import annotations

import pytest

from abs_plant.road import field_scenario_names, load_scenario
from abs_stack.runs.metrics import summarize
from abs_stack.runs.one_process import run_stack_loop

pytestmark = pytest.mark.slow


def estimate_errors(scenario_name: str, user: dict | None = None) -> dict:
    scenario = load_scenario(scenario_name)
    run = run_stack_loop(scenario, user)
    assert run.run_end.reason == "stopped"
    return summarize(run, scenario)


@pytest.mark.parametrize("scenario", field_scenario_names())
def test_speed_and_road_estimates_are_within_the_issue_bounds(scenario):
    summary = estimate_errors(scenario)
    assert summary["speed_error_max"] <= 0.04
    assert summary["speed_error_rms"] <= 0.025
    assert summary["theta_error_max"] <= 0.10


def test_on_dry_the_reading_taken_as_the_speed_at_the_sample_misses_the_bound():
    summary = estimate_errors("dry_field", {"estimator": {"fusion": {"encoder_teeth": 0}}})
    assert summary["speed_error_max"] > 0.04
