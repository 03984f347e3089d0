"""Sub-step convergence of the plant integrator (issue: halving the sub-step changes the stopping
distance by < 0.05 % on dry and on ice, under a fixed-pressure and a slip-tracking input)."""

import pytest

from abs_stack.runs.stops import stop_metrics
from abs_plant.oracle import FullStateSlipTracker
from abs_plant.road import load_scenario
from abs_plant.simulation import simulate

pytestmark = pytest.mark.unit


def pressure_ramp_then_hold(target_bar: float, rate_bar_s: float = 2000.0,
                            period_s: float = 1e-3):
    """Ramp the brake pressure to a fixed value at the given rate, then hold it (the last ramp
    step lands exactly on the target, so rounding in P cannot add a step of 2 bar)."""
    def controller(time_s, measured, state):
        return min(rate_bar_s, max(0.0, (target_bar - state.brake_pressure_bar) / period_s))
    return controller


def stop_distance(scenario, controller, substeps):
    run = simulate(scenario, controller, substeps=substeps)
    assert run.stop_reason == "stopped"
    return stop_metrics(run.time_s, run.vehicle_speed_m_s, run.slip_ratio,
                        run.distance_m).stop_distance_m


@pytest.mark.parametrize("road", ["dry", "ice"])
@pytest.mark.parametrize("input_kind", ["fixed_pressure", "slip_tracking"])
def test_halving_the_substep_changes_stop_distance_below_0_05_percent(road, input_kind):
    scenario = load_scenario(road)

    def make_controller():
        if input_kind == "fixed_pressure":
            # 40 bar holds the dry wheel below lock; on ice it locks: both regimes are covered.
            return pressure_ramp_then_hold(40.0)
        return FullStateSlipTracker(scenario)

    coarse = stop_distance(scenario, make_controller(), substeps=10)
    fine = stop_distance(scenario, make_controller(), substeps=20)
    assert abs(coarse - fine) / fine < 5e-4
