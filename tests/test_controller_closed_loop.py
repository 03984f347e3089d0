"""Closed loop of the slip controllers on the pinned plant (abs_plant.simulation), offline.

The controller sees only what wheel_state carries (omega, P, v): lambda comes from the measured
omega and v with the wheel radius, as the node computes it.  lambda_d is the true lambda*(theta,
v) of the road (abs_plant.oracle.OptimalSlipTable at the true theta and speed), so these tests
measure the controller alone, not the estimator or the mapping.

Targets (issue 6): after the first 0.2 s of braking RMS(lambda - lambda_d) <= 0.01 while
v > 3 m/s on dry, wet, snow and ice; no locked wheel (lambda > 0.99) while v > 3 m/s; stopping
distance within 3 % of the full-state oracle (FullStateSlipTracker, same actuator limits); the
adaptation stays inside its bound at every sample and the observer error converges.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from abs_stack.runs.stops import stop_metrics
from abs_plant.oracle import FullStateSlipTracker, OptimalSlipTable
from abs_plant.quarter_car import VehicleParameters
from abs_plant.road import load_scenario
from abs_plant.simulation import simulate

from abs_controller.baselines import BangBangSlipLaw, PidSlipLaw
from abs_controller.dafc import DafcSlipLaw
from abs_controller.slip_control import SlipController
from abs_graph.kinematics import slip_ratio

pytestmark = pytest.mark.slow

ROADS = ("dry", "wet", "snow", "ice")
TRANSIENT_S = 0.2
LOCK_CHECK_SPEED_M_S = 3.0
LOCKED_SLIP = 0.99


class ClosedLoopRecorder:
    """abs_plant controller callable around a SlipController; records what the tests check."""

    def __init__(self, controller: SlipController, scenario, params: VehicleParameters):
        self.controller = controller
        self.scenario = scenario
        self.params = params
        self.table = OptimalSlipTable([segment.theta for segment in scenario.road], params,
                                      scenario.initial_speed_m_s)
        self.previous_time_s = None
        self.slip_reference = []
        self.adaptation_norm = []
        self.observer_error = []

    def __call__(self, time_s, measured, state):
        slip = slip_ratio(measured.vehicle_speed_m_s, measured.omega_rad_s,
                          self.params.wheel_radius_m)
        reference = self.table(self.scenario.theta_at(state.distance_m),
                               state.vehicle_speed_m_s)
        dt_s = 0.0 if self.previous_time_s is None else time_s - self.previous_time_s
        self.previous_time_s = time_s
        command = self.controller.step(slip, reference, measured.vehicle_speed_m_s, dt_s,
                                       measured.brake_pressure_bar)
        self.slip_reference.append(reference)
        self.adaptation_norm.append(self.controller.diagnostics.adaptation_norm)
        self.observer_error.append(getattr(self.controller.law, "observer_error", 0.0))
        return command


def closed_loop(road: str, law):
    """Run ``law`` on ``road``; returns (trajectory, recorder, tracking mask, metrics)."""
    scenario = load_scenario(road)
    params = VehicleParameters()
    recorder = ClosedLoopRecorder(SlipController(law), scenario, params)
    trajectory = simulate(scenario, recorder, params)
    # The last sample (the stop) is not sent to the controller.
    assert len(recorder.slip_reference) == trajectory.steps - 1
    tracked = ((trajectory.time_s[:-1] >= TRANSIENT_S)
               & (trajectory.vehicle_speed_m_s[:-1] > LOCK_CHECK_SPEED_M_S))
    metrics = stop_metrics(trajectory.time_s, trajectory.vehicle_speed_m_s,
                           trajectory.slip_ratio, trajectory.distance_m)
    return trajectory, recorder, tracked, metrics


def tracking_rms(trajectory, recorder, tracked) -> float:
    error = trajectory.slip_ratio[:-1] - np.asarray(recorder.slip_reference)
    return math.sqrt(float(np.mean(error[tracked] ** 2)))


@pytest.fixture(scope="module")
def oracle_distance_m():
    distances = {}
    for road in ROADS:
        scenario = load_scenario(road)
        trajectory = simulate(scenario, FullStateSlipTracker(scenario))
        distances[road] = stop_metrics(trajectory.time_s, trajectory.vehicle_speed_m_s,
                                       trajectory.slip_ratio, trajectory.distance_m
                                       ).stop_distance_m
    return distances


@pytest.fixture(scope="module")
def dafc_runs():
    return {road: closed_loop(road, DafcSlipLaw()) for road in ROADS}


@pytest.mark.parametrize("road", ROADS)
def test_dafc_tracks_the_optimal_slip(dafc_runs, road):
    trajectory, recorder, tracked, _ = dafc_runs[road]
    assert trajectory.stop_reason == "stopped"
    assert np.count_nonzero(tracked) > 500
    assert tracking_rms(trajectory, recorder, tracked) <= 0.01


@pytest.mark.parametrize("road", ROADS)
def test_dafc_never_locks_the_wheel_above_3_m_s(dafc_runs, road):
    trajectory, _, _, metrics = dafc_runs[road]
    fast = trajectory.vehicle_speed_m_s > LOCK_CHECK_SPEED_M_S
    assert trajectory.slip_ratio[fast].max() < LOCKED_SLIP
    assert metrics.locked_time_s == 0.0


@pytest.mark.parametrize("road", ROADS)
def test_dafc_stops_within_3_percent_of_the_full_state_oracle(dafc_runs, oracle_distance_m,
                                                              road):
    _, _, _, metrics = dafc_runs[road]
    assert abs(metrics.stop_distance_m / oracle_distance_m[road] - 1.0) <= 0.03


@pytest.mark.parametrize("road", ROADS)
def test_dafc_adaptation_stays_inside_its_bound(dafc_runs, road):
    _, recorder, _, _ = dafc_runs[road]
    bound = recorder.controller.law.adaptation_bound
    assert max(recorder.adaptation_norm) <= bound * (1.0 + 1e-12)


@pytest.mark.parametrize("road", ROADS)
def test_dafc_observer_error_converges(dafc_runs, road):
    """|e_tilde1| peaks at brake onset, then decays below 5 % of that peak and below 1e-4 (slip)
    and stays there for the rest of the stop."""
    trajectory, recorder, _, _ = dafc_runs[road]
    observer_error = np.abs(np.asarray(recorder.observer_error))
    time_s = trajectory.time_s[:-1]
    fast = trajectory.vehicle_speed_m_s[:-1] > LOCK_CHECK_SPEED_M_S
    onset_peak = observer_error[time_s < TRANSIENT_S].max()
    settled = observer_error[(time_s >= 2 * TRANSIENT_S) & fast]
    assert settled.max() < 0.05 * onset_peak
    assert settled.max() < 1e-4


@pytest.mark.parametrize("law_factory", [BangBangSlipLaw, PidSlipLaw], ids=["bang_bang", "pid"])
@pytest.mark.parametrize("road", ("dry", "ice"))
def test_baselines_brake_without_locking(law_factory, road, oracle_distance_m):
    """The comparison laws are usable: they stop the car near the oracle without locking."""
    trajectory, _, _, metrics = closed_loop(road, law_factory())
    assert trajectory.stop_reason == "stopped"
    assert metrics.locked_time_s == 0.0
    assert metrics.stop_distance_m / oracle_distance_m[road] <= 1.03


def test_dafc_tracks_better_than_the_baselines_on_dry():
    """The reason the DAFC is the default: on the hardest road (fastest lambda* change, the
    largest pressures) it tracks better than both fixed-slip laws."""
    rms = {}
    for label, law in (("dafc", DafcSlipLaw()), ("pid", PidSlipLaw()),
                       ("bang_bang", BangBangSlipLaw())):
        rms[label] = tracking_rms(*closed_loop("dry", law)[:3])
    assert rms["dafc"] < rms["pid"] < rms["bang_bang"]


def main() -> None:
    """Print the measured numbers of the issue's targets (the tests assert them):
    ``python tests/test_controller_closed_loop.py`` after ``. scripts/env.sh``."""
    print(f"{'law':9s} {'road':5s} {'RMS':>7s} {'stop m':>8s} {'oracle m':>8s} {'ratio':>7s} "
          f"{'max slip':>8s} {'max|theta|':>10s} {'bound':>7s}")
    oracle = {}
    for road in ROADS:
        scenario = load_scenario(road)
        trajectory = simulate(scenario, FullStateSlipTracker(scenario))
        oracle[road] = stop_metrics(trajectory.time_s, trajectory.vehicle_speed_m_s,
                                    trajectory.slip_ratio, trajectory.distance_m).stop_distance_m
    for label, factory in (("dafc", DafcSlipLaw), ("pid", PidSlipLaw),
                           ("bang_bang", BangBangSlipLaw)):
        for road in ROADS:
            law = factory()
            trajectory, recorder, tracked, metrics = closed_loop(road, law)
            fast = trajectory.vehicle_speed_m_s > LOCK_CHECK_SPEED_M_S
            bound = getattr(law, "adaptation_bound", 0.0)
            print(f"{label:9s} {road:5s} {tracking_rms(trajectory, recorder, tracked):7.4f} "
                  f"{metrics.stop_distance_m:8.2f} {oracle[road]:8.2f} "
                  f"{metrics.stop_distance_m / oracle[road]:7.4f} "
                  f"{trajectory.slip_ratio[fast].max():8.3f} {max(recorder.adaptation_norm):10.1f} "
                  f"{bound:7.1f}")


if __name__ == "__main__":
    main()
