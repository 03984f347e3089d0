"""The scenario sweep's grid and its rows: the stack (one-process loop) against the oracle over
roads, initial speeds and theta jumps (scripts/bench_sweep.py writes the tables).
"""

from __future__ import annotations

import itertools
import time
from multiprocessing import Pool

import numpy as np
from tqdm import tqdm

from abs_plant.oracle import FullStateSlipTracker
from abs_plant.road import RoadSegment, Scenario
from abs_plant.simulation import simulate
from abs_stack.runs.metrics import summarize
from abs_stack.runs.one_process import run_stack_loop
from abs_stack.runs.stops import stop_metrics

UNIFORM_THETAS = tuple(float(x) for x in np.geomspace(0.425, 10.0, 12))
JUMP_THETAS = (0.425, 1.0, 2.5, 5.0, 10.0)
JUMP_DISTANCES_M = (5.0, 20.0, 60.0)
INITIAL_SPEEDS_M_S = (10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)


def sweep_scenarios() -> list[Scenario]:
    """The grid of the module docstring, uniform roads first."""
    scenarios = [Scenario(name=f"theta{theta:.3g}_v{v0:g}", road=(RoadSegment(0.0, theta),),
                          initial_speed_m_s=v0)
                 for theta in UNIFORM_THETAS for v0 in INITIAL_SPEEDS_M_S]
    for (first, second), jump_m, v0 in itertools.product(
            itertools.permutations(JUMP_THETAS, 2), JUMP_DISTANCES_M, INITIAL_SPEEDS_M_S):
        scenarios.append(Scenario(name=f"theta{first:g}to{second:g}_at{jump_m:g}m_v{v0:g}",
                                  road=(RoadSegment(0.0, first), RoadSegment(jump_m, second)),
                                  initial_speed_m_s=v0))
    return scenarios


def sweep_row(job: tuple[int, Scenario, dict]) -> tuple[int, dict]:
    """One scenario: the stack and the oracle (a worker's job); its index and a JSON-ready row."""
    index, scenario, user = job
    started = time.perf_counter()
    stack = summarize(run_stack_loop(scenario, user), scenario)
    stack_wall = time.perf_counter() - started
    # Only the oracle's stop is needed: straight from its trajectory (summarize would also
    # compute the closed-form ideal again, ~60 ms a call).
    oracle = simulate(scenario, FullStateSlipTracker(scenario))
    oracle_stop = stop_metrics(oracle.time_s, oracle.vehicle_speed_m_s, oracle.slip_ratio,
                               oracle.distance_m)
    road = scenario.road
    return index, {
        "name": scenario.name, "v0_m_s": scenario.initial_speed_m_s,
        "theta_first": road[0].theta, "theta_second": road[-1].theta if len(road) > 1 else None,
        "jump_m": road[1].from_x_m if len(road) > 1 else None,
        "jump_reached": len(stack["road_segments"]) > 1,
        "stop_distance_m": stack["stop_distance_m"], "stop_time_s": stack["stop_time_s"],
        "oracle_stop_distance_m": oracle_stop.stop_distance_m,
        "ideal_stop_distance_m": stack["ideal_stop_distance_m"],
        "ratio_to_oracle": stack["stop_distance_m"] / oracle_stop.stop_distance_m,
        "ratio_to_ideal": stack["stop_distance_m"] / stack["ideal_stop_distance_m"],
        "locked_time_s": stack["locked_time_s"], "slip_rms_error": stack["slip_rms_error"],
        "theta_hat_settling_s": stack["theta_hat_settling_s"], "end_reason": stack["end_reason"],
        "steps": stack["steps"], "oracle_steps": oracle.steps,
        "stack_wall_s": stack_wall, "wall_s": time.perf_counter() - started,
    }


def expected_cost(scenario: Scenario) -> float:
    """A rough stop time for ordering the jobs: v0 over a friction that falls with the most
    slippery theta of the road (mu* ~ theta^-0.85 on the shipped roads).
    """
    return scenario.initial_speed_m_s * max(segment.theta for segment in scenario.road) ** 0.85


def run_sweep(scenarios: list[Scenario], user: dict | None = None, workers: int = 2,
              progress: bool = True) -> list[dict]:
    """Rows of :func:`sweep_row` for ``scenarios`` (in their order), computed in ``workers``
    processes, the longest stops first.
    """
    order = sorted(range(len(scenarios)), key=lambda i: -expected_cost(scenarios[i]))
    jobs = [(i, scenarios[i], user or {}) for i in order]
    rows: dict[int, dict] = {}
    with Pool(workers) as pool:
        for index, row in tqdm(pool.imap_unordered(sweep_row, jobs), total=len(jobs),
                               disable=not progress, desc="sweep", unit="scenario",
                               smoothing=0.05):
            rows[index] = row
    return [rows[i] for i in range(len(scenarios))]
