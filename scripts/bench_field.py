#!/usr/bin/env python3
"""Field conditions: the stack on vehicles it does not know, sensed the way a car senses them,
against its yardsticks on the same plant (issue 16; docs/field_conditions.md).

    . scripts/env.sh
    python scripts/bench_field.py [--sweep] [--workers 2] [--out OUT]
                                  [--set NODE.PARAMETER=VALUE ...]

Part 1, the shipped ``*_field`` scenarios (the field vehicle of docs/field_conditions.md: K_b 15 %
below the belief, mass +20 % with its load, a 10 ms + 2 ms brake, a 48-tooth wheel sensor,
0.5 bar pressure noise, accelerometer bias 0.1 m/s^2 and noise 0.05 m/s^2, no speed sensor):
each run of the graph's cores in one process against its perfect-knowledge twin and the
full-state oracle on the same plant, and the same run without the brake's lag; the targets of
issue 16 (stop <= 1.01 x twin and <= 1.03 x oracle; while v > 3 m/s no lock, |v_hat - v|/v
<= 4 % at every sample and <= 2.5 % RMS, theta_hat within 10 % from 0.5 s after the onset and
after each road change) are marked per row.

Part 2, with ``--sweep`` instead: the six roads x true brake gain 0.8/1.0/1.2 x mass
0.8/1.0/1.2 x accelerometer bias -0.2/0/+0.2 m/s^2 x brake lag 0/10/20 ms with delays
0/2/5 ms (486 field vehicles, :func:`abs_stack.bench.field.field_grid`), each against its twin:
the distribution of stop / twin, the worst cases, stops completed.

Writes OUT/results.json and OUT.md beside it (OUT: bench_results/field, with --sweep
bench_results/field_sweep; both .md files are committed) and prints the tables;
``--tables-only`` rewrites OUT.md from OUT/results.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from abs_plant.road import field_scenario_names, load_scenario
from abs_stack.bench.common import (machine_line, machine_summary, markdown_table, number,
                                    parse_overrides, repository)
from abs_stack.bench.field import field_grid, run_field

REPO = repository()
DEFAULT_OUT = REPO / "bench_results" / "field"
DEFAULT_SWEEP_OUT = REPO / "bench_results" / "field_sweep"
#: Issue 16's targets.
TWIN_RATIO_TARGET, ORACLE_RATIO_TARGET = 1.01, 1.03
SPEED_ERROR_MAX_TARGET, SPEED_ERROR_RMS_TARGET, THETA_ERROR_TARGET = 0.04, 0.025, 0.10
#: Issue 16: the sweep within this wall time on this machine.
SWEEP_WALL_TARGET_S = 900.0


def _ratio(row: dict, key: str) -> float | None:
    stack, other = row["stack"]["stop_distance_m"], row[key]["stop_distance_m"]
    return None if stack is None or other is None else stack / other


def _mark(value, target) -> str:
    return "" if value is None or value <= target else " ✗"


def shipped_table(rows: list[dict]) -> str:
    header = ["scenario", "stop m", "÷ twin", "÷ oracle", "no lag: ÷ twin", "no lag: locked s",
              "locked s",
              "max |v̂−v|/v", "RMS |v̂−v|/v", "max θ̂ err", "end"]
    lines = []
    for row in rows:
        stack = row["stack"]
        twin_ratio, oracle_ratio = _ratio(row, "twin"), _ratio(row, "oracle")
        no_lag = row["stack_no_lag"]["stop_distance_m"]
        lines.append([
            row["name"], number(stack["stop_distance_m"], ".2f"),
            number(twin_ratio, ".4f") + _mark(twin_ratio, TWIN_RATIO_TARGET),
            number(oracle_ratio, ".4f") + _mark(oracle_ratio, ORACLE_RATIO_TARGET),
            number(None if no_lag is None else no_lag / row["twin"]["stop_distance_m"], ".4f"),
            number(row["stack_no_lag"]["locked_time_s"], ".3f"),
            number(stack["locked_time_s"], ".3f") + _mark(stack["locked_time_s"], 0.0),
            number(stack["speed_error_max"], ".2%")
            + _mark(stack["speed_error_max"], SPEED_ERROR_MAX_TARGET),
            number(stack["speed_error_rms"], ".2%")
            + _mark(stack["speed_error_rms"], SPEED_ERROR_RMS_TARGET),
            number(stack["theta_error_max"], ".1%")
            + _mark(stack["theta_error_max"], THETA_ERROR_TARGET),
            stack["end_reason"]])
    return markdown_table(header, lines)


def sweep_tables(rows: list[dict]) -> str:
    ratios = np.array([_ratio(row, "twin") or np.inf for row in rows])
    completed = sum(row["stack"]["end_reason"] == "stopped" for row in rows)
    locked = sum((row["stack"]["locked_time_s"] or 0.0) > 0.0 for row in rows)
    finite = ratios[np.isfinite(ratios)]
    quantiles = [50, 90, 99, 100]
    summary = markdown_table(
        ["runs", "stopped", "with lock", "stop ÷ twin: mean"] + [f"p{q}" for q in quantiles]
        + ["≤ 1.01"],
        [[len(rows), completed, locked, number(float(finite.mean()) if finite.size else None,
                                                ".4f")]
         + [number(float(np.percentile(finite, q)) if finite.size else None, ".4f")
            for q in quantiles]
         + [int(np.sum(ratios <= TWIN_RATIO_TARGET))]])
    worst = sorted(range(len(rows)), key=lambda i: -ratios[i])[:10]
    worst_table = markdown_table(
        ["worst cases", "stop ÷ twin", "locked s", "max |v̂−v|/v", "max θ̂ err", "end"],
        [[rows[i]["name"], number(float(ratios[i]), ".4f"),
          number(rows[i]["stack"]["locked_time_s"], ".3f"),
          number(rows[i]["stack"]["speed_error_max"], ".2%"),
          number(rows[i]["stack"]["theta_error_max"], ".1%"), rows[i]["stack"]["end_reason"]]
         for i in worst])
    return summary + "\n\n" + worst_table


def report(results: dict) -> str:
    """The Markdown of a results.json (a sweep's, or the shipped scenarios'): its first line says
    when and where it was measured, as every bench_results table.
    """
    machine, workers = results["machine"], results["workers"]
    if "sweep" in results:
        sweep, wall = results["sweep"], results["sweep_wall_s"]
        return (f"Measured {machine_line(machine)}: {len(sweep)} vehicles in {wall:.0f} s with "
                f"{workers} workers (target ≤ {SWEEP_WALL_TARGET_S:.0f} s).\n\n"
                "# Field conditions: the sweep over the field family "
                "(scripts/bench_field.py --sweep)\n\n"
                "Roads dry, wet, snow, ice, dry_to_ice, ice_to_dry (the shipped `*_field` "
                "scenarios' sensors) × true K_b 0.8/1.0/1.2 × mass 0.8/1.0/1.2 (F_z with it) × "
                "accelerometer bias −0.2/0/+0.2 m/s² × brake lag 0/10/20 ms with delays 0/2/5 ms; "
                "the belief is Table 1; each against its perfect-knowledge twin (ideal sensors, "
                "so the three bias levels of a vehicle share one, which runs once).\n\n"
                + sweep_tables(sweep) + "\n")
    return (f"Measured {machine_line(machine)} ({results['shipped_wall_s']:.0f} s).\n\n"
            "# Field conditions: the shipped field scenarios (scripts/bench_field.py)\n\n"
            "Targets (issue 16): stop ≤ 1.01 × the perfect-knowledge twin and ≤ 1.03 × the "
            "oracle on the same plant; while v > 3 m/s no lock, |v̂ − v|/v ≤ 4 % at every "
            "sample and ≤ 2.5 % RMS, θ̂ within 10 % from 0.5 s after the onset and after "
            "each road change. ✗ marks a miss. *no lag*: the same run with an ideal brake "
            "(its stop against the twin, which keeps the lag, and its locked time).\n\n"
            + shipped_table(results["shipped"]) + "\n")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None,
                        help="default bench_results/field (--sweep: bench_results/field_sweep)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="NODE.PARAMETER=VALUE")
    parser.add_argument("--sweep", action="store_true",
                        help="the 486-vehicle sweep instead of the shipped scenarios")
    parser.add_argument("--tables-only", action="store_true",
                        help="rewrite OUT.md from OUT/results.json without running anything")
    args = parser.parse_args(argv)
    out = args.out or (DEFAULT_SWEEP_OUT if args.sweep else DEFAULT_OUT)
    if args.tables_only:
        results = json.loads((out / "results.json").read_text())
    else:
        try:
            user = parse_overrides(args.overrides)
        except ValueError as error:
            parser.error(str(error))
        results = {"machine": machine_summary(), "overrides": user, "workers": args.workers}
        started = time.perf_counter()
        if args.sweep:
            results["sweep"] = run_field(field_grid(), user, workers=args.workers)
            results["sweep_wall_s"] = time.perf_counter() - started
        else:
            results["shipped"] = run_field(
                [load_scenario(name) for name in field_scenario_names()], user,
                workers=args.workers, yardsticks=True)
            results["shipped_wall_s"] = time.perf_counter() - started
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    text = report(results)
    (out.parent / f"{out.name}.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
