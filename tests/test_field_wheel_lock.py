"""No wheel lock above 3 m/s on the shipped field scenarios that end on dry asphalt, in the
one-process loop (issue 16's target; docs/field_conditions.md).

There the 48-tooth wheel sensor updates omega every 20-70 ms in the last metres, while the
reference slip is 0.6-0.8; the controller's extrapolation of the held wheel speed
(abs_controller.held_wheel_speed) is what keeps the wheel turning.  The same runs without it
lock, which shows what these tests guard.
"""

from __future__ import annotations

import pytest

from abs_plant.road import load_scenario
from abs_stack.runs.one_process import run_stack_loop
from abs_stack.runs.stops import stop_metrics

pytestmark = pytest.mark.slow

ENDS_ON_DRY = ("dry_field", "ice_to_dry_field")


def locked_time_s(scenario: str, extrapolate: bool) -> float:
    run = run_stack_loop(load_scenario(scenario),
                         {"controller": {"extrapolate_held_wheel_speed": extrapolate}})
    truth = run.plant_state
    metrics = stop_metrics(truth.stamp_ns * 1e-9, truth.vehicle_speed_m_s, truth.slip_ratio,
                           truth.distance_m)
    assert run.run_end.reason == "stopped"
    return metrics.locked_time_s


@pytest.mark.parametrize("scenario", ENDS_ON_DRY)
def test_the_wheel_never_locks_above_3_m_s(scenario):
    assert locked_time_s(scenario, extrapolate=True) == 0.0


@pytest.mark.parametrize("scenario", ENDS_ON_DRY)
def test_without_the_extrapolation_the_wheel_locks_above_3_m_s(scenario):
    assert locked_time_s(scenario, extrapolate=False) > 0.005
