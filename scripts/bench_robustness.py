#!/usr/bin/env python3
"""Robustness: the DAFC against the fixed PID and the bang-bang on plants the controller does not
know, and the estimator with a wrong K_b or I inside it (issue 8).

    . scripts/env.sh
    python scripts/bench_robustness.py [--workers 2] [--out bench_results/robustness]
                                       [--scenarios dry,wet] [--set NODE.PARAMETER=VALUE ...]

Part 1, slip laws: on every shipped scenario the graph's cores run in one process with the
controller node's ``controller_type`` dafc, pid or bang_bang, all three tracking the stack's own
reference (estimator -> mapping), on plants that differ from what the controller is told
(R, K_b, I = 0.25 m, 25 N*m/bar, 12.891 kg*m^2, U_max = 2000 bar/s):

* wheel inertia I, brake gain K_b, mass m at x0.5 and x1.5 (the mass with its load,
  F_z = m*g, so the deceleration per unit friction stays; what changes is the tyre torque the
  brake works against);
* omega noise 0.05 rad/s (the scenario's sensor model, seeded);
* a slower actuator: U_max 1000 and 500 bar/s in the plant;
* a combined case: I x1.5, K_b x0.5 (b(v) a third of what the controller assumes), U_max
  1000 bar/s and the omega noise.

The estimator is given the true plant (this part is about the slip law; part 2 is about the
estimator), and each plant's own oracle (full state, true parameters and limits) is the yardstick.

Part 2, estimator: nominal plant and DAFC, the estimator's K_b and I off by +-5 %: theta_hat's
error per road segment (median of (theta_hat - theta)/theta from 0.3 s after entering the
segment while v > 3 m/s, if that leaves at least 0.2 s) and the stop-distance cost against the
nominal stack.

Writes OUT/results.json and OUT.md (the tables, beside OUT: bench_results/robustness.md is
committed) and prints the tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np
from tqdm import tqdm

from abs_plant.road import SensorModel, load_scenario
from abs_plant.simulation import build_plant_run
from abs_stack.bench.common import (machine_line, machine_summary, markdown_table,
                                    parse_overrides, repository, shipped_scenarios_in_order)
from abs_stack.runs.metrics import summarize
from abs_stack.runs.one_process import graph_parameters, oracle_run, run_stack_loop

REPO = repository()
DEFAULT_OUT = REPO / "bench_results" / "robustness"
LAWS = ("dafc", "pid", "bang_bang")
OMEGA_NOISE_RAD_S = 0.05
NOMINAL = {"wheel_inertia_kg_m2": 12.891, "brake_gain_nm_per_bar": 25.0, "mass_kg": 275.0,
           "normal_force_n": 2695.0, "pressure_rate_max_bar_s": 2000.0}
#: Part 1: label -> (plant parameter factors, omega noise rad/s).  "mass_kg" scales F_z too.
PLANT_VARIANTS = {
    "nominal": ({}, 0.0),
    "I x0.5": ({"wheel_inertia_kg_m2": 0.5}, 0.0),
    "I x1.5": ({"wheel_inertia_kg_m2": 1.5}, 0.0),
    "K_b x0.5": ({"brake_gain_nm_per_bar": 0.5}, 0.0),
    "K_b x1.5": ({"brake_gain_nm_per_bar": 1.5}, 0.0),
    "m x0.5": ({"mass_kg": 0.5}, 0.0),
    "m x1.5": ({"mass_kg": 1.5}, 0.0),
    "omega noise 0.05": ({}, OMEGA_NOISE_RAD_S),
    "U_max 1000": ({"pressure_rate_max_bar_s": 0.5}, 0.0),
    "U_max 500": ({"pressure_rate_max_bar_s": 0.25}, 0.0),
    "combined": ({"wheel_inertia_kg_m2": 1.5, "brake_gain_nm_per_bar": 0.5,
                  "pressure_rate_max_bar_s": 0.5}, OMEGA_NOISE_RAD_S),
}
#: Part 2: label -> factors of the estimator's own K_b and I (plant nominal).
ESTIMATOR_VARIANTS = {
    "exact": {},
    "K_b x0.95": {"brake_gain_nm_per_bar": 0.95},
    "K_b x1.05": {"brake_gain_nm_per_bar": 1.05},
    "I x0.95": {"wheel_inertia_kg_m2": 0.95},
    "I x1.05": {"wheel_inertia_kg_m2": 1.05},
}
THETA_ERROR_SKIP_S = 0.3
THETA_ERROR_MIN_JUDGED_S = 0.2
THETA_ERROR_MIN_SPEED_M_S = 3.0


def plant_values(factors: dict) -> dict:
    """Plant parameter values for the factors (the mass carries its load F_z along)."""
    values = {name: NOMINAL[name] * factor for name, factor in factors.items()}
    if "mass_kg" in factors:
        values["normal_force_n"] = NOMINAL["normal_force_n"] * factors["mass_kg"]
    return values


def with_noise(scenario, noise_rad_s: float):
    if noise_rad_s == 0.0:
        return scenario
    return dataclasses.replace(scenario, sensors=SensorModel(omega_noise_std_rad_s=noise_rad_s,
                                                             seed=1))


def merged(user: dict, extra: dict) -> dict:
    result = {node: dict(values) for node, values in user.items()}
    for node, values in extra.items():
        result.setdefault(node, {}).update(values)
    return result


def theta_errors(run) -> list[float | None]:
    """Per road segment: median (theta_hat - theta)/theta, or None (see the module docstring)."""
    truth, estimate = run.plant_state, run.road_estimate
    theta_hat = estimate.theta_hat  # same stamps as plant_state in a one-process run
    starts = np.concatenate(([0], np.flatnonzero(np.diff(truth.theta) != 0.0) + 1))
    ends = np.append(starts[1:], len(truth))
    errors = []
    for start, end in zip(starts, ends):
        index = np.arange(start, end)
        judged = index[(truth.time_s[index] >= truth.time_s[start] + THETA_ERROR_SKIP_S)
                       & (truth.vehicle_speed_m_s[index] > THETA_ERROR_MIN_SPEED_M_S)]
        # A segment left within THETA_ERROR_MIN_JUDGED_S of the skip (dry_to_ice's first 10 m)
        # has no settled estimate to speak of.
        long_enough = judged.size and (truth.time_s[judged[-1]] - truth.time_s[judged[0]]
                                       >= THETA_ERROR_MIN_JUDGED_S)
        errors.append(float(np.median((theta_hat[judged] - truth.theta[judged])
                                      / truth.theta[judged])) if long_enough else None)
    return errors


def job_result(job: tuple) -> dict:
    """One run: ("law", variant, scenario, law, user) or ("estimator", variant, scenario, user)
    or ("oracle", variant, scenario, user)."""
    kind, variant, scenario_name, law, user = job
    started = time.perf_counter()
    if kind == "estimator":
        factors = ESTIMATOR_VARIANTS[variant]
        scenario = load_scenario(scenario_name)
        overrides = merged(user, {"estimator": {name: NOMINAL[name] * f
                                                for name, f in factors.items()}})
    else:
        factors, noise = PLANT_VARIANTS[variant]
        scenario = with_noise(load_scenario(scenario_name), noise)
        plant = plant_values(factors)
        # The estimator knows the true plant; the controller keeps its nominal parameters.
        estimator = {name: value for name, value in plant.items()
                     if name != "pressure_rate_max_bar_s"}
        overrides = merged(user, {"plant": plant, "estimator": estimator,
                                  "controller": {"controller_type": law or "dafc"}})
    if kind == "oracle":
        params = build_plant_run(scenario, graph_parameters(overrides)["plant"]).params
        run = oracle_run(scenario, params)
        theta = None
    else:
        run = run_stack_loop(scenario, overrides)
        theta = theta_errors(run)
    summary = summarize(run, scenario)
    return {"kind": kind, "variant": variant, "scenario": scenario_name, "law": law,
            "stop_distance_m": summary["stop_distance_m"], "stop_time_s": summary["stop_time_s"],
            "end_reason": summary["end_reason"], "locked_time_s": summary["locked_time_s"],
            "slip_rms_error": summary["slip_rms_error"], "theta_errors": theta,
            "wall_s": time.perf_counter() - started}


def law_tables(results: list[dict], scenarios: list[str]) -> list[str]:
    oracle = {(r["variant"], r["scenario"]): r["stop_distance_m"] for r in results
              if r["kind"] == "oracle"}
    law = {(r["variant"], r["scenario"], r["law"]): r for r in results if r["kind"] == "law"}
    ratio_rows, summary_rows = [], []
    for variant in PLANT_VARIANTS:
        wins = {name: 0 for name in LAWS}
        means = {name: [] for name in LAWS}
        for scenario in scenarios:
            cells = []
            for name in LAWS:
                r = law[(variant, scenario, name)]
                ratio = r["stop_distance_m"] / oracle[(variant, scenario)]
                means[name].append(ratio)
                mark = "L" if r["locked_time_s"] > 0 else ("T" if r["end_reason"] != "stopped"
                                                           else "")
                cells.append(f"{ratio:.3f}{mark}")
            best = min(LAWS, key=lambda n: law[(variant, scenario, n)]["stop_distance_m"])
            wins[best] += 1
            cells[LAWS.index(best)] = f"**{cells[LAWS.index(best)]}**"
            ratio_rows.append([variant, scenario, *cells, f"{oracle[(variant, scenario)]:.2f}"])
        summary_rows.append([variant, *(f"{np.mean(means[n]):.3f} / {max(means[n]):.3f}"
                                        for n in LAWS),
                             ", ".join(f"{n} {wins[n]}" for n in LAWS if wins[n])])
    return [
        "Slip laws on mismatched plants: stop distance ÷ that plant's oracle (bold: shortest of "
        "the three; L: a locked wheel above 3 m/s; T: the run hit the time limit):\n\n"
        + markdown_table(["plant", "scenario", "DAFC", "PID", "bang-bang", "oracle (m)"],
                         ratio_rows),
        "Per plant over the scenarios, mean / worst ÷ oracle, and which law stopped shortest:\n\n"
        + markdown_table(["plant", "DAFC", "PID", "bang-bang", "shortest stop (scenarios)"],
                         summary_rows),
    ]


def estimator_table(results: list[dict], scenarios: list[str]) -> str:
    runs = {(r["variant"], r["scenario"]): r for r in results if r["kind"] == "estimator"}
    rows = []
    for variant in ESTIMATOR_VARIANTS:
        for scenario in scenarios:
            r, exact = runs[(variant, scenario)], runs[("exact", scenario)]
            errors = " / ".join("–" if e is None else f"{e:+.1%}" for e in r["theta_errors"])
            rows.append([variant, scenario, errors, f"{r['stop_distance_m']:.2f}",
                         f"{r['stop_distance_m'] / exact['stop_distance_m'] - 1:+.2%}",
                         f"{r['locked_time_s']:.2f}"])
    return ("Estimator with its own K_b or I off (plant nominal, DAFC): θ̂ error per road "
            "segment (median of (θ̂ - θ)/θ from 0.3 s into the segment while v > 3 m/s; – for "
            "a segment left less than 0.2 s after that) and the "
            "stop-distance cost against the exact estimator:\n\n"
            + markdown_table(["estimator", "scenario", "θ̂ error", "stop (m)", "cost",
                              "locked (s)"], rows))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--scenarios", default=",".join(shipped_scenarios_in_order()))
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="NODE.PARAMETER=VALUE", help="parameter override (repeatable)")
    args = parser.parse_args(argv)
    user = parse_overrides(args.overrides)
    scenarios = [name for name in args.scenarios.split(",") if name]
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    machine = machine_summary()
    started = time.monotonic()
    jobs = [("law", v, s, law, user) for v in PLANT_VARIANTS for s in scenarios for law in LAWS]
    jobs += [("oracle", v, s, None, user) for v in PLANT_VARIANTS for s in scenarios]
    jobs += [("estimator", v, s, None, user) for v in ESTIMATOR_VARIANTS for s in scenarios]
    # Long scenarios first (ice and snow stops are 10-20 s), so the pool ends evenly.
    length = {"ice": 0, "dry_to_ice": 1, "snow": 2, "wet": 3}
    jobs.sort(key=lambda job: length.get(job[2], 9))
    with Pool(args.workers) as pool:
        results = list(tqdm(pool.imap_unordered(job_result, jobs), total=len(jobs),
                            desc="robustness", unit="run"))
    wall = time.monotonic() - started
    tables = law_tables(results, scenarios) + [estimator_table(results, scenarios)]
    (out / "results.json").write_text(json.dumps({"machine": machine, "overrides": user,
                                                  "wall_s": wall, "runs": results}, indent=1))
    text = (f"Measured {machine_line(machine)}; {len(results)} runs in {wall:.0f} s."
            + (f" Overrides: `{json.dumps(user)}`." if user else "") + "\n\n"
            + "\n\n".join(tables) + "\n")
    (out.parent / f"{out.name}.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
