"""Field conditions in the one-process loop: a scenario's run against its yardsticks on the same
plant, and the grid of field vehicles (scripts/bench_field.py writes the tables).

Yardsticks (docs/field_conditions.md): the *perfect-knowledge twin* -- the same road, true
vehicle and brake with ideal sensors, the speed sensor on and the ABS told the true constants
through its parameters (:func:`abs_plant.road.perfect_knowledge_twin`,
:func:`abs_plant.road.belief_of_truth`) -- and the full-state *oracle* on the same plant (true
constants, actuator state included).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import replace
from multiprocessing import Pool

from tqdm import tqdm

from abs_plant.road import (AccelerometerModel, BrakeModel, Scenario, belief_of_truth,
                            load_scenario, perfect_knowledge_twin)
from abs_stack.bench.sweep import expected_cost
from abs_stack.runs.metrics import summarize
from abs_stack.runs.one_process import graph_parameters, oracle_run, run_stack_loop
from abs_stack.runs.stops import stop_metrics

#: The ABS nodes whose belief the twin replaces by the truth.
ABS_NODES = ("estimator", "mapping", "controller")
#: The roads of the field family (each a shipped ``<road>_field`` scenario).
FIELD_ROADS = ("dry", "wet", "snow", "ice", "dry_to_ice", "ice_to_dry")
#: Grid axes: true brake gain and mass (with F_z, so F_z/m stays g) as factors of the belief,
#: accelerometer bias m/s^2, brake (lag s, delay s).
BRAKE_GAIN_FACTORS = (0.8, 1.0, 1.2)
MASS_FACTORS = (0.8, 1.0, 1.2)
ACCELEROMETER_BIASES_M_S2 = (-0.2, 0.0, 0.2)
BRAKES = ((0.0, 0.0), (0.010, 0.002), (0.020, 0.005))
#: Belief (Table 1) of the constants the grid varies.
BELIEF_BRAKE_GAIN_NM_PER_BAR, BELIEF_MASS_KG, BELIEF_NORMAL_FORCE_N = 25.0, 275.0, 2695.0


def twin_parameters(twin: Scenario, user: dict | None = None) -> dict:
    """``user`` overrides for the perfect-knowledge twin ``twin``: ``user``, then every true
    constant the ABS nodes declare (:func:`abs_plant.road.belief_of_truth`: the vehicle, and
    the twin's ideal wheel sensor).
    """
    values = graph_parameters(user)
    truth = belief_of_truth(twin, {node: values[node] for node in ABS_NODES})
    merged = {node: dict((user or {}).get(node, {})) for node in ABS_NODES}
    for node, constants in truth.items():
        merged[node].update(constants)
    return {**(user or {}), **merged}


def without_brake_lag(scenario: Scenario) -> Scenario:
    """The same scenario with an ideal brake (no lag, no delay)."""
    return replace(scenario, name=f"{scenario.name}_no_lag", brake=BrakeModel())


def field_grid() -> list[Scenario]:
    """The 486 field vehicles: FIELD_ROADS x BRAKE_GAIN_FACTORS x MASS_FACTORS x
    ACCELEROMETER_BIASES_M_S2 x BRAKES, each the road's ``_field`` scenario with those truths
    (its other sensors as shipped).
    """
    grid = []
    for road, gain, mass, bias, (lag_s, delay_s) in itertools.product(
            FIELD_ROADS, BRAKE_GAIN_FACTORS, MASS_FACTORS, ACCELEROMETER_BIASES_M_S2, BRAKES):
        base = load_scenario(f"{road}_field")
        accelerometer = replace(base.sensors.accelerometer or AccelerometerModel(),
                                bias_m_s2=bias)
        vehicle = {**base.vehicle, "brake_gain_nm_per_bar": gain * BELIEF_BRAKE_GAIN_NM_PER_BAR,
                   "mass_kg": mass * BELIEF_MASS_KG,
                   "normal_force_n": mass * BELIEF_NORMAL_FORCE_N}
        grid.append(replace(
            base, name=f"{road}_kb{gain:g}_m{mass:g}_bias{bias:+g}_lag{lag_s * 1e3:g}ms",
            vehicle=vehicle, brake=BrakeModel(lag_s=lag_s, delay_s=delay_s),
            sensors=replace(base.sensors, accelerometer=accelerometer)))
    return grid


def field_metrics(run, scenario: Scenario) -> dict:
    """What the field tables show of one run (abs_stack.runs.metrics definitions)."""
    summary = summarize(run, scenario)
    return {key: summary[key] for key in (
        "stop_distance_m", "stop_time_s", "locked_time_s", "end_reason", "steps",
        "slip_rms_error", "speed_error_max", "speed_error_rms", "theta_error_max")}


def _twin_of(scenario: Scenario) -> Scenario:
    """The twin of ``scenario`` under a name of its own: grid points that differ only in what
    the twin replaces by ideal sensors (the accelerometer's bias and noise) share it.
    """
    twin = perfect_knowledge_twin(scenario)
    return replace(twin, name="perfect_knowledge_twin")


def _field_job(job: tuple) -> tuple[str, object, dict]:
    """One job of a worker: ``("stack", index, scenario, user, yardsticks)`` -- the stack and,
    with ``yardsticks``, the oracle on the same plant and the stack without the brake's lag --
    or ``("twin", twin, scenario, user)`` -- the perfect-knowledge twin of ``scenario``.
    Returns (kind, index or twin, a JSON row).
    """
    kind, key, scenario, user = job[:4]
    started = time.perf_counter()
    if kind == "twin":
        row = field_metrics(run_stack_loop(key, twin_parameters(key, user)), key)
        row["wall_s"] = time.perf_counter() - started
        return kind, key, row
    row = {"name": scenario.name, "vehicle": dict(scenario.vehicle),
           "brake": {"lag_s": scenario.brake.lag_s, "delay_s": scenario.brake.delay_s},
           "stack": field_metrics(run_stack_loop(scenario, user), scenario)}
    if job[4]:
        oracle = oracle_run(scenario)
        stop = stop_metrics(oracle.plant_state.time_s, oracle.plant_state.vehicle_speed_m_s,
                            oracle.plant_state.slip_ratio, oracle.plant_state.distance_m)
        row["oracle"] = {"stop_distance_m": stop.stop_distance_m,
                         "locked_time_s": stop.locked_time_s}
        no_lag = without_brake_lag(scenario)
        row["stack_no_lag"] = field_metrics(run_stack_loop(no_lag, user), no_lag)
    row["wall_s"] = time.perf_counter() - started
    return kind, key, row


def run_field(scenarios: list[Scenario], user: dict | None = None, workers: int = 2,
              yardsticks: bool = False, progress: bool = True) -> list[dict]:
    """One row per scenario (in their order), in ``workers`` processes, the slippery roads
    first (the longest stops): ``name``, ``vehicle``, ``brake``, ``stack`` and ``twin`` (the
    metrics of :func:`field_metrics`), with ``yardsticks`` also ``oracle`` and
    ``stack_no_lag``, and ``wall_s`` (the stack's runs; a twin shared by several scenarios runs
    once, and its ``wall_s`` is in its own metrics).
    """
    user = user or {}
    twins = [_twin_of(scenario) for scenario in scenarios]
    jobs = [("stack", i, scenario, user, yardsticks) for i, scenario in enumerate(scenarios)]
    first_with_twin = {twin: i for i, twin in reversed(list(enumerate(twins)))}
    jobs += [("twin", twin, scenarios[i], user) for twin, i in first_with_twin.items()]
    jobs.sort(key=lambda job: -expected_cost(job[2]))
    rows: dict[int, dict] = {}
    twin_rows: dict[Scenario, dict] = {}
    with Pool(workers) as pool:
        for kind, key, row in tqdm(pool.imap_unordered(_field_job, jobs), total=len(jobs),
                                   disable=not progress, desc="field", unit="run",
                                   smoothing=0.05):
            (twin_rows if kind == "twin" else rows)[key] = row
    return [{**rows[i], "twin": twin_rows[twins[i]]} for i in range(len(scenarios))]
