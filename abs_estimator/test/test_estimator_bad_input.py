"""Bad input to the theta observer (issue 4): NaN/inf or implausible omega or pressure, a bad
dt, a gap of several periods, a gap too long to bridge.  A bad sample is rejected (the held
estimate with valid = False), counted, and never reaches the state; the state is never NaN.
"""

from __future__ import annotations

import functools
import math

import pytest
from hypothesis import given, settings, strategies as st

from abs_estimator.accuracy import offline_run
from abs_estimator.observer import ObserverParameters, ThetaObserver

pytestmark = pytest.mark.unit

PERIOD_S = 1e-3


@functools.lru_cache(maxsize=None)
def dry_run():
    return offline_run("dry")


def feed(observer, trajectory, corrupt=None, drop=()):
    """Step through a trajectory; ``corrupt(k, omega, pressure, dt)`` may change a sample;
    samples in ``drop`` are never sent (the next one carries the whole gap).
    """
    outputs = {}
    last_time = None
    for k, (time, omega, pressure) in enumerate(zip(trajectory.time_s,
                                                    trajectory.measured_omega_rad_s,
                                                    trajectory.brake_pressure_bar)):
        if k in drop:
            continue
        dt = 0.0 if last_time is None else time - last_time
        last_time = time
        if corrupt is not None:
            omega, pressure, dt = corrupt(k, omega, pressure, dt)
        outputs[k] = observer.step(omega, pressure, dt)
    return outputs


def assert_finite(output):
    for value in (output.theta_hat, output.vehicle_speed_hat_m_s, output.omega_hat_rad_s,
                  output.relative_speed_hat_m_s, output.residual_rms_rad_s):
        assert math.isfinite(value)


def final_relative_error(outputs, trajectory, k):
    return abs(outputs[k].theta_hat - trajectory.theta[k]) / trajectory.theta[k]


BAD_SAMPLES = {500: ("omega", math.nan), 501: ("pressure", math.inf), 700: ("omega", -math.inf),
               900: ("pressure", math.nan), 901: ("omega", 1e6), 902: ("pressure", -5e3)}


def test_non_finite_or_implausible_samples_are_rejected_held_and_counted():
    trajectory = dry_run().trajectory

    def corrupt(k, omega, pressure, dt):
        if k in BAD_SAMPLES:
            which, value = BAD_SAMPLES[k]
            return (value, pressure, dt) if which == "omega" else (omega, value, dt)
        return omega, pressure, dt

    observer = ThetaObserver()
    outputs = feed(observer, trajectory, corrupt)
    assert observer.counters.rejected_samples == len(BAD_SAMPLES)
    for k in BAD_SAMPLES:
        assert not outputs[k].accepted and not outputs[k].valid
        held = outputs[k - 1] if outputs[k - 1].accepted else outputs[k - 2]
        assert outputs[k].theta_hat == held.theta_hat
        assert outputs[k].vehicle_speed_hat_m_s == held.vehicle_speed_hat_m_s
    for output in outputs.values():
        assert_finite(output)
    # The time of the rejected samples was bridged, not lost: the estimate is as good as without.
    last = max(outputs)
    clean = dry_run()
    assert abs(outputs[last].vehicle_speed_hat_m_s
               - clean.estimate.vehicle_speed_hat_m_s[last]) < 0.01
    assert final_relative_error(outputs, trajectory, last) < 0.01


@pytest.mark.parametrize("bad_dt", [0.0, -PERIOD_S, math.nan, math.inf, -math.inf])
def test_bad_dt_is_rejected_without_touching_the_state(bad_dt):
    trajectory = dry_run().trajectory
    observer = ThetaObserver()
    outputs = feed(observer, trajectory, lambda k, w, p, dt: (w, p, bad_dt if k == 400 else dt))
    assert observer.counters.rejected_samples == 1
    assert not outputs[400].accepted and not outputs[400].valid
    assert outputs[400].theta_hat == outputs[399].theta_hat
    for output in outputs.values():
        assert_finite(output)


def test_gap_of_several_periods_is_bridged_by_the_model():
    run = dry_run()
    observer = ThetaObserver()
    dropped = set(range(600, 606))  # 6 missing samples: the next one comes 7 ms later
    outputs = feed(observer, run.trajectory, drop=dropped)
    assert observer.counters.bridged_gaps == 1
    assert observer.counters.rejected_samples == 0
    after = 606
    assert outputs[after].accepted
    speed_error = outputs[after].vehicle_speed_hat_m_s - run.trajectory.vehicle_speed_m_s[after]
    assert abs(speed_error) < 0.02
    assert final_relative_error(outputs, run.trajectory, after) < 0.05
    assert final_relative_error(outputs, run.trajectory, max(outputs)) < 0.01


def test_gap_too_long_to_bridge_reinitialises():
    params = ObserverParameters()
    observer = ThetaObserver(params=params)
    observer.step(130.0, 0.0, 0.0)
    out = observer.step(128.0, 50.0, 2.0 * params.max_bridge_s)
    assert observer.counters.gap_resets == 1
    assert out.accepted and not out.valid
    assert out.theta_hat == params.theta_initial
    assert out.vehicle_speed_hat_m_s == pytest.approx(0.25 * 128.0)


def test_first_sample_rejected_gives_the_initial_estimate_not_nan():
    observer = ThetaObserver()
    out = observer.step(math.nan, 0.0, 0.0)
    assert not out.accepted and not out.valid
    assert out.theta_hat == observer.params.theta_initial
    assert_finite(out)
    assert observer.state is None


def test_reset_forgets_the_state_and_counts():
    observer = ThetaObserver()
    feed(observer, dry_run().trajectory)
    assert observer.state.theta_hat != observer.params.theta_initial
    observer.reset()
    assert observer.state is None and observer.counters.resets == 1
    out = observer.step(100.0, 0.0, PERIOD_S)
    assert out.theta_hat == observer.params.theta_initial and not out.valid


samples = st.tuples(
    st.one_of(st.floats(-50.0, 200.0), st.sampled_from([math.nan, math.inf, -math.inf, 1e300])),
    st.one_of(st.floats(-10.0, 250.0), st.sampled_from([math.nan, math.inf, -math.inf, -1e300])),
    st.one_of(st.floats(-2e-3, 2e-2), st.sampled_from([0.0, math.nan, math.inf, 0.6])))


@settings(max_examples=60, deadline=None)
@given(st.lists(samples, min_size=1, max_size=40))
def test_state_never_becomes_nan_whatever_the_input(sequence):
    observer = ThetaObserver()
    for omega, pressure, dt in sequence:
        out = observer.step(omega, pressure, dt)
        assert_finite(out)
        if observer.state is not None:
            assert all(map(math.isfinite, (observer.state.eta_n_m_s, observer.state.chi_n_m_s,
                                           observer.state.bristle_deflection_m,
                                           observer.state.theta_hat)))
            assert (observer.params.theta_min <= observer.state.theta_hat
                    <= observer.params.theta_max)
