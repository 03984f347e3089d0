"""theta observer on the exact plant model, offline: convergence after brake onset and after a
road jump (issue 4).

Runs: the pinned plant, the slip held at the true lambda*(theta, v) by the full-state oracle,
the observer fed the measured omega and brake pressure (abs_estimator.accuracy.offline_run).
Targets: |theta_hat - theta|/theta <= 5 % within 0.3 s of brake onset (t = 0) and staying there
while v > 3 m/s; after the jump of dry_to_ice and ice_to_dry within 5 % again in <= 0.5 s.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from abs_estimator.accuracy import MIN_SPEED_M_S, offline_run

pytestmark = pytest.mark.unit

ONSET_LIMIT_S = 0.3
JUMP_LIMIT_S = 0.5
TOLERANCE = 0.05


@functools.lru_cache(maxsize=None)
def clean_run(name: str):
    return offline_run(name)


@pytest.mark.parametrize("road", ["dry", "wet", "snow", "ice", "dry_to_ice", "ice_to_dry"])
def test_within_5_percent_by_0_3_s_after_brake_onset_and_staying(road):
    run = clean_run(road)
    assert run.settling_time_s(0, TOLERANCE) <= ONSET_LIMIT_S


@pytest.mark.parametrize("road", ["dry_to_ice", "ice_to_dry"])
def test_within_5_percent_by_0_5_s_after_the_theta_jump_and_staying(road):
    run = clean_run(road)
    assert len(run.segments()) == 2, "the scenario has one jump"
    # Just after the jump the estimate is the old road's: the test must be able to fail.
    start, _ = run.segments()[1]
    just_after = np.searchsorted(run.trajectory.time_s, start)
    assert run.relative_error[just_after] > 0.5
    assert run.settling_time_s(1, TOLERANCE) <= JUMP_LIMIT_S


@pytest.mark.parametrize("road", ["dry", "wet", "snow", "ice"])
def test_exact_model_gives_an_unbiased_estimate(road):
    # With the model exact the only error left is discretisation; taking the output error at the
    # end of each sub-step instead of its start gave ~0.8 % here (docs/design.md §4).
    run = clean_run(road)
    assert run.max_error_after(0, 0.5) < 0.005


@pytest.mark.parametrize("road", ["dry", "ice", "dry_to_ice"])
def test_vehicle_speed_hat_follows_the_vehicle_without_reading_it(road):
    run = clean_run(road)
    moving = run.trajectory.vehicle_speed_m_s > MIN_SPEED_M_S
    error = run.estimate.vehicle_speed_hat_m_s[moving] - run.trajectory.vehicle_speed_m_s[moving]
    assert np.max(np.abs(error)) < 0.05


@pytest.mark.parametrize("road", ["dry", "ice"])
def test_valid_comes_after_the_estimate_has_converged(road):
    run = clean_run(road)
    valid = run.estimate.valid
    first_valid = int(np.argmax(valid))
    assert valid.any() and not valid[0]
    assert run.relative_error[first_valid:][run.trajectory.vehicle_speed_m_s[first_valid:]
                                            > MIN_SPEED_M_S].max() <= TOLERANCE
    # ... and it stays valid while the wheel is braked at the optimal slip.
    moving = run.trajectory.vehicle_speed_m_s > MIN_SPEED_M_S
    assert valid[first_valid:][moving[first_valid:]].all()
