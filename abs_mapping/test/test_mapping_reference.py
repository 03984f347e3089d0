"""The mapping node's ROS-free core: pairing by stamp, fallback, clamping, clipping, resets."""

import math
import random

import numpy as np
import pytest

from abs_mapping.mapping_net import SlipMap, shipped_weights_path
from abs_mapping.slip_reference import (ESTIMATE_DESCENDING, ESTIMATE_NOT_VALID, MAPPED,
                                        NON_FINITE_INPUT, RISE_TOLERANCE, ReferenceSettings,
                                        SlipReferenceOutput, SlipReferenceStage,
                                        WHEEL_STATE_MISSING)
from abs_mapping.surface import peak_locus_samples, peak_on_locus
from abs_plant.quarter_car import VehicleParameters

pytestmark = pytest.mark.unit

SLIP_MAP = SlipMap.load(shipped_weights_path(), VehicleParameters())
MS = 1_000_000  # ns per control period
FALLBACK = ReferenceSettings().fallback_slip_ratio


def _stage(**settings):
    return SlipReferenceStage(SLIP_MAP, ReferenceSettings(**settings))


def _mapped(theta, omega):
    return SLIP_MAP.evaluate(theta, omega).slip_ratio


def test_lockstep_order_answers_each_estimate_with_its_wheel_speed():
    stage = _stage()
    for k, (theta, omega) in enumerate([(0.425, 120.0), (1.667, 100.0), (8.0, 60.0)]):
        assert stage.on_wheel_state(k * MS, omega) == []
        assert stage.on_road_estimate(k * MS, theta, True) == [
            SlipReferenceOutput(k * MS, _mapped(theta, omega), MAPPED)]
    assert stage.counts[MAPPED] == 3


def test_estimate_before_its_wheel_state_waits_for_it():
    stage = _stage()
    assert stage.on_road_estimate(7 * MS, 4.0, True) == []
    assert stage.on_wheel_state(7 * MS, 80.0) == [
        SlipReferenceOutput(7 * MS, _mapped(4.0, 80.0), MAPPED)]


def test_pairing_uses_the_wheel_state_of_the_same_stamp_not_the_latest():
    stage = _stage()
    stage.on_wheel_state(1 * MS, 50.0)
    stage.on_wheel_state(2 * MS, 110.0)
    [first] = stage.on_road_estimate(1 * MS, 1.0, True)
    [second] = stage.on_road_estimate(2 * MS, 1.0, True)
    assert first.slip_ratio == _mapped(1.0, 50.0)
    assert second.slip_ratio == _mapped(1.0, 110.0)
    assert first.slip_ratio != second.slip_ratio


def test_missing_wheel_state_gives_the_fallback_once_a_later_one_shows_it_is_missing():
    stage = _stage()
    assert stage.on_road_estimate(1 * MS, 1.0, True) == []
    assert stage.on_wheel_state(2 * MS, 90.0) == [
        SlipReferenceOutput(1 * MS, FALLBACK, WHEEL_STATE_MISSING)]
    assert stage.on_road_estimate(2 * MS, 1.0, True)[0].reason == MAPPED
    # An estimate older than the newest wheel state, whose own never came, is answered at once.
    stage.on_wheel_state(5 * MS, 90.0)
    assert stage.on_road_estimate(4 * MS, 1.0, True) == [
        SlipReferenceOutput(4 * MS, FALLBACK, WHEEL_STATE_MISSING)]
    assert any("no wheel_state with stamp" in n for n in stage.take_notices())


def test_waiting_estimates_are_bounded():
    stage = _stage(buffer_size=3)
    outputs = [o for k in range(5) for o in stage.on_road_estimate(k * MS, 1.0, True)]
    assert outputs == [SlipReferenceOutput(0, FALLBACK, WHEEL_STATE_MISSING),
                       SlipReferenceOutput(1 * MS, FALLBACK, WHEEL_STATE_MISSING)]
    released = [o for k in range(2, 5) for o in stage.on_wheel_state(k * MS, 70.0)]
    assert [(o.stamp_ns, o.reason) for o in released] == [(k * MS, MAPPED) for k in range(2, 5)]


def test_stored_wheel_states_are_bounded():
    stage = _stage(buffer_size=4)
    for k in range(10):
        stage.on_wheel_state(k * MS, 70.0)
    assert stage.on_road_estimate(5 * MS, 1.0, True)[0].reason == WHEEL_STATE_MISSING
    assert stage.on_road_estimate(6 * MS, 1.0, True)[0].reason == MAPPED
    assert stage.on_road_estimate(9 * MS, 1.0, True)[0].reason == MAPPED


def _references(stage, estimates, omega=130.0, start_k=0):
    """Feed (theta_hat, valid) estimates with their wheel states; the outputs, in order."""
    outputs = []
    for k, (theta, valid) in enumerate(estimates, start=start_k):
        stage.on_wheel_state(k * MS, omega)
        outputs += stage.on_road_estimate(k * MS, theta, valid)
    return outputs


def test_not_valid_estimate_gives_the_fallback_when_the_conservative_reference_is_off():
    stage = _stage(fallback_slip_ratio=0.05, conservative_reference=False)
    stage.on_wheel_state(0, 130.0)
    assert stage.on_road_estimate(0, 0.425, False) == [
        SlipReferenceOutput(0, 0.05, ESTIMATE_NOT_VALID)]
    assert stage.counts[ESTIMATE_NOT_VALID] == 1


def test_a_falling_estimate_that_is_not_valid_yet_is_mapped_with_the_fallback_as_floor():
    stage = _stage(fallback_slip_ratio=0.07)
    thetas = [12.0, 8.0, 3.0, 1.0, 0.6, 0.425]
    outputs = _references(stage, [(theta, False) for theta in thetas])
    assert [o.reason for o in outputs] == [ESTIMATE_DESCENDING] * len(thetas)
    assert [o.slip_ratio for o in outputs] == [max(0.07, _mapped(t, 130.0)) for t in thetas]
    # At omega = 130 rad/s the net gives 0.06 for theta = 12 (the floor acts), 0.24 on dry.
    assert outputs[0].slip_ratio == 0.07 and outputs[-1].slip_ratio > 0.2
    assert stage.counts[ESTIMATE_DESCENDING] == len(thetas) and stage.counts[MAPPED] == 0


def test_wobble_within_the_tolerance_still_counts_as_falling():
    stage = _stage()
    wobble = 1.0 + 0.9 * RISE_TOLERANCE
    outputs = _references(stage, [(2.0, False), (1.0, False), (wobble, False), (0.9, False)])
    assert all(o.reason == ESTIMATE_DESCENDING for o in outputs)


def test_a_rising_estimate_gets_the_fallback_until_it_is_valid_then_a_new_phase_starts():
    stage = _stage(fallback_slip_ratio=0.05)
    rise = 1.0 + 1.5 * RISE_TOLERANCE
    estimates = [(0.425, False), (0.425 * rise, False), (0.3, False),  # rose: fallback, latched
                 (0.425, True),                                       # valid: mapped
                 (8.0, False), (6.0, False)]                          # new phase: falling
    outputs = _references(stage, estimates)
    assert [o.reason for o in outputs] == [ESTIMATE_DESCENDING, ESTIMATE_NOT_VALID,
                                           ESTIMATE_NOT_VALID, MAPPED, ESTIMATE_DESCENDING,
                                           ESTIMATE_DESCENDING]
    assert [o.slip_ratio for o in outputs[1:3]] == [0.05, 0.05]


def test_a_stamp_reset_starts_a_new_phase():
    stage = _stage()
    _references(stage, [(1.0, False), (2.0, False)])  # rose
    outputs = _references(stage, [(3.0, False), (2.0, False)], start_k=0)  # looped replay
    assert [o.reason for o in outputs] == [ESTIMATE_DESCENDING, ESTIMATE_DESCENDING]


def test_optimal_slip_falls_with_theta_at_every_speed():
    """Why a falling estimate gives a safe reference: theta_hat >= theta means lambda*(theta_hat,
    v) <= lambda*(theta, v), on the plant's surface and on the net's loop fixed point.
    """
    thetas = np.geomspace(0.3, 12.0, 80)[:, None]
    speeds = np.linspace(3.5, 45.0, 40)[None, :]
    slip, _, _ = peak_on_locus(thetas, speeds, VehicleParameters())
    assert np.all(np.diff(slip, axis=0) < 0.0)
    # The net's reference at the wheel speed of lambda*(theta_hat, v) falls with theta_hat too.
    radius = VehicleParameters().wheel_radius_m
    mapped = SLIP_MAP.reference_slip_ratios(np.broadcast_to(thetas, slip.shape),
                                            (1.0 - slip) * speeds / radius)
    assert np.all(np.diff(mapped, axis=0) < 0.0)


@pytest.mark.parametrize("theta, omega", [(math.nan, 100.0), (1.0, math.nan), (math.inf, 100.0),
                                          (1.0, -math.inf), (math.nan, math.nan)])
@pytest.mark.parametrize("valid", [True, False])
def test_non_finite_inputs_give_the_fallback_never_nan(theta, omega, valid):
    stage = _stage()
    outputs = []
    for k in range(2):
        stage.on_wheel_state(k * MS, omega)
        outputs += stage.on_road_estimate(k * MS, theta, valid)
    assert outputs == [SlipReferenceOutput(k * MS, FALLBACK, NON_FINITE_INPUT) for k in range(2)]
    assert stage.counts[NON_FINITE_INPUT] == 2
    notices = stage.take_notices()
    assert len(notices) == 1 and "non-finite input" in notices[0]
    assert stage.take_notices() == []


def test_inputs_outside_the_domain_are_clamped_counted_and_noticed_once():
    stage = _stage()
    outputs = []
    for k in range(3):
        stage.on_wheel_state(k * MS, 60.0)
        outputs += stage.on_road_estimate(k * MS, 50.0, True)
    assert [o.slip_ratio for o in outputs] == [_mapped(12.0, 60.0)] * 3
    assert stage.counts["theta_clamped"] == 3
    stage.on_wheel_state(3 * MS, 500.0)
    [above] = stage.on_road_estimate(3 * MS, 8.0, True)
    assert above.slip_ratio == _mapped(8.0, 1e3)
    assert stage.counts["omega_clamped"] == 1
    notices = stage.take_notices()
    assert len(notices) == 2
    assert "outside the training domain" in notices[0]
    assert "off the optimal-slip locus" in notices[1]


def test_output_is_clipped_to_the_range():
    # Dry edge at the lowest speed: the net gives ~0.99 (the peak moves to the locked edge).
    assert _mapped(0.3, 0.0) > 0.95
    stage = _stage(slip_ratio_min=0.06, slip_ratio_max=0.9)
    stage.on_wheel_state(0, 0.0)
    assert stage.on_road_estimate(0, 0.3, True) == [SlipReferenceOutput(0, 0.9, MAPPED)]
    stage.on_wheel_state(1 * MS, 200.0)
    assert stage.on_road_estimate(1 * MS, 12.0, True)[0].slip_ratio == 0.06
    assert stage.counts["output_clipped"] == 2


def test_duplicate_stamps_are_dropped():
    stage = _stage()
    stage.on_wheel_state(0, 40.0)
    assert stage.on_wheel_state(0, 120.0) == []  # the first wheel state of the stamp is kept
    assert stage.on_road_estimate(0, 1.0, True) == [
        SlipReferenceOutput(0, _mapped(1.0, 40.0), MAPPED)]
    assert stage.on_road_estimate(0, 1.0, True) == []
    assert stage.counts["duplicate_wheel_state"] == 1
    assert stage.counts["duplicate_road_estimate"] == 1


def test_stamp_going_backwards_resets_and_leaves_no_estimate_unanswered():
    stage = _stage()
    for k in range(5):
        stage.on_wheel_state(k * MS, 100.0)
        stage.on_road_estimate(k * MS, 1.0, True)
    assert stage.on_road_estimate(5 * MS, 1.0, True) == []  # waits for wheel_state 5
    # Replay loops: wheel_state 0 again.  The waiting estimate is answered with the fallback.
    assert stage.on_wheel_state(0, 90.0) == [
        SlipReferenceOutput(5 * MS, FALLBACK, WHEEL_STATE_MISSING)]
    assert stage.counts["stamp_reset"] == 1
    assert stage.on_road_estimate(0, 1.0, True) == [
        SlipReferenceOutput(0, _mapped(1.0, 90.0), MAPPED)]
    assert any("went back" in n for n in stage.take_notices())


def test_any_interleaving_answers_every_estimate_exactly_once_with_its_own_wheel_speed():
    rng = random.Random(7)
    count = 200
    omegas = {k * MS: rng.uniform(0.0, 150.0) for k in range(count)}
    thetas = {k * MS: math.exp(rng.uniform(math.log(0.3), math.log(12.0))) for k in range(count)}
    for trial in range(20):
        # Each topic arrives in order; the two are merged at random.
        events = ["wheel"] * count + ["estimate"] * count
        rng.shuffle(events)
        stage = _stage(buffer_size=count)
        wheel_k = estimate_k = 0
        outputs = []
        for event in events:
            if event == "wheel":
                outputs += stage.on_wheel_state(wheel_k * MS, omegas[wheel_k * MS])
                wheel_k += 1
            else:
                stamp = estimate_k * MS
                outputs += stage.on_road_estimate(stamp, thetas[stamp], True)
                estimate_k += 1
        assert [o.stamp_ns for o in outputs] == [k * MS for k in range(count)]
        assert all(o.reason == MAPPED for o in outputs)
        expected = [min(max(_mapped(thetas[o.stamp_ns], omegas[o.stamp_ns]), 0.03), 0.9)
                    for o in outputs]
        assert [o.slip_ratio for o in outputs] == expected


def test_bad_settings_are_rejected():
    with pytest.raises(ValueError, match="slip_ratio_min < slip_ratio_max"):
        ReferenceSettings(slip_ratio_min=0.5, slip_ratio_max=0.4)
    with pytest.raises(ValueError, match="slip_ratio_min < slip_ratio_max"):
        ReferenceSettings(slip_ratio_max=1.2)
    with pytest.raises(ValueError, match="outside the clip range"):
        ReferenceSettings(fallback_slip_ratio=0.02)
    with pytest.raises(ValueError, match="buffer_size"):
        ReferenceSettings(buffer_size=0)


def test_default_fallback_is_below_the_optimal_slip_of_every_road_up_to_the_start_speed():
    thetas = np.geomspace(0.3, 12.0, 60)[:, None]
    speeds = np.linspace(3.0, 33.33, 60)[None, :]
    slip, _, _ = peak_on_locus(thetas, speeds, VehicleParameters())
    assert FALLBACK < slip.min() < FALLBACK + 0.005


def test_loop_through_the_wheel_speed_has_static_gain_below_one():
    # With omega as input, lambda -> omega = (1 - lambda)*v/R -> lambda_d closes a loop
    # (docs/design.md §3).  At fixed v its static gain d lambda_d / d lambda must stay below 1
    # for the reference to have a unique, attracting fixed point; unclipped it reaches 1 where
    # lambda* -> 1 (theta ~ 0.3 below ~3.5 m/s), the 0.9 clip keeps it <= 0.83.
    samples = peak_locus_samples(VehicleParameters(), SLIP_MAP.domain, theta_count=50,
                                 speed_count=70)
    radius = VehicleParameters().wheel_radius_m
    settings = ReferenceSettings()

    def reference(slip):
        mapped = SLIP_MAP.reference_slip_ratios(
            samples.theta, (1.0 - slip) * samples.vehicle_speed_m_s / radius)
        return np.clip(mapped, settings.slip_ratio_min, settings.slip_ratio_max)

    target = np.minimum(samples.slip_ratio, settings.slip_ratio_max)
    step = 1e-4
    gain = (reference(target + step) - reference(target - step)) / (2.0 * step)
    assert gain.min() >= 0.0
    assert gain.max() < 0.85
    assert np.max(np.abs(reference(target) - target)) < 0.004  # the fixed point is lambda*
