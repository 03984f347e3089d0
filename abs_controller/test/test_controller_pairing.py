"""Pairing of wheel states with slip references (abs_controller.command_stage), without ROS.

Exactly one command per wheel_state with its stamp, paired with the reference of the same stamp
in either arrival order; the lockstep wait, the latest-or-fallback rule with its age limit,
duplicates, stamps going backwards, and the time step taken from the stamps.
"""

from __future__ import annotations

import math

import pytest

from abs_controller.command_stage import (BrakeCommandStage, FALLBACK, LATEST, PAIRED,
                                          PairingSettings)
from abs_controller.dafc import DafcSlipLaw
from abs_controller.slip_control import STATUS_REJECTED, SlipController
from abs_graph.kinematics import slip_ratio

pytestmark = pytest.mark.unit

PERIOD_NS = 1_000_000
RADIUS_M = 0.25
SPEED_M_S = 20.0


def omega_for(slip: float) -> float:
    return (1.0 - slip) * SPEED_M_S / RADIUS_M


def make_stage(**settings) -> BrakeCommandStage:
    return BrakeCommandStage(SlipController(DafcSlipLaw()), RADIUS_M, PairingSettings(**settings))


def wheel(stage, k, slip=0.1, now_s=0.0, speed=SPEED_M_S, stamp_ns=None):
    stamp = k * PERIOD_NS if stamp_ns is None else stamp_ns
    return stage.on_wheel_state(stamp, omega_for(slip), 50.0, speed, now_s)


def reference(stage, k, value=0.12, now_s=0.0):
    return stage.on_slip_reference(k * PERIOD_NS, value, now_s)


def test_reference_after_its_wheel_state_is_paired():
    stage = make_stage()
    assert wheel(stage, 0) == []                    # waits for its reference
    out = reference(stage, 0)
    assert [(o.stamp_ns, o.reference_source) for o in out] == [(0, PAIRED)]


def test_reference_before_its_wheel_state_is_paired():
    stage = make_stage()
    assert reference(stage, 0) == []
    out = wheel(stage, 0)
    assert [(o.stamp_ns, o.reference_source) for o in out] == [(0, PAIRED)]


def test_the_command_is_what_the_controller_gives_for_that_pair():
    """The stage adds nothing to the law: lambda from omega, v and R, dt from the stamps."""
    stage = make_stage()
    direct = SlipController(DafcSlipLaw())
    for k in range(30):
        slip = 0.1 + 0.001 * k
        reference(stage, k, 0.12)
        out = wheel(stage, k, slip)
        expected = direct.step(slip_ratio(SPEED_M_S, omega_for(slip), RADIUS_M), 0.12, SPEED_M_S,
                               0.0 if k == 0 else 1e-3, 50.0)
        assert out[0].pressure_rate_bar_s == expected


def test_exactly_one_command_per_wheel_state_in_stamp_order_whatever_the_arrival_order():
    stage = make_stage()
    outputs = []
    order = [("w", 0), ("r", 0), ("r", 1), ("w", 1), ("w", 2), ("w", 3), ("r", 2), ("r", 3),
             ("w", 4), ("r", 5), ("w", 5), ("r", 6), ("w", 6)]
    for topic, k in order:
        outputs += wheel(stage, k) if topic == "w" else reference(stage, k)
    assert [o.stamp_ns // PERIOD_NS for o in outputs] == [0, 1, 2, 3, 4, 5, 6]
    sources = {o.stamp_ns // PERIOD_NS: o.reference_source for o in outputs}
    # 4 lost its reference (5 came next): answered with the latest, 3, one period older.
    assert sources == {0: PAIRED, 1: PAIRED, 2: PAIRED, 3: PAIRED, 4: LATEST, 5: PAIRED,
                       6: PAIRED}
    assert stage.waiting == 0


def test_lockstep_wait_runs_out_into_the_latest_reference():
    stage = make_stage(reference_wait_s=0.5, reference_max_age_s=0.02)
    reference(stage, 0)
    wheel(stage, 0)
    assert wheel(stage, 1, now_s=10.0) == []
    assert stage.next_deadline_s() == pytest.approx(10.5)
    assert stage.on_wait_timer(10.49) == []
    out = stage.on_wait_timer(10.5)
    assert [(o.stamp_ns, o.reference_source) for o in out] == [(PERIOD_NS, LATEST)]
    assert stage.next_deadline_s() is None


def test_no_reference_yet_gives_the_fallback_after_the_wait():
    stage = make_stage(reference_wait_s=0.1)
    wheel(stage, 0, now_s=0.0)
    out = stage.on_wait_timer(0.1)
    assert out[0].reference_source == FALLBACK
    assert stage.counts["reference_missing"] == 1
    assert stage.controller.diagnostics.reference_fallbacks == 1


def test_a_stale_reference_gives_the_fallback():
    stage = make_stage(reference_wait_s=0.0, reference_max_age_s=0.005)
    reference(stage, 0)
    wheel(stage, 0)
    out = []
    for k in range(1, 10):
        out += wheel(stage, k, now_s=float(k))
    sources = [o.reference_source for o in out]
    assert sources == [LATEST] * 5 + [FALLBACK] * 4   # 1..5 ms old, then older than 5 ms
    assert stage.counts["reference_stale"] == 4


def test_not_lockstep_answers_at_once():
    stage = make_stage(lockstep=False)
    reference(stage, 0)
    assert wheel(stage, 0)[0].reference_source == PAIRED
    assert wheel(stage, 1)[0].reference_source == LATEST
    assert reference(stage, 1) == []                       # too late for 1: kept as the latest
    assert stage.counts["late_reference"] == 1
    assert wheel(stage, 2)[0].reference_source == LATEST


def test_duplicate_stamps_are_dropped():
    stage = make_stage()
    reference(stage, 0)
    assert len(wheel(stage, 0)) == 1
    assert wheel(stage, 0) == []
    assert reference(stage, 0) == []
    assert stage.counts["duplicate_wheel_state"] == 1
    assert stage.counts["duplicate_slip_reference"] == 1
    assert stage.commands == 1


@pytest.mark.parametrize("reference_first", [True, False])
def test_a_looped_replay_resets_and_answers_like_the_first_pass(reference_first):
    stage = make_stage()
    first = []
    for k in range(40):
        reference(stage, k, 0.12 + 0.001 * k)
        first += wheel(stage, k, 0.1 + 0.002 * k)
    replay = []
    for k in range(40):
        if reference_first:
            replay += reference(stage, k, 0.12 + 0.001 * k)
            replay += wheel(stage, k, 0.1 + 0.002 * k)
        else:
            replay += wheel(stage, k, 0.1 + 0.002 * k)
            replay += reference(stage, k, 0.12 + 0.001 * k)
    assert [o.reference_source for o in replay] == [PAIRED] * 40
    assert [o.pressure_rate_bar_s for o in replay] == [o.pressure_rate_bar_s for o in first]
    assert stage.counts["stamp_reset"] == 1
    assert stage.controller.diagnostics.time_resets == 1


def test_waiting_wheel_states_are_answered_before_a_reset():
    stage = make_stage()
    reference(stage, 0)
    wheel(stage, 0)
    wheel(stage, 1)   # waits for reference 1
    out = wheel(stage, 0, stamp_ns=0)   # the stamp goes back: 1 must still get its command
    assert [o.stamp_ns for o in out] == [PERIOD_NS]
    assert stage.waiting == 1          # the new 0 waits for its reference


def test_a_bad_wheel_state_is_answered_with_a_held_command_and_counted():
    stage = make_stage()
    reference(stage, 0)
    wheel(stage, 0, slip=0.05)
    reference(stage, 1)
    out = stage.on_wheel_state(PERIOD_NS, math.nan, 50.0, SPEED_M_S, 0.0)
    assert len(out) == 1 and math.isfinite(out[0].pressure_rate_bar_s)
    assert out[0].status == STATUS_REJECTED
    assert stage.diagnostic_values()["rejected_samples"] == 1


def test_bounded_buffers_never_block_an_answer():
    stage = make_stage(buffer_size=4)
    out = []
    for k in range(10):
        out += wheel(stage, k)
    assert [o.stamp_ns // PERIOD_NS for o in out] == list(range(6))
    assert stage.waiting == 4
    assert stage.counts["wait_overflow"] == 6


def test_notices_are_given_once_per_kind():
    stage = make_stage()
    reference(stage, 0)
    wheel(stage, 0)
    wheel(stage, 0)
    wheel(stage, 0)
    notices = stage.take_notices()
    assert len(notices) == 1 and "duplicate" in notices[0]
    assert stage.take_notices() == []
    assert stage.counts["duplicate_wheel_state"] == 2


def test_pairing_settings_are_validated():
    with pytest.raises(ValueError, match="reference_wait_s"):
        PairingSettings(reference_wait_s=-1.0)
    with pytest.raises(ValueError, match="reference_max_age_s"):
        PairingSettings(reference_max_age_s=math.nan)
    with pytest.raises(ValueError, match="buffer_size"):
        PairingSettings(buffer_size=0)
