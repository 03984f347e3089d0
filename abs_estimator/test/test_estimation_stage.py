"""abs_estimator.estimation_stage: pairing wheel_state with imu, the choice of estimator per
sample, stamps -- with recording stand-ins for the two cores (what each was asked, with which dt)
and the real observer for the report's path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from abs_estimator.estimation_stage import (EstimationStage, FUSION, OBSERVER, StageSettings,
                                            build_estimation_stage)
from abs_estimator.estimator_node import parameter_table
from abs_estimator.observer import build_observer

MS = 1_000_000  # ns


@dataclass(frozen=True)
class _Estimate:
    theta_hat: float
    vehicle_speed_hat_m_s: float
    valid: bool
    accepted: bool
    vehicle_speed_std_m_s: float = 0.1
    slip_scale: float = 1.0


class _Core:
    """Records its calls; answers theta_hat = number of calls, v_hat = the first argument."""

    def __init__(self, slip_scale: float = 1.0):
        self.calls: list[tuple] = []
        self.resets = 0
        self.slip_scale = slip_scale

    def step(self, *args):
        self.calls.append(args)
        finite = all(math.isfinite(a) for a in args[:-1])
        return _Estimate(float(len(self.calls)), args[0], finite, finite,
                         slip_scale=self.slip_scale)

    def reset(self):
        self.resets += 1


def stage(estimator="auto", imu_expected=True, fusion_scale=1.0):
    observer, fusion = _Core(), _Core(fusion_scale)
    return EstimationStage(observer, fusion, StageSettings(estimator, imu_expected, 0.5)), \
        observer, fusion


@pytest.mark.unit
def test_auto_answers_samples_with_accelerometer_data_by_the_fusion_and_others_by_the_observer():
    s, observer, fusion = stage()
    out = s.on_wheel_state(0, 100.0, 0.0, now_s=0.0)
    assert out == []  # waits for its imu
    [first] = s.on_imu(0, -0.5, 0.0025, now_s=0.0)
    assert first.source == FUSION and first.stamp_ns == 0 and first.speed_valid
    assert fusion.calls == [(100.0, -0.5, 0.0025, 0.0)]
    # REP 145's "no data" (covariance[0] = -1): the observer, with its own time base.
    [second] = s.on_imu(MS, 0.0, -1.0, 0.0) + s.on_wheel_state(MS, 99.0, 10.0, 0.0)
    assert second.source == OBSERVER and observer.calls == [(99.0, 10.0, 0.0)]
    assert math.isnan(second.vehicle_speed_std_m_s) and second.slip_scale == 1.0
    [third] = s.on_wheel_state(2 * MS, 98.0, 11.0, 0.0) + s.on_imu(2 * MS, -1.0, 0.0025, 0.0)
    # The fusion's dt spans the sample it did not see.
    assert fusion.calls[-1] == (98.0, -1.0, 0.0025, pytest.approx(2e-3))
    assert third.source == FUSION and s.counts[FUSION] == 2 and s.counts[OBSERVER] == 1


@pytest.mark.unit
@pytest.mark.parametrize("choice, sources", [("observer", [OBSERVER, OBSERVER]),
                                             ("fusion", [FUSION, FUSION])])
def test_a_fixed_choice_uses_one_core_whatever_the_imu_says(choice, sources):
    s, observer, fusion = stage(choice)
    out = s.on_imu(0, -0.5, 0.0025, 0.0) + s.on_wheel_state(0, 100.0, 0.0, 0.0)
    out += s.on_imu(MS, math.nan, -1.0, 0.0) + s.on_wheel_state(MS, 99.0, 0.0, 0.0)
    assert [o.source for o in out] == sources
    if choice == "fusion":
        # No accelerometer data: the fusion is asked with NaN, rejects it, and it is counted.
        assert math.isnan(fusion.calls[1][1]) and not out[1].accepted and not out[1].valid
        assert s.counts["no_accelerometer"] == 1 and s.counts["rejected"] == 1


@pytest.mark.unit
def test_a_missing_imu_is_waited_for_then_answered_without_and_counted():
    s, observer, fusion = stage()
    assert s.on_wheel_state(0, 100.0, 0.0, now_s=10.0) == []
    assert s.next_deadline_s() == pytest.approx(10.5)
    assert s.on_wait_timer(10.4) == []
    [out] = s.on_wait_timer(10.5)
    assert out.source == OBSERVER and s.counts["imu_missing"] == 1
    # ... and the imu arriving late is dropped, not paired with the next wheel_state.
    assert s.on_imu(0, -0.5, 0.0025, 11.0) == []
    assert s.counts["late_imu"] == 1


@pytest.mark.unit
def test_an_imu_of_a_later_stamp_settles_the_waiting_wheel_state():
    s, observer, fusion = stage()
    s.on_wheel_state(0, 100.0, 0.0, 0.0)
    [out] = s.on_imu(MS, -0.5, 0.0025, 0.0)
    assert out.stamp_ns == 0 and out.source == OBSERVER and s.counts["imu_missing"] == 1
    [paired] = s.on_wheel_state(MS, 99.0, 0.0, 0.0)
    assert paired.source == FUSION


@pytest.mark.unit
def test_without_an_imu_publisher_nothing_waits():
    s, observer, fusion = stage(imu_expected=False)
    [out] = s.on_wheel_state(0, 100.0, 0.0, 0.0)
    assert out.source == OBSERVER and s.counts["imu_missing"] == 0
    # An imu that came first is still used.
    s.on_imu(MS, -0.5, 0.0025, 0.0)
    [paired] = s.on_wheel_state(MS, 99.0, 0.0, 0.0)
    assert paired.source == FUSION


@pytest.mark.unit
def test_duplicates_are_dropped_and_a_stamp_going_back_resets_both_cores():
    s, observer, fusion = stage()
    s.on_imu(0, -0.5, 0.0025, 0.0)
    s.on_wheel_state(0, 100.0, 0.0, 0.0)
    assert s.on_wheel_state(0, 100.0, 0.0, 0.0) == [] and s.on_imu(0, 0.0, 0.0, 0.0) == []
    assert s.counts["duplicate_wheel_state"] == 1 and s.counts["duplicate_imu"] == 1
    s.on_imu(5 * MS, -0.5, 0.0025, 0.0)
    s.on_wheel_state(5 * MS, 90.0, 0.0, 0.0)
    s.on_wheel_state(6 * MS, 90.0, 0.0, 0.0)  # waits for its imu
    answered = s.on_wheel_state(MS, 95.0, 0.0, 0.0)  # a looped replay
    assert [o.stamp_ns for o in answered] == [6 * MS]
    assert observer.resets == fusion.resets == 1 and s.counts["stamp_reset"] == 1
    [out] = s.on_imu(MS, -0.5, 0.0025, 0.0)
    assert out.stamp_ns == MS and fusion.calls[-1][-1] == 0.0  # a fresh time base


@pytest.mark.unit
def test_the_fusions_slip_scale_and_std_pass_through():
    s, observer, fusion = stage(fusion_scale=0.3)
    [out] = s.on_imu(0, -0.5, 0.0025, 0.0) + s.on_wheel_state(0, 100.0, 0.0, 0.0)
    assert out.slip_scale == 0.3 and out.vehicle_speed_std_m_s == 0.1


@pytest.mark.unit
def test_bad_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="estimator must be one of auto, observer, fusion"):
        StageSettings(estimator="kalman")
    with pytest.raises(ValueError, match="imu_wait_s"):
        StageSettings(imu_wait_s=-1.0)
    with pytest.raises(ValueError, match="needs the fusion core"):
        EstimationStage(_Core(), None, StageSettings("auto"))


@pytest.mark.unit
def test_without_accelerometer_the_stage_gives_exactly_the_observers_estimates():
    """The report's scenarios: every answer is ThetaObserver.step with the stamps' dt."""
    values = {row[0]: row[1] for row in parameter_table()}
    values["expected_imu_publishers"] = 1
    built = build_estimation_stage(values)
    reference = build_observer(values)
    omega, pressure = 133.32, 0.0
    for k in range(300):
        pressure = min(pressure + 2.0, 80.0)
        omega -= 0.05 * pressure / 80.0
        [out] = built.on_wheel_state(k * MS, omega, pressure, 0.0) + \
            built.on_imu(k * MS, math.nan, -1.0, 0.0)
        expected = reference.step(omega, pressure, 0.0 if k == 0 else (k * MS - (k - 1) * MS)
                                  * 1e-9)
        assert (out.theta_hat, out.vehicle_speed_hat_m_s, out.valid) == \
            (expected.theta_hat, expected.vehicle_speed_hat_m_s, expected.valid)
