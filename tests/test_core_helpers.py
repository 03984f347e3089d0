"""The helpers the cores share (abs_graph.kinematics, .notices, .timebase) and the named constant
structures of the compiled sub-step loops (abs_plant.quarter_car, abs_estimator.observer)."""

from __future__ import annotations

import ast
import inspect
import math
import textwrap

import pytest

from abs_estimator.observer import IntervalConstants, ThetaObserver, _propagate_interval
from abs_graph.kinematics import slip_ratio
from abs_graph.notices import NoticeCounter
from abs_graph.timebase import NS_PER_S, interval_s
from abs_plant.quarter_car import PlantConstants, QuarterCar, VehicleParameters, _integrate_period

pytestmark = pytest.mark.unit


# --- slip_ratio --------------------------------------------------------------------------------
def test_slip_ratio_takes_speed_then_wheel_speed_then_radius():
    assert slip_ratio(20.0, 80.0, 0.25) == 0.0      # rolling
    assert slip_ratio(20.0, 0.0, 0.25) == 1.0       # locked
    assert slip_ratio(20.0, 72.0, 0.25) == (20.0 - 0.25 * 72.0) / 20.0


@pytest.mark.parametrize("speed, omega", [(0.0, 80.0), (-1.0, 80.0), (20.0, math.nan),
                                          (math.inf, 80.0), (20.0, -math.inf)])
def test_slip_ratio_where_undefined_is_nan_or_the_callers_standstill_value(speed, omega):
    assert math.isnan(slip_ratio(speed, omega, 0.25))                # the controller's input
    assert slip_ratio(speed, omega, 0.25, standstill=0.0) == 0.0      # the plant's ground truth


# --- NoticeCounter -----------------------------------------------------------------------------
def test_notice_counter_counts_every_event_and_queues_each_kind_once():
    notices = NoticeCounter()
    assert notices.take() == [] and notices.counts["gap"] == 0
    assert notices.notice("gap", "a gap") is True
    assert notices.notice("gap", "another gap") is False
    assert notices.notice("stale", "stale") is True
    assert notices.counts == {"gap": 2, "stale": 1}
    assert notices.take() == ["a gap" + NoticeCounter.ONCE_SUFFIX,
                              "stale" + NoticeCounter.ONCE_SUFFIX]
    assert notices.take() == []
    assert notices.notice("gap", "gap again") is False and notices.take() == []
    assert notices.counts["gap"] == 3


# --- interval_s --------------------------------------------------------------------------------
def test_interval_s_is_the_stamp_difference_times_1e_9_and_0_without_a_previous_stamp():
    assert (NS_PER_S, type(NS_PER_S)) == (10**9, int)
    assert interval_s(5_000_000, None) == 0.0
    for stamp, previous in ((3_000_000, 2_000_000), (7_123_456_789, 12_345), (0, 1_000_000)):
        assert interval_s(stamp, previous) == (stamp - previous) * 1e-9   # bit for bit
    assert interval_s(2 * NS_PER_S, NS_PER_S) == 1.0


# --- the compiled loops' constants -------------------------------------------------------------
def fields_read(kernel, name: str = "constants") -> set[str]:
    """Attributes the kernel's source reads from ``name`` or from a local alias of it."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(kernel.py_func)))
    aliases = {name} | {target.id for node in ast.walk(tree) if isinstance(node, ast.Assign)
                        and isinstance(node.value, ast.Name) and node.value.id == name
                        for target in node.targets if isinstance(target, ast.Name)}
    return {node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name) and node.value.id in aliases}


@pytest.mark.parametrize("kernel, structure", [(_integrate_period, PlantConstants),
                                               (_propagate_interval, IntervalConstants)])
def test_every_field_the_kernel_reads_is_a_field_of_its_structure_and_all_are_read(kernel,
                                                                                   structure):
    assert fields_read(kernel) == set(structure._fields)


def test_the_plant_and_the_observer_pass_their_structures_by_name():
    params = VehicleParameters()
    constants = QuarterCar(params)._constants
    assert type(constants) is PlantConstants
    assert constants.wheel_radius_m == params.wheel_radius_m
    assert constants.kappa_per_m == params.tire.kappa_per_m
    assert all(type(value) is float for value in constants)
    observer = ThetaObserver()
    constants = observer._constants
    assert type(constants) is IntervalConstants
    assert constants.normalise is observer.params.normalise_adaptation
    assert constants.neg_kb == -observer.vehicle.brake_gain_nm_per_bar
    assert all(type(getattr(constants, f)) is (bool if f == "normalise" else float)
               for f in IntervalConstants._fields)


@pytest.mark.unit
def test_diagnostic_window_reports_once_per_period_with_what_grew():
    from abs_graph.diagnostic_window import DiagnosticWindow
    window = DiagnosticWindow(0.1, warn_counters=("rejected",))
    ms = 1_000_000
    reports = []
    for k in range(251):
        values = {"samples": k + 1, "rejected": 1 if k >= 150 else 0, "mode": "lockstep"}
        report = window.observe(k * ms, lambda: values)
        if report is not None:
            reports.append(report)
    assert [r.stamp_ns for r in reports] == [100 * ms, 200 * ms]
    assert [r.grown for r in reports] == [(), ("rejected",)]
    assert reports[0].deltas == {"samples": 100, "rejected": 0}  # text values have no delta
    assert reports[0].rate_hz("samples") == pytest.approx(1000.0, rel=1e-12)
    final = window.close(250 * ms, {"samples": 251, "rejected": 1, "mode": "lockstep"})
    assert (final.span_s, final.deltas["samples"]) == (pytest.approx(0.05), 50)


@pytest.mark.unit
def test_diagnostic_window_starts_again_when_the_stamps_go_back_and_takes_a_new_period():
    from abs_graph.diagnostic_window import DiagnosticWindow
    window = DiagnosticWindow(0.1, warn_counters=())
    ms = 1_000_000
    assert window.observe(50 * ms, lambda: {"n": 0}) is None
    assert window.observe(10 * ms, lambda: {"n": 1}) is None     # a looped replay: no report
    assert window.observe(109 * ms, lambda: {"n": 2}) is None    # 99 ms after the new start
    window.period_s = 0.05
    assert window.observe(60 * ms + 1, lambda: {"n": 3}).span_s == pytest.approx(0.05, abs=1e-9)
    with pytest.raises(ValueError, match="> 0"):
        window.period_s = 0.0
