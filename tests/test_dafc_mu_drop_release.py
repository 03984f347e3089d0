"""The self-tuning DAFC after a mu drop behind a slow brake, in the one-process loop
(docs/controller_self_tuning.md, the release).

A light wheel (I x0.1, K_b x0.5 of what the controller is told) behind a 20 ms + 5 ms brake runs
from dry onto ice: the release empties the caliper, and the wheel spins back from a deep
excursion.  Until its slip is back inside the law's rule grid (within 0.1 of lambda_d) the
brake must stay empty: pressure put in then only slows the spin-up (the law used to re-apply
about 6 bar at a slip 0.2 above lambda_d).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from abs_plant.road import BrakeModel, load_scenario
from abs_stack.runs.one_process import run_stack_loop

pytestmark = pytest.mark.slow

INERTIA_KG_M2, BRAKE_GAIN_NM_PER_BAR = 0.1 * 12.891, 0.5 * 25.0
JUMP_M = 10.0            # dry_to_ice: ice from 10 m
RULE_GRID_EDGE = 0.1     # DafcGains' outermost slip-error centre
EMPTY_BAR = 1.0


@pytest.fixture(scope="module")
def run():
    scenario = dataclasses.replace(
        load_scenario("dry_to_ice"), name="dry_to_ice_light_wheel_slow_brake",
        vehicle={"wheel_inertia_kg_m2": INERTIA_KG_M2,
                 "brake_gain_nm_per_bar": BRAKE_GAIN_NM_PER_BAR},
        brake=BrakeModel(lag_s=0.020, delay_s=0.005))
    truth = {"wheel_inertia_kg_m2": INERTIA_KG_M2, "brake_gain_nm_per_bar": BRAKE_GAIN_NM_PER_BAR}
    return run_stack_loop(scenario, {"estimator": truth, "controller": {"controller_type": "dafc"}})


def test_the_stop_completes_without_a_lock(run):
    truth = run.plant_state
    assert run.run_end.reason == "stopped"
    assert not np.any((truth.slip_ratio > 0.99) & (truth.vehicle_speed_m_s > 3.0))


def test_the_brake_stays_empty_while_the_wheel_spins_back_to_the_rule_grid(run):
    truth, reference = run.plant_state, run.slip_reference
    excess = truth.slip_ratio - reference.slip_ratio
    after_jump = np.flatnonzero(truth.distance_m >= JUMP_M)[0]
    deepest = after_jump + int(np.argmax(excess[after_jump:after_jump + 1000]))
    assert excess[deepest] > 0.5          # the excursion this test is about
    back = deepest + np.flatnonzero(excess[deepest:] <= RULE_GRID_EDGE)[0]
    emptied = deepest + np.flatnonzero(truth.brake_pressure_bar[deepest:] <= 0.0)[0]
    assert emptied < back
    assert truth.brake_pressure_bar[emptied:back].max() <= EMPTY_BAR
