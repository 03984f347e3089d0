#!/usr/bin/env python3
"""Scenario sweep: the stack (one-process loop) against the oracle over a grid of roads, initial
speeds and theta jumps (issue 8).

    . scripts/env.sh
    python scripts/bench_sweep.py [--workers 2] [--out bench_results/sweep]
                                  [--set NODE.PARAMETER=VALUE ...] [--limit N] [--no-profile]

The grid (:func:`sweep_scenarios`, 504 scenarios):

* uniform roads: 12 theta log-spaced from 0.425 (dry) to 10 (beyond ice) x v0 10, 15, ..., 40 m/s;
* jumps: every ordered pair of distinct theta in (0.425, 1, 2.5, 5, 10) x a jump at 5, 20 or
  60 m of travelled distance x the same seven v0 (a jump the stop never reaches is a uniform
  road of the first theta, kept so the grid stays regular).

Each scenario runs the graph's cores in one process
(:func:`abs_stack.runs.one_process.run_stack_loop`) and the full-state oracle
(:class:`abs_plant.oracle.FullStateSlipTracker`), in ``--workers`` processes with a tqdm
progress bar, longest stops first.  Writes OUT/results.json (every row), OUT.md (the tables,
beside OUT: bench_results/sweep.md is committed) and figures/<OUT name>_ratio.png beside it
(stop distance / oracle over the grid), and, unless --no-profile, a cProfile of one stack run
that says where a step's time goes.
"""

from __future__ import annotations

import argparse
import cProfile
import itertools
import json
import pstats
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from abs_stack.bench.common import (machine_line, machine_summary, markdown_table, number,
                                    parse_overrides, repository)
from abs_plant.oracle import FullStateSlipTracker
from abs_plant.road import Scenario
from abs_plant.simulation import simulate
from abs_stack.bench.sweep import (INITIAL_SPEEDS_M_S, JUMP_DISTANCES_M, JUMP_THETAS,
                                   UNIFORM_THETAS, run_sweep, sweep_scenarios)
from abs_stack.runs.one_process import run_stack_loop

REPO = repository()
DEFAULT_OUT = REPO / "bench_results" / "sweep"
#: Target of issue 8: the whole sweep within this wall time.
WALL_TARGET_S = 300.0
ORACLE_RATIO_TARGET = 1.03


# --- where a step's time goes ------------------------------------------------------------------
#: Functions of the one-process loop whose cumulative time is reported (file, function).
LOOP_PARTS = {
    "plant (PlantRun.sample + advance)": [("simulation.py", "sample"),
                                          ("simulation.py", "advance")],
    "estimator (ThetaObserver.step)": [("observer.py", "step")],
    "mapping (SlipReferenceStage)": [("slip_reference.py", "on_wheel_state"),
                                     ("slip_reference.py", "on_road_estimate")],
    "controller (BrakeCommandStage)": [("command_stage.py", "on_wheel_state"),
                                       ("command_stage.py", "on_slip_reference")],
}


def profile_loop(scenario: Scenario, user: dict) -> dict:
    """cProfile of one stack run and one oracle run: us per step of each part of the loop."""
    # A first run outside the timings: it loads the compiled sub-step loops, and the first load
    # in a process starts LLVM (about 0.5 s, 0.1 ms per step of this run).
    run_stack_loop(scenario, user)
    profiler = cProfile.Profile()
    profiler.enable()
    run = run_stack_loop(scenario, user)
    profiler.disable()
    steps = run.run_end.steps
    stats = pstats.Stats(profiler).stats
    parts = {}
    for label, functions in LOOP_PARTS.items():
        parts[label] = sum(row[3] for (file, _, name), row in stats.items()
                           if any(file.endswith(f) and name == n for f, n in functions)) / steps
    total = sum(row[2] for row in stats.values()) / steps
    parts["loop and recording"] = total - sum(parts.values())
    timed = time.perf_counter()
    run_stack_loop(scenario, user)
    unprofiled = (time.perf_counter() - timed) / steps
    timed = time.perf_counter()
    oracle = simulate(scenario, FullStateSlipTracker(scenario))
    oracle_per_step = (time.perf_counter() - timed) / oracle.steps
    return {"scenario": scenario.name, "steps": steps, "profiled_s_per_step": parts,
            "profiled_total_s_per_step": total, "stack_s_per_step": unprofiled,
            "oracle_s_per_step": oracle_per_step}


# --- tables and the figure ----------------------------------------------------------------------
def _key(row: dict) -> tuple:
    return row["theta_first"], row["theta_second"], row["jump_m"], row["v0_m_s"]


def _lookup(rows: list[dict], field: str, default=float("nan")):
    """(theta_first, theta_second or None, jump_m or None, v0) -> row[field] (default if the
    grid point was not run, e.g. with --limit)."""
    by_key = {_key(r): r[field] for r in rows}
    return lambda *key: by_key.get(key, default)


def summary_tables(rows: list[dict]) -> list[str]:
    uniform = [r for r in rows if r["theta_second"] is None]
    jumps = [r for r in rows if r["theta_second"] is not None]
    reached = [r for r in jumps if r["jump_reached"]]

    def stats_row(label, subset):
        values = np.array([r["ratio_to_oracle"] for r in subset])
        worst = max(subset, key=lambda r: r["ratio_to_oracle"])
        return [label, len(subset), f"{np.median(values):.3f}", f"{np.percentile(values, 90):.3f}",
                f"{values.max():.3f} ({worst['name']})",
                f"{np.mean(values <= ORACLE_RATIO_TARGET):.0%}",
                sum(r["locked_time_s"] > 0 for r in subset)]

    groups = [("all", rows), ("uniform roads", uniform), ("jumps (all)", jumps),
              ("jumps the stop reaches", reached)]
    groups += [(f"jump {a:g} → {b:g} (reached)",
                [r for r in reached if (r["theta_first"], r["theta_second"]) == (a, b)])
               for a, b in itertools.permutations(JUMP_THETAS, 2)]
    overview = markdown_table(
        ["scenarios", "count", "median ÷ oracle", "90th percentile", "worst", "≤ 1.03",
         "with a locked wheel"],
        [stats_row(label, subset) for label, subset in groups if subset])
    ratio = _lookup(uniform, "ratio_to_oracle")
    grid = markdown_table(
        ["θ \\ v0 (m/s)"] + [f"{v:g}" for v in INITIAL_SPEEDS_M_S],
        [[f"{theta:.3g}"] + [number(ratio(theta, None, None, v), ".3f")
                             for v in INITIAL_SPEEDS_M_S] for theta in UNIFORM_THETAS])
    worst = sorted(rows, key=lambda r: -r["ratio_to_oracle"])[:10]
    worst_table = markdown_table(
        ["scenario", "stop (m)", "oracle (m)", "÷ oracle", "÷ ideal", "locked (s)",
         "θ̂ settling (s)"],
        [[r["name"], f"{r['stop_distance_m']:.2f}", f"{r['oracle_stop_distance_m']:.2f}",
          f"{r['ratio_to_oracle']:.3f}", f"{r['ratio_to_ideal']:.3f}", f"{r['locked_time_s']:.2f}",
          " / ".join(number(s, ".3f") if s is not None else "never"
                     for s in r["theta_hat_settling_s"])] for r in worst])
    return [overview, "Uniform roads, stop distance ÷ oracle:\n\n" + grid,
            "The ten worst scenarios:\n\n" + worst_table]


#: Colour range of the figure: green up to the 1.03 target, red from FIGURE_RATIO_MAX on.
FIGURE_RATIO_MIN, FIGURE_RATIO_MAX = 0.99, 1.20
#: Cells of the jump panels at or above this ratio carry their value.
FIGURE_LABEL_FROM = 1.10


def overrides_label(user: dict) -> str:
    """"shipped defaults" or the overrides as NODE.PARAMETER=VALUE, for the figure's title."""
    if not user:
        return "shipped defaults"
    return ", ".join(f"{node}.{name}={value}" for node, values in user.items()
                     for name, value in values.items())


def draw_figure(rows: list[dict], path: Path, label: str) -> None:
    """Heat maps of stop distance / oracle: uniform roads (theta x v0) and one panel per jump
    distance (theta pair x v0); ``label`` says which parameters (a line of the title)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm

    norm = TwoSlopeNorm(vmin=FIGURE_RATIO_MIN, vcenter=ORACLE_RATIO_TARGET, vmax=FIGURE_RATIO_MAX)
    cmap = plt.get_cmap("RdYlGn_r").copy()
    pairs = list(itertools.permutations(JUMP_THETAS, 2))
    # A narrow empty column leaves room for the theta-pair labels of the first jump panel.
    fig, columns = plt.subplots(1, 2 + len(JUMP_DISTANCES_M), figsize=(16, 7),
                                gridspec_kw={"width_ratios":
                                             [1.0, 0.3] + [1.0] * len(JUMP_DISTANCES_M),
                                             "wspace": 0.1, "left": 0.05, "right": 0.9,
                                             "top": 0.87})
    columns[1].axis("off")
    axes = [columns[0], *columns[2:]]
    ratio, reached_at = _lookup(rows, "ratio_to_oracle"), _lookup(rows, "jump_reached", True)
    uniform = np.array([[ratio(theta, None, None, v) for v in INITIAL_SPEEDS_M_S]
                        for theta in UNIFORM_THETAS])
    image = axes[0].imshow(uniform, cmap=cmap, norm=norm, aspect="auto", origin="lower")
    axes[0].set_yticks(range(len(UNIFORM_THETAS)), [f"{t:.3g}" for t in UNIFORM_THETAS])
    axes[0].set_ylabel("road θ")
    axes[0].set_title("uniform roads")
    for i, row in enumerate(uniform):
        for j, value in enumerate(row):
            if np.isfinite(value):
                axes[0].text(j, i, f"{value:.3f}", ha="center", va="center", fontsize=6.5)
    for k, (ax, jump_m) in enumerate(zip(axes[1:], JUMP_DISTANCES_M)):
        grid = np.array([[ratio(*pair, jump_m, v) for v in INITIAL_SPEEDS_M_S]
                         for pair in pairs])
        reached = np.array([[reached_at(*pair, jump_m, v) for v in INITIAL_SPEEDS_M_S]
                            for pair in pairs], dtype=bool)
        ax.imshow(grid, cmap=cmap, norm=norm, aspect="auto", origin="lower")
        for i, j in zip(*np.nonzero(grid >= FIGURE_LABEL_FROM)):
            ax.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize=6)
        for i, j in zip(*np.nonzero(~reached & ~(grid >= FIGURE_LABEL_FROM))):
            ax.text(j, i, "·", ha="center", va="center", fontsize=10, color="0.35")
        ax.set_yticks(range(len(pairs)), [f"{a:g} → {b:g}" for a, b in pairs] if k == 0 else [],
                      fontsize=7.5)
        if k == 0:
            ax.set_ylabel("road θ before → after the jump")
        ax.set_title(f"θ jump at {jump_m:g} m")
    for ax in axes:
        ax.set_xticks(range(len(INITIAL_SPEEDS_M_S)), [f"{v:g}" for v in INITIAL_SPEEDS_M_S])
        ax.set_xlabel("v0 (m/s)")
    fig.colorbar(image, cax=fig.add_axes([0.92, 0.15, 0.015, 0.7]), extend="both",
                 label=f"stop distance ÷ oracle (target ≤ {ORACLE_RATIO_TARGET}; "
                       f"red from {FIGURE_RATIO_MAX})")
    fig.suptitle(f"Stack (one-process loop) stopping distance ÷ full-state oracle, {len(rows)} "
                 f"scenarios (jump cells: value shown from {FIGURE_LABEL_FROM}, '·' = the stop "
                 f"ends before the jump)\n{label}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=75)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="NODE.PARAMETER=VALUE", help="parameter override (repeatable)")
    parser.add_argument("--limit", type=int, help="only the first N scenarios of the grid")
    parser.add_argument("--no-profile", action="store_true", help="skip the loop profile")
    args = parser.parse_args(argv)
    user = parse_overrides(args.overrides)
    scenarios = sweep_scenarios()[:args.limit]
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    machine = machine_summary()
    started = time.monotonic()
    rows = run_sweep(scenarios, user, args.workers)
    wall = time.monotonic() - started
    steps = sum(r["steps"] + r["oracle_steps"] for r in rows)
    stack_share = sum(r["stack_wall_s"] for r in rows) / sum(r["wall_s"] for r in rows)
    timing = (f"{len(rows)} scenarios in {wall:.0f} s wall with {args.workers} workers "
              f"({'met' if wall < WALL_TARGET_S else 'MISSED'}: target < {WALL_TARGET_S:.0f} s); "
              f"{sum(r['steps'] for r in rows)} stack steps + "
              f"{sum(r['oracle_steps'] for r in rows)} oracle steps, "
              f"{sum(r['wall_s'] for r in rows) / steps * 1e6:.0f} us of worker time per step "
              f"on average; the stack runs take {stack_share:.0%} of the worker time, the "
              f"oracle runs the rest; median {statistics.median(r['wall_s'] for r in rows):.2f} s "
              "per scenario.")
    tables = summary_tables(rows)
    profile = None
    if not args.no_profile:
        # A typical stop: the uniform road nearest to wet at 30 m/s.
        typical = min(scenarios, key=lambda s: (len(s.road), abs(s.initial_speed_m_s - 30.0),
                                                abs(np.log(s.road[0].theta / 1.667))))
        profile = profile_loop(typical, user)
        parts = profile["profiled_s_per_step"]
        tables.append(
            f"Where a step of the one-process loop goes (cProfile of {profile['scenario']}, "
            f"{profile['steps']} steps; unprofiled the stack takes "
            f"{profile['stack_s_per_step'] * 1e6:.0f} us per step and the oracle "
            f"{profile['oracle_s_per_step'] * 1e6:.0f} us):\n\n"
            + markdown_table(["part", "us per step (profiled)", "share"],
                             [[label, f"{value * 1e6:.0f}",
                               f"{value / profile['profiled_total_s_per_step']:.0%}"]
                              for label, value in parts.items()]))
    # Beside the table, where the table's link finds it (bench_results/figures/ is committed).
    figure = out.parent / "figures" / f"{out.name}_ratio.png"
    draw_figure(rows, figure, overrides_label(user))
    results = {"machine": machine, "overrides": user, "wall_s": wall, "workers": args.workers,
               "wall_target_s": WALL_TARGET_S, "rows": rows, "profile": profile}
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    text = (f"Measured {machine_line(machine)}."
            + (f" Overrides: `{json.dumps(user)}`." if user else "") + f" {timing}\n\n"
            + "\n\n".join(tables)
            + f"\n\n![stop distance / oracle over the grid](figures/{figure.name})\n")
    (out.parent / f"{out.name}.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
