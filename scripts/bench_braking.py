#!/usr/bin/env python3
"""Braking benchmark: every shipped scenario, the full graph against the physical limit and the
baselines an engineer would use instead (issue 8).

    . scripts/env.sh
    python scripts/bench_braking.py [--scenarios dry,wet] [--out bench_results/braking]
                                    [--set NODE.PARAMETER=VALUE ...] [--workers 2]

For each scenario, on the same plant:

* ``graph``: the four-node graph, ``scripts/run_stack.sh`` in a subprocess (its own --out
  folder under OUT/graph/, on a leased ROS_DOMAIN_ID unless one is set);
* ``one_process``: the same cores in one process (:mod:`abs_stack.runs.one_process`);
* ``locked``: full brake rate from t = 0 (a wheel without ABS);
* ``bang_bang_0.2``: the bang-bang law of abs_controller.baselines (MathWorks sldemo_absbrake
  style, +-U_max by the sign of the slip error, the package's 0.002 hysteresis) on a fixed slip
  reference 0.2, behind the controller node's own guard and pairing stage;
* ``pid_0.2``: the fixed-gain PID of abs_controller.baselines on a fixed 0.2 (same stage):
  the "fixed-lambda 0.2 tracking" baseline;
* ``full_state_0.2``: the full-state tracker of abs_plant.oracle on a constant 0.2 (what
  perfect tracking of 0.2 would give; oracle class, not a target baseline);
* ``oracle``: the full-state tracker of the true lambda*(theta, v) under the actuator limits;
* ``ideal``: the closed-form stop at mu*(theta, v) everywhere (abs_stack.runs.stops.ideal_stop).

Metrics are abs_stack.runs.metrics's (for the graph: its summary.json); the graph's plant_state is
compared with the one-process loop's sample by sample.  ``--set`` applies parameter overrides to
the graph (as a --ros-args-file) and to the one-process loop, e.g.
``--set estimator.valid_excited_time_s=0.05`` to measure a proposed default.

Writes OUT/results.json and OUT.md (the tables, beside OUT: bench_results/braking.md is
committed) and prints the tables.  A measurement, not a test:
no assertion on the targets, which are reported as met or missed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from multiprocessing import Pool
from pathlib import Path

from abs_plant.oracle import constant_pressure_rate
from abs_plant.road import load_scenario
from abs_plant.simulation import build_plant_run, simulate
from abs_stack.bag_reader import read_run
from abs_stack.bench.common import (DomainScope, machine_line, machine_summary, markdown_table,
                                    number, parse_overrides, repository, run_graph,
                                    shipped_scenarios_in_order)
from abs_stack.runs.metrics import summarize
from abs_stack.runs.one_process import (compare_runs, graph_parameters, oracle_run,
                                        run_stack_loop, trajectory_run)
from abs_stack.summary import summary_json

REPO = repository()
DEFAULT_OUT = REPO / "bench_results" / "braking"
FIXED_SLIP = 0.2
#: Targets of issue 8.
ORACLE_RATIO_TARGET = 1.03
AGREEMENT_TARGET = 1e-3
#: Baselines the stack must beat (the oracle class -- full state -- is not among them).
TARGET_BASELINES = ("locked", "bang_bang_0.2", "pid_0.2")
METHODS = ("graph", "one_process", "locked", "bang_bang_0.2", "pid_0.2", "full_state_0.2",
           "oracle", "ideal")


# --- one-process methods --------------------------------------------------------------------------
def _with(user: dict, node: str, **values) -> dict:
    merged = {key: dict(section) for key, section in user.items()}
    merged.setdefault(node, {}).update(values)
    return merged


def one_process_method(job: tuple[str, str, dict]):
    """(scenario name, method, overrides) -> (scenario, method, summary, RunData or None)."""
    scenario_name, method, user = job
    scenario = load_scenario(scenario_name)
    plant = build_plant_run(scenario, graph_parameters(user)["plant"])
    params = plant.params
    started = time.perf_counter()
    keep = None
    if method == "one_process":
        run = keep = run_stack_loop(scenario, user)
    elif method == "locked":
        trajectory = simulate(scenario, constant_pressure_rate(params.pressure_rate_max_bar_s),
                              params, period_s=plant.period_s)
        run = trajectory_run(trajectory, plant.period_ns)
    elif method in ("bang_bang_0.2", "pid_0.2"):
        law = method.rsplit("_", 1)[0]
        run = run_stack_loop(scenario, _with(user, "controller", controller_type=law),
                             fixed_slip_ratio=FIXED_SLIP)
    elif method == "full_state_0.2":
        run = oracle_run(scenario, params, constant_slip_ratio=FIXED_SLIP,
                         period_ns=plant.period_ns)
    elif method == "oracle":
        run = oracle_run(scenario, params, period_ns=plant.period_ns)
    else:
        raise ValueError(method)
    wall = time.perf_counter() - started
    summary = json.loads(summary_json(summarize(run, scenario, wall, params)))
    return scenario_name, method, summary, keep


# --- tables ---------------------------------------------------------------------------------------
def result_rows(summaries: dict) -> dict:
    """{scenario: {method: row}} with the ratios filled in."""
    rows = {}
    for scenario, by_method in summaries.items():
        oracle = by_method["oracle"]["stop_distance_m"]
        any_summary = by_method["oracle"]
        rows[scenario] = {}
        for method in METHODS:
            if method == "ideal":
                distance, stop_time = (any_summary["ideal_stop_distance_m"],
                                       any_summary["ideal_stop_time_s"])
                s = {}
            elif method in by_method:
                s = by_method[method]
                distance, stop_time = s["stop_distance_m"], s["stop_time_s"]
            else:
                continue
            rows[scenario][method] = {
                "stop_distance_m": distance, "stop_time_s": stop_time,
                "ratio_to_oracle": distance / oracle,
                "ratio_to_ideal": distance / any_summary["ideal_stop_distance_m"],
                "slip_rms_error": s.get("slip_rms_error"),
                "theta_hat_settling_s": s.get("theta_hat_settling_s"),
                "locked_time_s": s.get("locked_time_s"),
                "end_reason": s.get("end_reason"),
            }
    return rows


def settling_text(values) -> str:
    if not values or all(v is None for v in values):
        return "–"
    return " / ".join(number(v, ".3f") if v is not None else "never" for v in values)


def braking_table(rows: dict) -> str:
    header = ["scenario", "method", "stop distance (m)", "stop time (s)", "÷ oracle", "÷ ideal",
              "slip RMS error", "θ̂ settling (s)", "locked (s)"]
    body = []
    for scenario, by_method in rows.items():
        for method, row in by_method.items():
            body.append([scenario, method, number(row["stop_distance_m"], ".2f"),
                         number(row["stop_time_s"], ".3f"), number(row["ratio_to_oracle"], ".3f"),
                         number(row["ratio_to_ideal"], ".3f"), number(row["slip_rms_error"], ".4f"),
                         settling_text(row["theta_hat_settling_s"]),
                         number(row["locked_time_s"], ".2f")])
    return markdown_table(header, body)


def agreement_table(agreement: dict) -> str:
    header = ["scenario", "graph (m)", "one process (m)", "relative difference",
              "largest relative difference over every recorded field", "bit-identical"]
    body = [[scenario, number(a["graph_m"], ".4f"), number(a["one_process_m"], ".4f"),
             number(a["stop_distance_relative_difference"], ".1e"),
             f"{number(a['largest_field_difference'], '.1e')} ({a['largest_field']})",
             "yes" if a["identical"] else "no"] for scenario, a in agreement.items()]
    return markdown_table(header, body)


def targets(rows: dict, agreement: dict) -> dict:
    result = {}
    for scenario, by_method in rows.items():
        stack = by_method.get("graph") or by_method["one_process"]
        best_baseline = min(TARGET_BASELINES, key=lambda m: by_method[m]["stop_distance_m"])
        result[scenario] = {
            "ratio_to_oracle": stack["ratio_to_oracle"],
            "oracle_target_met": stack["ratio_to_oracle"] <= ORACLE_RATIO_TARGET,
            "best_baseline": best_baseline,
            "best_baseline_m": by_method[best_baseline]["stop_distance_m"],
            "beats_every_baseline": (stack["stop_distance_m"]
                                     < by_method[best_baseline]["stop_distance_m"]),
            "agreement_met": (agreement[scenario]["stop_distance_relative_difference"]
                              <= AGREEMENT_TARGET) if scenario in agreement else None,
        }
    return result


def targets_table(result: dict, measured_by: str) -> str:
    header = ["scenario", f"{measured_by} ÷ oracle (≤ {ORACLE_RATIO_TARGET})",
              "best baseline (m)", "beats every baseline", "graph = one process (≤ 0.1 %)"]
    body = [[scenario,
             f"{t['ratio_to_oracle']:.3f} {'met' if t['oracle_target_met'] else 'MISSED'}",
             f"{t['best_baseline']} {t['best_baseline_m']:.2f}",
             "yes" if t["beats_every_baseline"] else "NO",
             "–" if t["agreement_met"] is None else ("met" if t["agreement_met"] else "MISSED")]
            for scenario, t in result.items()]
    return markdown_table(header, body)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default=",".join(shipped_scenarios_in_order()),
                        help="comma-separated shipped scenarios (default: all)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="results folder")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="NODE.PARAMETER=VALUE", help="parameter override (repeatable)")
    parser.add_argument("--workers", type=int, default=2, help="processes for the one-process runs")
    parser.add_argument("--no-graph", action="store_true",
                        help="skip the run_stack.sh runs (one-process loop and baselines only)")
    args = parser.parse_args(argv)
    scenarios = [name for name in args.scenarios.split(",") if name]
    user = parse_overrides(args.overrides)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    machine = machine_summary()
    started = time.monotonic()

    graph_summaries, graph_runs = {}, {}
    if not args.no_graph:
        with DomainScope() as domain:
            for name in scenarios:
                print(f"graph: {name} (ROS_DOMAIN_ID {domain}) ...", flush=True)
                graph_summaries[name] = run_graph(name, out / "graph" / name, user)
                graph_runs[name] = read_run(out / "graph" / name / "bag")

    jobs = [(name, method, user) for name in scenarios for method in METHODS
            if method not in ("graph", "ideal")]
    # Longest runs first, so the pool does not end on one long run.
    jobs.sort(key=lambda job: -graph_summaries.get(job[0], {}).get("steps", 0))
    summaries = {name: {} for name in scenarios}
    for name in scenarios:
        if name in graph_summaries:
            summaries[name]["graph"] = graph_summaries[name]
    agreement = {}
    with Pool(args.workers) as pool:
        for name, method, summary, run in pool.imap_unordered(one_process_method, jobs):
            summaries[name][method] = summary
            print(f"  {name} {method}: {summary['stop_distance_m']:.2f} m "
                  f"({summary['wall_s']:.1f} s)", flush=True)
            if run is not None and name in graph_runs:
                comparison = compare_runs(graph_runs[name], run)
                largest = max(comparison["max_relative_difference"].items(), key=lambda kv: kv[1])
                graph_m = graph_summaries[name]["stop_distance_m"]
                agreement[name] = {
                    "graph_m": graph_m, "one_process_m": summary["stop_distance_m"],
                    "stop_distance_relative_difference":
                        abs(summary["stop_distance_m"] - graph_m) / graph_m,
                    "largest_field": largest[0], "largest_field_difference": largest[1],
                    "identical": comparison["identical"], "comparison": comparison}
    agreement = {name: agreement[name] for name in scenarios if name in agreement}
    rows = result_rows(summaries)
    met = targets(rows, agreement)
    measured_by = "graph" if graph_summaries else "one process"
    tables = {"braking": braking_table(rows), "targets": targets_table(met, measured_by)}
    if agreement:
        tables["agreement"] = agreement_table(agreement)
    wall = time.monotonic() - started
    results = {"machine": machine, "overrides": user, "wall_s": wall, "rows": rows,
               "targets": met, "agreement": agreement, "summaries": summaries,
               "fixed_slip_ratio": FIXED_SLIP}
    (out / "results.json").write_text(summary_json(results))
    text = (f"Measured {machine_line(machine)}; {wall:.0f} s in all."
            + (f" Overrides: `{json.dumps(user)}`." if user else "") + "\n\n"
            + "\n\n".join(tables.values()) + "\n")
    (out.parent / f"{out.name}.md").write_text(text)
    print(text)
    print(f"results: {out / 'results.json'}, {out.parent / (out.name + '.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
