"""theta observer with white omega noise of 0.05 rad/s standard deviation (issue 4): within
10 % within 0.3 s of brake onset and within 0.5 s of a road jump, staying there while v > 3 m/s.

The noisy scenarios are made by the scenario parser (abs_plant.road.parse_scenario with a
``sensors`` block), exactly as a scenario file with ``sensors: {omega_noise_std_rad_s: 0.05,
seed: N}`` would be.
"""

from __future__ import annotations

import numpy as np
import pytest

from abs_estimator.accuracy import MIN_SPEED_M_S, offline_run, with_omega_noise
from abs_plant.road import load_scenario

pytestmark = pytest.mark.unit

NOISE_STD_RAD_S = 0.05
TOLERANCE = 0.10


def noisy_run(name: str, seed: int):
    scenario = with_omega_noise(load_scenario(name), NOISE_STD_RAD_S, seed)
    assert scenario.sensors.omega_noise_std_rad_s == NOISE_STD_RAD_S
    return offline_run(scenario)


@pytest.mark.parametrize("road, seed", [("dry", 1), ("wet", 2), ("snow", 3), ("ice", 4),
                                        ("ice", 5), ("dry_to_ice", 6), ("ice_to_dry", 7)])
def test_within_10_percent_under_omega_noise(road, seed):
    run = noisy_run(road, seed)
    measured = run.trajectory.measured_omega_rad_s - run.trajectory.omega_rad_s
    assert np.std(measured) == pytest.approx(NOISE_STD_RAD_S, rel=0.1), "noise is really there"
    assert run.settling_time_s(0, TOLERANCE) <= 0.3
    for segment in range(1, len(run.segments())):
        assert run.settling_time_s(segment, TOLERANCE) <= 0.5


def test_noise_keeps_the_estimate_valid_and_the_residual_at_the_noise_level():
    run = noisy_run("ice", 8)
    settled = (run.trajectory.time_s > 0.3) & (run.trajectory.vehicle_speed_m_s > MIN_SPEED_M_S)
    assert run.estimate.valid[settled].all()
    residual = run.estimate.residual_rms_rad_s[settled]
    assert np.median(residual) == pytest.approx(NOISE_STD_RAD_S, rel=0.3)
