"""The vehicle speed of the controller (abs_controller.command_stage), without ROS.

speed_source auto / measured / estimated, a NaN measured speed braking on the estimate of its
stamp, neither speed -> held and counted, the speed probe's slip_scale, and the pairing of
speed_estimate with wheel_state and slip_reference: every arrival order, the wait running out,
duplicates, stamps going backwards, the buffer bound, an estimate used only for its own stamp.
"""

from __future__ import annotations

import math

import pytest

from abs_controller.command_stage import (BrakeCommandStage, LATEST, PAIRED, PROBE_SAMPLES,
                                          PairingSettings, SPEED_ESTIMATED, SPEED_MEASURED,
                                          SPEED_NONE, SpeedEstimateSample)
from abs_controller.controller_node import PARAMETERS
from abs_controller.dafc import DafcSlipLaw
from abs_controller.laws import build_command_stage
from abs_controller.slip_control import STATUS_OK, STATUS_REJECTED, SlipController
from abs_graph.kinematics import slip_ratio

pytestmark = pytest.mark.unit

PERIOD_NS = 1_000_000
RADIUS_M = 0.25
SPEED_M_S = 20.0
DEFAULTS = {name: default for name, default, _, _ in PARAMETERS}


def speed_of(k: int) -> float:
    """The true vehicle speed at sample k: braking at 8 m/s^2 from SPEED_M_S, m/s."""
    return SPEED_M_S - 8.0 * k * PERIOD_NS * 1e-9


def omega_of(k: int) -> float:
    """A wheel whose slip wobbles around 0.1, rad/s."""
    return (1.0 - 0.1 - 0.01 * math.sin(0.7 * k)) * speed_of(k) / RADIUS_M


def reference_of(k: int) -> float:
    return 0.12 + 0.0005 * k


def make_stage(speed_source="auto", expected=True, **settings) -> BrakeCommandStage:
    return BrakeCommandStage(SlipController(DafcSlipLaw()), RADIUS_M,
                             PairingSettings(speed_estimate_expected=expected, **settings),
                             speed_source)


def wheel(stage, k, measured=None, now_s=0.0):
    """wheel_state k with the true speed measured (``measured`` overrides it; NaN: none)."""
    speed = speed_of(k) if measured is None else measured
    return stage.on_wheel_state(k * PERIOD_NS, omega_of(k), 50.0, speed, now_s)


def reference(stage, k, now_s=0.0):
    return stage.on_slip_reference(k * PERIOD_NS, reference_of(k), now_s)


def estimate(stage, k, speed=None, slip_scale=1.0, valid=True, now_s=0.0):
    """speed_estimate k with the true speed (``speed`` overrides it)."""
    sample = SpeedEstimateSample(speed_of(k) if speed is None else speed, slip_scale, valid)
    return stage.on_speed_estimate(k * PERIOD_NS, sample, now_s)


def lockstep_step(stage, k, measured=None, estimated=None, slip_scale=1.0, valid=True):
    """The graph's order: wheel_state, speed_estimate, slip_reference; the one command."""
    out = wheel(stage, k, measured)
    out += estimate(stage, k, estimated, slip_scale, valid)
    out += reference(stage, k)
    assert [o.stamp_ns for o in out] == [k * PERIOD_NS]
    return out[0]


# --- which speed --------------------------------------------------------------------------------
def test_a_nan_measured_speed_brakes_on_the_estimate_exactly_as_with_the_speed_measured():
    """No speed sensor: the commands equal those of the true speed measured (and no estimate
    expected) when the estimate equals the true speed.
    """
    blind, measured = make_stage(), make_stage(expected=False)
    blind_out, measured_out = [], []
    for k in range(60):
        blind_out.append(lockstep_step(blind, k, measured=math.nan))
        measured_out += wheel(measured, k) + reference(measured, k)
    assert [o.pressure_rate_bar_s for o in blind_out] == \
        [o.pressure_rate_bar_s for o in measured_out]
    assert {o.speed_source for o in blind_out} == {SPEED_ESTIMATED}
    assert {o.status for o in blind_out} == {STATUS_OK}
    assert any(o.pressure_rate_bar_s > 0.0 for o in blind_out)     # it brakes
    assert blind.counts[SPEED_ESTIMATED] == 60 and blind.counts[SPEED_NONE] == 0
    assert blind.controller.diagnostics.rejected_samples == 0


def test_the_command_uses_the_estimated_speed_for_slip_and_law():
    stage = make_stage()
    direct = SlipController(DafcSlipLaw())
    for k in range(20):
        v_hat = speed_of(k) * 1.02                 # an estimate 2 % high
        out = lockstep_step(stage, k, measured=math.nan, estimated=v_hat)
        expected = direct.step(slip_ratio(v_hat, omega_of(k), RADIUS_M), reference_of(k), v_hat,
                               0.0 if k == 0 else 1e-3, 50.0)
        assert out.pressure_rate_bar_s == expected


def test_auto_prefers_a_finite_measured_speed():
    with_estimate, without = make_stage(), make_stage(expected=False)
    for k in range(20):
        out = lockstep_step(with_estimate, k, estimated=speed_of(k) * 1.1)
        (plain,) = wheel(without, k) + reference(without, k)
        assert out.speed_source == SPEED_MEASURED
        assert out.pressure_rate_bar_s == plain.pressure_rate_bar_s
    assert with_estimate.counts[SPEED_MEASURED] == 20


@pytest.mark.parametrize("measured", [math.nan, math.inf, -math.inf])
def test_auto_takes_the_estimate_where_the_measured_speed_is_not_finite(measured):
    stage = make_stage()
    assert lockstep_step(stage, 0, measured=measured).speed_source == SPEED_ESTIMATED


def test_measured_ignores_the_estimate():
    stage = make_stage("measured")
    assert lockstep_step(stage, 0).speed_source == SPEED_MEASURED
    out = lockstep_step(stage, 1, measured=math.nan)
    assert (out.speed_source, out.status) == (SPEED_NONE, STATUS_REJECTED)


def test_estimated_ignores_the_measured_speed():
    stage, reference_stage = make_stage("estimated"), make_stage()
    for k in range(10):
        v_hat = speed_of(k) * 0.97
        out = lockstep_step(stage, k, estimated=v_hat)            # measured: the true speed
        same = lockstep_step(reference_stage, k, measured=math.nan, estimated=v_hat)
        assert out.speed_source == SPEED_ESTIMATED
        assert out.pressure_rate_bar_s == same.pressure_rate_bar_s
    out = lockstep_step(stage, 10, estimated=math.nan)
    assert (out.speed_source, out.status) == (SPEED_NONE, STATUS_REJECTED)


@pytest.mark.parametrize("estimated, valid", [(math.nan, True), (math.inf, True),
                                              (SPEED_M_S, False)],
                         ids=["nan", "inf", "invalid"])
def test_neither_speed_holds_as_a_rejected_sample_and_is_counted(estimated, valid):
    stage = make_stage()
    first = lockstep_step(stage, 0)
    assert first.pressure_rate_bar_s > 0.0                          # raising the pressure
    out = lockstep_step(stage, 1, measured=math.nan, estimated=estimated, valid=valid)
    # As the guard answers a rejected sample: the last command held, an increase made 0.
    assert (out.speed_source, out.status, out.pressure_rate_bar_s) == (SPEED_NONE,
                                                                       STATUS_REJECTED, 0.0)
    values = stage.diagnostic_values()
    assert (values[SPEED_MEASURED], values[SPEED_ESTIMATED], values[SPEED_NONE]) == (1, 0, 1)
    assert values["rejected_samples"] == 1
    assert any("no usable vehicle speed" in n for n in stage.take_notices())


def test_a_held_release_stays_a_release():
    """A negative last command is held through a sample without a speed."""
    stage = make_stage()
    for k in range(3):
        wheel(stage, k)
        estimate(stage, k)
        stage.on_slip_reference(k * PERIOD_NS, 0.0, 0.0)     # reference 0: release
    last = stage.controller.diagnostics.last_command_bar_s
    assert last < 0.0
    assert lockstep_step(stage, 3, measured=math.nan, valid=False).pressure_rate_bar_s == last


def test_no_estimate_expected_and_none_given_is_todays_nan_speed():
    stage = make_stage(expected=False)
    out = wheel(stage, 0, measured=math.nan) + reference(stage, 0)
    assert [(o.speed_source, o.status) for o in out] == [(SPEED_NONE, STATUS_REJECTED)]


def test_estimated_without_an_estimator_is_refused_with_the_parameter_named():
    with pytest.raises(ValueError, match="expected_speed_estimate_publishers"):
        build_command_stage({**DEFAULTS, "speed_source": "estimated"})
    with pytest.raises(ValueError, match="speed_source"):
        build_command_stage({**DEFAULTS, "speed_source": "guessed"})
    stage = build_command_stage({**DEFAULTS, "speed_source": "estimated",
                                 "expected_speed_estimate_publishers": 1})
    assert stage.speed_source == "estimated" and stage.settings.speed_estimate_expected
    assert not build_command_stage(DEFAULTS).settings.speed_estimate_expected


# --- the speed probe ----------------------------------------------------------------------------
def test_slip_scale_scales_the_tracked_reference_and_counts_probe_samples():
    probed, scaled = make_stage(), make_stage(expected=False)
    for k in range(30):
        scale = 0.4 if 10 <= k < 20 else 1.0
        out = lockstep_step(probed, k, measured=math.nan, slip_scale=scale)
        wheel(scaled, k)
        (same,) = scaled.on_slip_reference(k * PERIOD_NS, scale * reference_of(k), 0.0)
        assert out.pressure_rate_bar_s == same.pressure_rate_bar_s
    assert probed.counts[PROBE_SAMPLES] == 10
    assert probed.diagnostic_values()[PROBE_SAMPLES] == 10


def test_slip_scale_applies_with_a_measured_speed_too():
    probed, scaled = make_stage(), make_stage(expected=False)
    out = lockstep_step(probed, 0, slip_scale=0.5)
    wheel(scaled, 0)
    (same,) = scaled.on_slip_reference(0, 0.5 * reference_of(0), 0.0)
    assert out.speed_source == SPEED_MEASURED
    assert out.pressure_rate_bar_s == same.pressure_rate_bar_s


@pytest.mark.parametrize("slip_scale", [0.0, -0.5, 1.5, math.nan, math.inf])
def test_a_bad_slip_scale_is_ignored_and_counted(slip_scale):
    bad, good = make_stage(), make_stage()
    out = lockstep_step(bad, 0, slip_scale=slip_scale)
    assert out.pressure_rate_bar_s == lockstep_step(good, 0).pressure_rate_bar_s
    assert bad.diagnostic_values()["invalid_slip_scales"] == 1
    assert bad.counts[PROBE_SAMPLES] == 0


def test_slip_scale_leaves_the_fallback_slip_and_a_bad_reference_alone():
    probed, plain = make_stage(reference_wait_s=0.5), make_stage(reference_wait_s=0.5)
    # No reference at all: the wait has run out at the estimate; the fallback slip, unscaled.
    wheel(probed, 0)
    out = estimate(probed, 0, slip_scale=0.5, now_s=1.0)
    wheel(plain, 0)
    (same,) = estimate(plain, 0, now_s=1.0)
    assert out[0].pressure_rate_bar_s == same.pressure_rate_bar_s
    # A reference above 1 stays invalid (the fallback is tracked), not 0.5 * 1.5.
    wheel(probed, 1)
    estimate(probed, 1, slip_scale=0.5)
    probed.on_slip_reference(PERIOD_NS, 1.5, 0.0)
    assert probed.controller.diagnostics.invalid_references == 1
    assert probed.counts[PROBE_SAMPLES] == 0


# --- pairing ------------------------------------------------------------------------------------
ORDERS = {
    "graph": ["w", "e", "r"],
    "reference_first": ["r", "e", "w"],
    "estimate_last": ["w", "r", "e"],
    "wheel_last": ["e", "r", "w"],
    "estimate_first": ["e", "w", "r"],
    "reference_between": ["r", "w", "e"],
}


@pytest.mark.parametrize("order", ORDERS.values(), ids=ORDERS.keys())
def test_every_arrival_order_pairs_all_three_and_gives_the_same_commands(order):
    stage, expected = make_stage(), make_stage(expected=False)
    got, want = [], []
    for k in range(20):
        for topic in order:
            got += {"w": lambda: wheel(stage, k, math.nan), "e": lambda: estimate(stage, k),
                    "r": lambda: reference(stage, k)}[topic]()
        want += wheel(expected, k) + reference(expected, k)
    assert [(o.stamp_ns, o.reference_source, o.speed_source) for o in got] == \
        [(k * PERIOD_NS, PAIRED, SPEED_ESTIMATED) for k in range(20)]
    assert [o.pressure_rate_bar_s for o in got] == [o.pressure_rate_bar_s for o in want]


def test_a_wheel_state_waits_for_its_estimate_after_its_reference():
    stage = make_stage()
    assert wheel(stage, 0, math.nan) == []
    assert reference(stage, 0) == []                         # the estimate is still to come
    assert stage.waiting == 1
    assert [o.speed_source for o in estimate(stage, 0)] == [SPEED_ESTIMATED]


def test_not_expected_nothing_waits_for_an_estimate():
    stage = make_stage(expected=False)
    assert wheel(stage, 0, math.nan) == []
    assert len(reference(stage, 0)) == 1


def test_the_wait_runs_out_without_the_estimate():
    stage = make_stage(reference_wait_s=0.5)
    wheel(stage, 0, now_s=10.0)
    reference(stage, 0, now_s=10.0)
    assert stage.on_wait_timer(10.49) == []
    (with_speed,) = stage.on_wait_timer(10.5)
    assert (with_speed.reference_source, with_speed.speed_source) == (PAIRED, SPEED_MEASURED)
    wheel(stage, 1, math.nan, now_s=11.0)
    reference(stage, 1, now_s=11.0)
    (without,) = stage.on_wait_timer(11.5)
    assert (without.speed_source, without.status) == (SPEED_NONE, STATUS_REJECTED)
    assert stage.diagnostic_values()["speed_estimate_missing"] == 2
    # It came after all: late, dropped, and never used for a later stamp.
    assert estimate(stage, 1, now_s=11.6) == []
    assert stage.diagnostic_values()["late_speed_estimates"] == 1
    wheel(stage, 2, math.nan, now_s=12.0)
    reference(stage, 2, now_s=12.0)
    assert stage.on_wait_timer(12.5)[0].speed_source == SPEED_NONE


def test_the_wait_runs_out_without_the_reference_but_with_the_estimate():
    stage = make_stage(reference_wait_s=0.5)
    lockstep_step(stage, 0, math.nan)
    wheel(stage, 1, math.nan, now_s=1.0)
    assert estimate(stage, 1, now_s=1.0) == []              # waits for the reference
    (out,) = stage.on_wait_timer(1.5)
    assert (out.reference_source, out.speed_source) == (LATEST, SPEED_ESTIMATED)


def test_an_estimate_of_a_later_stamp_settles_the_earlier_wheel_states():
    """Estimates arrive in stamp order: estimate 2 means 1 will not get its own."""
    stage = make_stage()
    lockstep_step(stage, 0, math.nan)
    wheel(stage, 1, math.nan)
    reference(stage, 1)                                      # 1 waits for its estimate
    wheel(stage, 2, math.nan)
    out = estimate(stage, 2)
    assert [(o.stamp_ns, o.speed_source) for o in out] == [(PERIOD_NS, SPEED_NONE)]
    out = reference(stage, 2)
    assert [(o.stamp_ns, o.speed_source) for o in out] == [(2 * PERIOD_NS, SPEED_ESTIMATED)]


def test_a_reference_of_a_later_stamp_does_not_answer_a_wheel_state_still_owed_its_estimate():
    stage = make_stage()
    lockstep_step(stage, 0, math.nan)
    wheel(stage, 1, math.nan)
    wheel(stage, 2, math.nan)
    assert reference(stage, 2) == []          # 1 lost its reference, not its estimate
    out = estimate(stage, 1)
    assert [(o.stamp_ns, o.reference_source, o.speed_source) for o in out] == [
        (PERIOD_NS, LATEST, SPEED_ESTIMATED)]
    out = estimate(stage, 2)
    assert [(o.stamp_ns, o.reference_source) for o in out] == [(2 * PERIOD_NS, PAIRED)]


def test_an_estimate_is_used_only_for_its_own_stamp():
    stage = make_stage(lockstep=False)
    estimate(stage, 0)
    reference(stage, 0)
    assert wheel(stage, 0, math.nan)[0].speed_source == SPEED_ESTIMATED
    # Not lockstep: 1 is answered at once; estimate 0 is not reused for it.
    assert wheel(stage, 1, math.nan)[0].speed_source == SPEED_NONE
    assert estimate(stage, 1) == []                          # too late for 1
    assert stage.counts["late_speed_estimate"] == 1
    # An estimate of a later stamp is kept for its own wheel_state, not used earlier.
    estimate(stage, 3)
    assert wheel(stage, 2, math.nan)[0].speed_source == SPEED_NONE
    assert wheel(stage, 3, math.nan)[0].speed_source == SPEED_ESTIMATED


def test_duplicate_estimates_are_dropped_and_counted():
    stage = make_stage()
    estimate(stage, 0, speed=SPEED_M_S)
    assert estimate(stage, 0, speed=1.0) == []               # the first of the stamp is kept
    (out,) = wheel(stage, 0, math.nan) + reference(stage, 0)
    expected = make_stage()
    estimate(expected, 0, speed=SPEED_M_S)
    (same,) = wheel(expected, 0, math.nan) + reference(expected, 0)
    assert out.pressure_rate_bar_s == same.pressure_rate_bar_s
    assert stage.diagnostic_values()["duplicate_speed_estimates"] == 1
    assert any("duplicate speed_estimate" in n for n in stage.take_notices())


@pytest.mark.parametrize("order", [["e", "r", "w"], ["w", "e", "r"], ["r", "w", "e"]],
                         ids=["estimate_first", "wheel_first", "estimate_last"])
def test_a_looped_replay_with_estimates_resets_and_answers_like_the_first_pass(order):
    stage = make_stage()
    first = [lockstep_step(stage, k, math.nan) for k in range(30)]
    replay = []
    for k in range(30):
        for topic in order:
            replay += {"w": lambda: wheel(stage, k, math.nan), "e": lambda: estimate(stage, k),
                       "r": lambda: reference(stage, k)}[topic]()
    assert [(o.stamp_ns, o.speed_source, o.reference_source) for o in replay] == \
        [(o.stamp_ns, SPEED_ESTIMATED, PAIRED) for o in first]
    assert [o.pressure_rate_bar_s for o in replay] == [o.pressure_rate_bar_s for o in first]
    assert stage.counts["stamp_reset"] == 1
    # The estimate stamps go back before the wheel stamps only if the replay's estimate comes
    # first (else the wheel_state's reset has forgotten the old timeline's estimates already).
    assert stage.counts["speed_estimate_stamp_reset"] == int(order.index("e") < order.index("w"))
    assert stage.counts["late_speed_estimate"] == 0


def test_estimates_of_the_old_timeline_are_forgotten_when_the_wheel_stamps_go_back():
    stage = make_stage(lockstep=False)
    for k in range(5):
        estimate(stage, k)
    estimate(stage, 7)                                         # never answered on this timeline
    for k in range(5):
        wheel(stage, k, math.nan)
    # The replay's wheel_state 7 must not take the old timeline's estimate 7.
    assert wheel(stage, 0, math.nan)[0].speed_source == SPEED_NONE
    assert wheel(stage, 7, math.nan)[0].speed_source == SPEED_NONE


def test_the_estimate_buffer_is_bounded():
    stage = make_stage(lockstep=False, buffer_size=4)
    for k in range(10):
        estimate(stage, k)
    # Only the newest four are kept: 6..9.
    sources = [wheel(stage, k, math.nan)[0].speed_source for k in range(10)]
    assert sources == [SPEED_NONE] * 6 + [SPEED_ESTIMATED] * 4


def test_waiting_for_estimates_never_blocks_an_answer():
    stage = make_stage(buffer_size=4)
    out = []
    for k in range(10):
        out += wheel(stage, k, math.nan)
        out += reference(stage, k)                           # no estimates at all
    assert [o.stamp_ns // PERIOD_NS for o in out] == list(range(6))
    assert {o.speed_source for o in out} == {SPEED_NONE}
    assert stage.waiting == 4
