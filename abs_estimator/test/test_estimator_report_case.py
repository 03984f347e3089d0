"""The report's own case (its Fig. 5): dry road theta = 0.425, theta_max = 0.5, plain gradient
law with gamma = 1e5 (abs_estimator.accuracy.REPORT_CASE).

Fig. 5 shows the estimate ineffective while the relative velocity is small and converging to
theta once it is large enough.  With plain gamma = 1e5 the adaptation has a lightly damped
~6 kHz mode; the alpha(.) injection of eq. (15) is what makes it converge at a practical
sub-step (docs/design.md §4) -- both halves are checked.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from abs_estimator.accuracy import REPORT_CASE, offline_run

pytestmark = pytest.mark.unit

THETA = 0.425


def test_estimate_waits_for_relative_velocity_then_converges_to_theta():
    run = offline_run("dry", REPORT_CASE)
    assert run.scenario.road[0].theta == THETA
    theta_hat = run.estimate.theta_hat
    small_slip = np.abs(run.estimate.relative_speed_hat_m_s) < REPORT_CASE.relative_speed_min_m_s
    first_excited = int(np.argmax(~small_slip))
    assert first_excited > 5, "the run starts free rolling"
    np.testing.assert_array_equal(theta_hat[:first_excited], REPORT_CASE.theta_initial)
    assert run.settling_time_s(0, 0.05) <= 0.3
    # Converged to theta, not stuck at a bound.
    assert run.max_error_after(0, 0.3) < 0.01


def test_without_alpha_the_plain_law_chatters_between_the_bounds():
    params = dataclasses.replace(REPORT_CASE, alpha_scale=0.0)
    run = offline_run("dry", params)
    late = run.trajectory.time_s > 0.3
    theta_hat = run.estimate.theta_hat[late]
    at_bound = (theta_hat <= params.theta_min) | (theta_hat >= params.theta_max)
    assert at_bound.mean() > 0.2
    assert run.max_error_after(0, 0.3) > 0.15
