#!/usr/bin/env python3
"""Graph speed: steps/s of run_stack.sh against the bare four-process rclpy ring, measured in
the same invocation, and where a step's time goes (issue 8).

    . scripts/env.sh
    python scripts/bench_graph_speed.py [--scenario wet] [--repeats 3] [--laps 3000]
                                        [--out bench_results/graph_speed] [--no-profile]

1. Speed: ``repeats`` times, under each policy of ``POLICIES`` in turn (run_stack's defaults:
   the four nodes under SCHED_FIFO 10 and idle CPUs kept awake; ``--realtime-priority off``;
   ``--cpu-wakeup-latency-us off``), the ring (``python -m abs_stack.ring --hops 4``, the
   transport's limit: the same four hops as one lockstep step's critical path, no work, the same
   policy options) with typed messages and with raw bytes (``--raw``, the graph's own I/O style),
   and one ``run_stack.sh SCENARIO`` (steps/s = the plant's stepping wall time); medians, the
   ratios and the targets of issues 7 and 8.
2. CPU per step: the graph's processes (run_stack's own process set, parameter file and
   supervision, :mod:`abs_stack.run_stack`) each started under a small wrapper that records its
   CPU time (``os.wait4``), once on a short run (``time_limit_s`` 0.2 s) and once on the full
   one; (CPU_full - CPU_short) / (steps_full - steps_short) is each node's CPU per step without
   its start-up.
3. Profile: the same full run with every process under ``cProfile`` timed by CPU time
   (``time.process_time``: waiting for a message costs nothing, the DDS threads' CPU lands mostly
   in the executor's spin call).  Per process: the top functions by own CPU time, and the split
   of the step-related CPU (the spin call plus the node's callbacks) into the ROS-free core, the
   rest of the callbacks (CDR codec, checks: the shell), publish (DDS write of the bytes) and
   the executor (take, deserialisation, dispatch), scaled to the measured CPU per step.  The
   profiler slows Python code more than C code, so the Python parts come out somewhat high.

The wrapped runs use run_stack's defaults (SCHED_FIFO for the nodes, the wake-up latency
request).  The wrapper is this script
in ``--wrap`` mode, the profiled child in ``--profiled`` mode (no ROS parameter of the nodes
changes).  All
runs use one leased ROS_DOMAIN_ID (unless ROS_DOMAIN_ID is set).  Writes OUT/results.json,
OUT.md (the tables, beside OUT: bench_results/graph_speed.md is committed),
OUT/profile/<node>.prof and prints the tables.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import re
import runpy
import shutil
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

from abs_stack.bench.common import repository

REPO = repository()

DEFAULT_OUT = REPO / "bench_results" / "graph_speed"
#: Target of issue 8: graph steps/s >= this times the ring's laps/s.
RING_RATIO_TARGET = 0.6
#: Target of issue 7: graph steps/s on this machine.
STEPS_PER_S_TARGET = 1000
#: The policies measured: options given to run_stack.sh and to the ring alike.  The first is
#: run_stack's defaults, which the wrapped (CPU, profile) runs use too.
POLICIES = {
    "defaults": (),
    "normal_priority": ("--realtime-priority", "off"),
    "no_latency_request": ("--cpu-wakeup-latency-us", "off"),
}
DEFAULT_POLICY = "defaults"
POLICY_LABELS = {
    "defaults": "run_stack's defaults (nodes at SCHED_FIFO 10, wake-up latency request 0 us)",
    "normal_priority": "normal scheduling policy (--realtime-priority off)",
    "no_latency_request": "no wake-up latency request (--cpu-wakeup-latency-us off)"}


def _verdict(value: float, target: float) -> str:
    return "met" if value >= target else "MISSED"
SHORT_RUN_S = 0.2
TOP_FUNCTIONS = 6
#: Per process: the callbacks its executor calls each step, and the ROS-free core they call,
#: as (file name, function name).
CALLBACKS = {
    "plant": [("plant_node.py", "on_command"), ("plant_node.py", "check_progress")],
    "estimator": [("estimator_node.py", "on_wheel_state")],
    "mapping": [("mapping_node.py", "on_wheel_state"), ("mapping_node.py", "on_road_estimate")],
    "controller": [("controller_node.py", name)
                   for name in ("on_wheel_state", "on_slip_reference", "on_wait_timer")],
    "recorder": [("recorder.py", "on_message")],
}
CORES = {
    "plant": [("simulation.py", "sample"), ("simulation.py", "advance")],
    "estimator": [("observer.py", "step")],
    "mapping": [("slip_reference.py", "on_wheel_state"), ("slip_reference.py", "on_road_estimate")],
    "controller": [("command_stage.py", name)
                   for name in ("on_wheel_state", "on_slip_reference", "on_wait_timer")],
    "recorder": [],
}
#: rclpy's publish of a message object, and of serialised bytes (what the graph's nodes use).
PUBLISH = ("<built-in method rclpy._rclpy_pybind11.publish>",
           "<built-in method rclpy._rclpy_pybind11.publish_raw>")
SPIN = ("<built-in method rclpy._rclpy_pybind11.spin_until_future_complete>",)


# --- wrapper mode: one node process, its CPU time recorded ----------------------------------------
def wrap(cpu_file: Path, profile_file: Path | None, command: list[str]) -> int:
    """Run ``command`` (optionally under cProfile), write its rusage to ``cpu_file``, return its
    exit code.  Signals for the process group reach the child directly; the wrapper ignores
    them and waits, so the child ends the way it would without the wrapper."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    if profile_file is not None:
        command = [sys.executable, str(Path(__file__).resolve()), "--profiled", str(profile_file),
                   "--", *command]

    def default_signals():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)

    child = subprocess.Popen(command, preexec_fn=default_signals)
    _, status, usage = os.wait4(child.pid, 0)
    cpu_file.write_text(json.dumps({"user_s": usage.ru_utime, "system_s": usage.ru_stime,
                                    "max_rss_kb": usage.ru_maxrss}))
    return os.waitstatus_to_exitcode(status)


def run_profiled(profile_file: Path, command: list[str]) -> int:
    """Run ``command`` -- a console script, or ``python -m MODULE`` -- in this process under
    cProfile with a CPU-time timer; write the stats to ``profile_file``; its exit code."""
    profiler = cProfile.Profile(time.process_time)
    module = command[2] if command[:2] == [sys.executable, "-m"] else None
    sys.argv = [module, *command[3:]] if module else list(command)

    def run():
        if module:
            runpy.run_module(module, run_name="__main__", alter_sys=True)
        else:
            runpy.run_path(command[0], run_name="__main__")

    code = 0
    profiler.enable()
    try:
        run()
    except SystemExit as exit_:
        code = exit_.code if isinstance(exit_.code, int) else (0 if exit_.code is None else 1)
    finally:
        profiler.disable()
        profiler.dump_stats(str(profile_file))
    return code


# --- the measurements -----------------------------------------------------------------------------
def ring_laps_per_s(laps: int, options: tuple[str, ...], raw: bool = False) -> float:
    """laps/s of one ring run with the policy ``options`` (a value of POLICIES)."""
    command = [sys.executable, "-m", "abs_stack.ring", "--hops", "4", "--laps", str(laps),
               *options] + (["--raw"] if raw else [])
    result = subprocess.run(command, capture_output=True, text=True, cwd=REPO / "scripts",
                            check=True)
    return float(re.search(r"([0-9.]+) laps/s", result.stdout).group(1))


def wrapped_graph_run(scenario_name: str, out: Path, user: dict, profile: bool) -> dict:
    """One run of run_stack's process set with every process wrapped (see the module docstring).

    Returns {"steps", "stepping_wall_s", "cpu_s": {node: user+system s}}."""
    import yaml

    from abs_plant.road import load_scenario, shipped_scenario_text
    from abs_stack import run_stack
    from abs_stack.parameter_file import RUN_FILES, run_parameters
    from abs_stack.cpu_latency import DEFAULT_MAX_LATENCY_US, cpu_wakeup_latency
    from abs_stack.bag_reader import read_run
    from abs_stack.processes import clean_shared_memory

    scenario = load_scenario(scenario_name)
    out = run_stack.prepare_out_dir(out, scenario.name)
    scenario_file = out / "scenario.yaml"
    scenario_file.write_text(shipped_scenario_text(scenario.name))
    params_file = out / "params.yaml"
    params_file.write_text(yaml.safe_dump(run_parameters(scenario_file, user, out),
                                          sort_keys=False))
    processes = run_stack.node_processes(out, params_file)
    (out / "profile").mkdir(exist_ok=True)
    for process in processes:
        wrapper = [sys.executable, str(Path(__file__).resolve()), "--wrap",
                   str(out / "profile" / f"{process.name}.cpu.json")]
        if profile:
            wrapper += ["--profile", str(out / "profile" / f"{process.name}.prof")]
        process.argv = wrapper + ["--", *process.argv]
    try:
        with cpu_wakeup_latency(DEFAULT_MAX_LATENCY_US):  # run_stack's default
            result = run_stack.supervise(processes)
    finally:
        clean_shared_memory()
    if result.failure:
        raise RuntimeError(f"wrapped graph run failed: {result.failure} (logs in {out / 'logs'})")
    run = read_run(out / "bag")
    cpu = {}
    for process in processes:
        usage = json.loads((out / "profile" / f"{process.name}.cpu.json").read_text())
        cpu[process.name] = usage["user_s"] + usage["system_s"]
    return {"steps": run.run_end.steps,
            "stepping_wall_s": run_stack.stepping_wall_time(
                out / RUN_FILES["plant", "timing_file"]),
            "cpu_s": cpu}


def top_functions(profile_file: Path, steps: int, count: int = TOP_FUNCTIONS) -> list[dict]:
    """The functions with the most own time in a cProfile dump, with us per step."""
    stats = pstats.Stats(str(profile_file))
    total = sum(row[2] for row in stats.stats.values())
    rows = sorted(stats.stats.items(), key=lambda item: -item[1][2])[:count]
    return [{"function": f"{Path(filename).name}:{line}({name})", "own_s": tottime,
             "share": tottime / total if total else 0.0, "us_per_step": tottime / steps * 1e6,
             "calls_per_step": calls / steps}
            for (filename, line, name), (_, calls, tottime, _, _) in rows]


def cpu_split(profile_file: Path, process: str, cpu_per_step_s: float) -> dict:
    """The step-related CPU of one process (spin + callbacks in the profile) split into core,
    shell, publish and executor, scaled to ``cpu_per_step_s``; s per step each."""
    stats = pstats.Stats(str(profile_file)).stats  # (file, line, name) -> (cc, nc, tt, ct, ..)

    def cumulative(functions):
        return sum(row[3] for (file, _, name), row in stats.items()
                   if any(file.endswith(f) and name == n for f, n in functions))

    def own(builtins):
        return sum(row[2] for (_, _, name), row in stats.items() if name in builtins)

    callbacks, core, publish, spin = (cumulative(CALLBACKS[process]), cumulative(CORES[process]),
                                      own(PUBLISH), own(SPIN))
    parts = {"core": core, "shell": callbacks - core - publish, "publish": publish,
             "executor": spin}
    step_related = spin + callbacks
    return {part: value / step_related * cpu_per_step_s for part, value in parts.items()}


def main(argv=None) -> int:
    if argv is None and len(sys.argv) > 1 and sys.argv[1] in ("--wrap", "--profiled"):
        return wrapper_main(sys.argv[1:])
    # Imported here, not at the top: the --wrap mode (one per node process) needs none of it.
    from abs_stack.bench.common import (DomainScope, machine_line, machine_summary,
                                        markdown_table, run_graph)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="wet", help="scenario of the graph runs")
    parser.add_argument("--repeats", type=int, default=3, help="ring/graph pairs")
    parser.add_argument("--laps", type=int, default=3000, help="laps of each ring run")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--no-profile", action="store_true", help="speed only")
    args = parser.parse_args(argv)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    machine = machine_summary()
    pairs = []
    cpu_runs, top = {}, {}
    with DomainScope() as domain:
        for repeat in range(args.repeats):
            for policy, options in POLICIES.items():
                typed = ring_laps_per_s(args.laps, options)
                raw = ring_laps_per_s(args.laps, options, raw=True)
                summary = run_graph(args.scenario, out / "graph" / f"run{repeat}-{policy}", {},
                                    options=options)
                latency = summary["cpu_wakeup_latency"]
                scheduling = summary["realtime_priority"]
                pairs.append({"policy": policy, "options": list(options),
                              "latency_held": latency["held"],
                              "idle_driver": latency["idle_driver"],
                              "realtime_held": scheduling["held"],
                              "scheduling": scheduling["description"],
                              "ring_laps_per_s": typed, "raw_ring_laps_per_s": raw,
                              "graph_steps_per_s": summary["steps_per_s"],
                              "ratio": summary["steps_per_s"] / typed,
                              "raw_ratio": summary["steps_per_s"] / raw})
                print(f"{policy} (latency request {'held' if latency['held'] else 'not held'}; "
                      f"{scheduling['description']}): ring {typed:.0f} laps/s (raw {raw:.0f}), "
                      f"graph {summary['steps_per_s']:.0f} steps/s (domain {domain})", flush=True)
        if not args.no_profile:
            short = {"plant": {"time_limit_s": SHORT_RUN_S}}
            for label, user, profile in (("short", short, False), ("full", {}, False),
                                         ("profiled", {}, True)):
                print(f"wrapped graph run: {label} ...", flush=True)
                target = out / "wrapped" / label
                if target.exists():
                    shutil.rmtree(target)
                cpu_runs[label] = wrapped_graph_run(args.scenario, target, user, profile)
            steps = cpu_runs["profiled"]["steps"]
            for prof in sorted((out / "wrapped" / "profiled" / "profile").glob("*.prof")):
                top[prof.stem] = top_functions(prof, steps)

    # The cpuidle driver the graph runs recorded in their summary.json.
    idle_driver = pairs[0]["idle_driver"]
    medians, rows = {}, []
    for policy in POLICIES:
        runs = [p for p in pairs if p["policy"] == policy]
        medians[policy] = {key: statistics.median(p[key] for p in runs)
                           for key in ("ring_laps_per_s", "raw_ring_laps_per_s",
                                       "graph_steps_per_s", "ratio", "raw_ratio")}
        for i, p in enumerate(runs):
            rows.append([POLICY_LABELS[policy], i + 1, f"{p['ring_laps_per_s']:.0f}",
                         f"{p['raw_ring_laps_per_s']:.0f}", f"{p['graph_steps_per_s']:.0f}",
                         f"{p['ratio']:.2f}", f"{p['raw_ratio']:.2f}"])
        m = medians[policy]
        rows.append([POLICY_LABELS[policy], "**median**", f"{m['ring_laps_per_s']:.0f}",
                     f"{m['raw_ring_laps_per_s']:.0f}", f"**{m['graph_steps_per_s']:.0f}**",
                     f"**{m['ratio']:.2f}** ({_verdict(m['ratio'], RING_RATIO_TARGET)})",
                     f"{m['raw_ratio']:.2f}"])
    defaults = [p for p in pairs if p["policy"] == DEFAULT_POLICY]
    note = (f"cpuidle driver: {idle_driver}"
            + (" (so the wake-up latency request changes nothing here)"
               if idle_driver == "none" else "")
            + f"; with run_stack's defaults the latency request was held in "
            f"{sum(p['latency_held'] for p in defaults)} of {len(defaults)} graph runs and "
            f"SCHED_FIFO in {sum(p['realtime_held'] for p in defaults)} of {len(defaults)}.")
    tables = [markdown_table(
        ["policy", "run", "ring, typed (laps/s)", "ring, raw (laps/s)", "graph (steps/s)",
         f"graph ÷ typed ring (≥ {RING_RATIO_TARGET})", "graph ÷ raw ring"], rows)]
    tables.append(markdown_table(["target", *(POLICY_LABELS[p] for p in POLICIES)], [
        [f"graph ≥ {STEPS_PER_S_TARGET} steps/s (issue 7)",
         *(f"{medians[p]['graph_steps_per_s']:.0f} "
           f"{_verdict(medians[p]['graph_steps_per_s'], STEPS_PER_S_TARGET)}"
           for p in POLICIES)],
        [f"graph ≥ {RING_RATIO_TARGET} × typed ring (issue 8)",
         *(f"{medians[p]['ratio']:.2f} {_verdict(medians[p]['ratio'], RING_RATIO_TARGET)}"
           for p in POLICIES)]]))
    ring = medians[DEFAULT_POLICY]["ring_laps_per_s"]
    per_step = {}
    if cpu_runs:
        short, full = cpu_runs["short"], cpu_runs["full"]
        extra_steps = full["steps"] - short["steps"]
        wall_per_step = full["stepping_wall_s"] / full["steps"]
        for node in full["cpu_s"]:
            per_step[node] = (full["cpu_s"][node] - short["cpu_s"][node]) / extra_steps
        total = sum(per_step.values())
        rows = [[node, f"{per_step[node] * 1e6:.0f}", f"{per_step[node] / total:.0%}",
                 f"{full['cpu_s'][node]:.1f}", f"{short['cpu_s'][node]:.1f}"]
                for node in sorted(per_step, key=lambda n: -per_step[n])]
        rows.append(["all", f"{total * 1e6:.0f}", "100%", f"{sum(full['cpu_s'].values()):.1f}",
                     f"{sum(short['cpu_s'].values()):.1f}"])
        tables.append(
            f"CPU per step of each process ({args.scenario}: {full['steps']} - {short['steps']} "
            f"steps; wall time per step {wall_per_step * 1e6:.0f} us, so the five processes "
            f"keep {total / wall_per_step:.2f} of the 2 cores busy; a lap of the bare ring takes "
            f"{1e6 / ring:.0f} us):\n\n"
            + markdown_table(["process", "CPU per step (us)", "share", "CPU full run (s)",
                              f"CPU {SHORT_RUN_S} s run (s)"], rows))
        profile_rows = []
        for node in sorted(top, key=lambda n: -per_step.get(n, 0.0)):
            for row in top[node]:
                profile_rows.append([node, f"`{row['function']}`", f"{row['share']:.0%}",
                                     f"{row['us_per_step']:.0f}", f"{row['calls_per_step']:.1f}"])
        tables.append(
            "Top functions by own CPU time under cProfile (full run; the profiler's overhead is "
            "included and slows Python more than C; shares of each process's profiled CPU "
            "time):\n\n"
            + markdown_table(["process", "function", "share", "us per step",
                              "calls per step"], profile_rows))
    split = {}
    if top:
        profiled = out / "wrapped" / "profiled" / "profile"
        split = {node: cpu_split(profiled / f"{node}.prof", node, per_step[node])
                 for node in sorted(per_step, key=lambda n: -per_step[n])}
        tables.insert(2, (
            "Where each process's CPU per step goes (profile shares of the spin call plus the "
            "callbacks, scaled to the measured CPU per step), us:\n\n"
            + markdown_table(["process", "ROS-free core", "shell (CDR codec, checks)",
                              "publish (DDS write of the bytes)",
                              "executor (take, deserialise, dispatch)"],
                             [[node, *(f"{parts[p] * 1e6:.0f}" for p in
                                       ("core", "shell", "publish", "executor"))]
                              for node, parts in split.items()])))
    results = {"machine": machine, "cpuidle_driver": idle_driver,
               "scenario": args.scenario, "pairs": pairs,
               "medians": medians, "ratio_target": RING_RATIO_TARGET,
               "steps_per_s_target": STEPS_PER_S_TARGET,
               "cpu_runs": cpu_runs, "cpu_per_step_s": per_step, "top_functions": top,
               "cpu_split_s_per_step": split}
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    text = f"Measured {machine_line(machine)}.\n\n{note}\n\n" + "\n\n".join(tables) + "\n"
    (out.parent / f"{out.name}.md").write_text(text)
    print(text)
    return 0


def wrapper_main(argv: list[str]) -> int:
    """``--wrap CPU_FILE [--profile PROF_FILE] -- COMMAND...`` or
    ``--profiled PROF_FILE -- COMMAND...``"""
    split = argv.index("--")
    options, command = argv[:split], argv[split + 1:]
    if options[0] == "--profiled":
        return run_profiled(Path(options[1]), command)
    profile = Path(options[options.index("--profile") + 1]) if "--profile" in options else None
    return wrap(Path(options[1]), profile, command)


if __name__ == "__main__":
    sys.exit(main())
