"""Run the whole graph once: plant, estimator, mapping, controller and recorder, one process each.

    scripts/run_stack.sh SCENARIO [--out DIR] [--no-plots] [--ros-args-file YAML]
                                  [--cpu-wakeup-latency-us {US|off}]
                                  [--realtime-priority {1-99|off}]
                                  [--only NODES] [--discovery {localhost|subnet}]

SCENARIO is a shipped name or a scenario file.  Every node gets the same parameter file,
DIR/params.yaml: the shipped defaults of each node, the run's wiring (start-up match counts, the
scenario) and then the user's --ros-args-file on top.  The plant starts the clock only once all
its readers are matched, and every other node subscribes its inputs only once its output is
matched (abs_graph.gating), so nothing waits on a fixed sleep and no first message is lost.
While the nodes run, run_stack asks the kernel to keep idle CPUs within 0 us of waking (a PM QoS
request, :mod:`abs_stack.cpu_latency`; no effect on a machine without a cpuidle driver, needs
root, ``--cpu-wakeup-latency-us off`` to leave the machine's default); summary.json records
whether it was held and the cpuidle driver.  The four lockstep nodes run under SCHED_FIFO at
priority 10 where that is permitted (:mod:`abs_stack.realtime`), the recorder one priority below
them (so other work cannot make it lose messages), ``--realtime-priority off`` for none;
summary.json records the policy each process got.  Why both: docs/performance.md.

DIR (default runs/<timestamp>-<scenario>/) gets bag/ (rosbag2, MCAP), summary.json, plots/,
logs/<node>.log, params.yaml, scenario.yaml and the wall-time files of
:data:`abs_stack.parameter_file.RUN_FILES` (the plant's stepping time, the recorder's progress).
On a terminal, one status line per wall second says how far the run is (:mod:`abs_stack.progress`).

Two hosts (docs/two_hosts.md): ``--only`` starts some of the nodes, e.g. ``plant,recorder`` on
the vehicle side and ``estimator,mapping,controller`` on the ABS side; each side waits for the
other's endpoints through the same start-up counts (they count every node of the graph).
Discovery stays on this machine (``--discovery localhost``, the default) unless
``--discovery subnet`` is given; ``ROS_STATIC_PEERS`` and ``ROS_DOMAIN_ID`` pass through from
the environment.  The side with the recorder writes the bag and the summary; a side without the
plant ends when its nodes have (on run_status, or 1 from their input watchdog).
Exit codes: 0 run completed; 1 a node failed (named on stderr), 2 bad input (scenario, parameter
file, output folder), 130/143 interrupted.
"""

from __future__ import annotations

import argparse
import datetime
import importlib
import json
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import yaml

from abs_graph import topology
from abs_graph.signal_stop import SignalStop, StopFlag
from abs_plant.road import ScenarioError, load_scenario, shipped_scenario_names, \
    shipped_scenario_text
from abs_stack.cpu_latency import DEFAULT_MAX_LATENCY_US, LatencyRequest, cpu_wakeup_latency, \
    request_argument
from abs_stack.parameter_file import RUN_FILES, UsageError, load_user_parameters, \
    run_parameters
from abs_stack.processes import NodeNotInstalled, NodeProcess, clean_shared_memory, \
    node_executable
from abs_stack.progress import ProgressPrinter
from abs_stack.realtime import DEFAULT_PRIORITY, describe as describe_scheduling, fifo_in_child, \
    missed as missed_realtime, policy_of, priority_argument, recorder_priority
from abs_stack.salvage import salvage_bag


#: Wall time the other nodes get to exit after the plant ended the run (they exit on run_status).
EXIT_GRACE_S = 20.0
#: Period of supervise's checks on the processes and for a signal, wall s.
SUPERVISE_POLL_S = 0.02

EXIT_OK, EXIT_NODE_FAILED, EXIT_BAD_INPUT = 0, 1, 2


@dataclass
class RunResult:
    exit_code: int
    failure: str | None = None
    stepping_wall_s: float | None = None
    cpu_wakeup_latency: LatencyRequest | None = None
    #: scheduling_record(): requested priority, each process's policy, held, description
    realtime_priority: dict | None = None


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="run_stack.sh", description="Run the LuGre ABS graph on one scenario and record it.")
    parser.add_argument("scenario",
                        help=f"shipped scenario ({', '.join(shipped_scenario_names())}) "
                        "or a scenario .yaml file")
    parser.add_argument("--out", type=Path, help="run folder (default runs/<timestamp>-<scenario>)")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")
    parser.add_argument("--ros-args-file", type=Path,
                        help="ROS parameter file applied on top of the defaults "
                        "(node names or /**)")
    parser.add_argument("--cpu-wakeup-latency-us", type=request_argument,
                        default=DEFAULT_MAX_LATENCY_US, metavar="{US|off}",
                        help="while the nodes run, keep idle CPUs within US microseconds of "
                        "waking (Linux PM QoS, needs root and a cpuidle driver; default "
                        "%(default)s: idle CPUs poll); 'off' leaves the machine's idle states "
                        "alone")
    parser.add_argument("--realtime-priority", type=priority_argument, default=DEFAULT_PRIORITY,
                        metavar="{1-99|off}",
                        help="run the plant, estimator, mapping and controller under SCHED_FIFO "
                        "at this priority and the recorder one below (needs root, CAP_SYS_NICE or "
                        "RLIMIT_RTPRIO; without, they run at the normal policy and summary.json "
                        "says so; default %(default)s); 'off': the normal policy")
    parser.add_argument("--only", type=only_argument, metavar="NODES",
                        default=tuple(n.name for n in topology.NODES),
                        help="comma-separated nodes to start here (default: all of "
                        f"{','.join(n.name for n in topology.NODES)}); the others run on "
                        "another host")
    parser.add_argument("--discovery", choices=tuple(DISCOVERY_RANGES), default="localhost",
                        help="DDS discovery range of the nodes: localhost (default; nothing "
                        "leaves this machine) or subnet (the other side is on the network; "
                        "ROS_STATIC_PEERS from the environment is passed on too)")
    return parser.parse_args(argv)


#: --discovery -> ROS_AUTOMATIC_DISCOVERY_RANGE of the nodes.
DISCOVERY_RANGES = {"localhost": "LOCALHOST", "subnet": "SUBNET"}


def only_argument(text: str) -> tuple[str, ...]:
    """``--only``: node names of the graph, comma-separated, in start order."""
    names = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in names if name not in topology.NODES_BY_NAME]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"unknown node(s) {', '.join(unknown) or '(none given)'}; the nodes are "
            f"{', '.join(n.name for n in topology.NODES)}")
    return tuple(n.name for n in topology.NODES if n.name in names)


def prepare_out_dir(out: Path | None, scenario_name: str) -> Path:
    if out is None:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        out = runs_folder() / f"{stamp}-{scenario_name}"
    out = out.resolve()
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UsageError(f"--out {out} exists and is not an empty folder")
    try:
        (out / "logs").mkdir(parents=True, exist_ok=True)
        probe = out / ".writable"
        probe.write_text("")
        probe.unlink()
    except OSError as error:
        raise UsageError(f"--out {out} is not writable: {error.strerror}") from error
    return out


def runs_folder() -> Path:
    """Where runs go by default: runs/ in the repository (``$ABS_REPO``, set by scripts/env.sh),
    else in the current directory.
    """
    return Path(os.environ.get("ABS_REPO", ".")) / "runs"


def node_processes(out: Path, params_file: Path,
                   realtime_priority: int | None = DEFAULT_PRIORITY,
                   only: tuple[str, ...] | None = None) -> list[NodeProcess]:
    """The nodes named in ``only`` (default: every node of the graph), in start order
    (:data:`abs_graph.topology.NODES`); the lockstep nodes start under SCHED_FIFO at
    ``realtime_priority`` (None: the normal policy), the recorder one below
    (:func:`abs_stack.realtime.recorder_priority`).
    """
    ros_args = ["--ros-args", "--params-file", str(params_file)]
    processes = []
    for node in topology.NODES:
        if only is not None and node.name not in only:
            continue
        try:
            executable = node_executable(node)
        except NodeNotInstalled as error:
            raise UsageError(str(error)) from error
        arguments = [] if node.lockstep else [str(out / "bag")]  # the recorder's bag folder
        priority = realtime_priority if node.lockstep else recorder_priority(realtime_priority)
        processes.append(NodeProcess(node.name, [str(executable), *arguments, *ros_args],
                                     out / "logs" / f"{node.name}.log", fifo_in_child(priority)))
    return processes


def scheduling_record(processes: list[NodeProcess], priority: int | None) -> dict:
    """summary.json's ``realtime_priority``: what was asked, what each process got, and
    whether every node got it.
    """
    policies = {p.name: p.policy for p in processes}
    nodes = {name: policy for name, policy in policies.items()
             if topology.NODES_BY_NAME[name].lockstep}
    description = describe_scheduling(priority, nodes)
    if "recorder" in policies:
        description += f"; recorder at {policies['recorder']}"
    return {"requested": priority, "policies": policies,
            "held": priority is not None and not missed_realtime(priority, nodes),
            "description": description}


def supervise(processes: list[NodeProcess],
              stop: StopFlag | threading.Event | None = None,
              progress: Callable[[], None] | None = None,
              env: dict | None = None) -> RunResult | None:
    """Start every process (with ``env``, default this process's), wait for the plant to end
    the run, then for the others to exit.  Without the plant (it runs on another host) the run
    ends when every node has exited.

    A node that exits before the plant has ended the run, or with a code other than 0, is a
    failure: the others are stopped at once (the recorder last, so it closes the bag after
    everything it can still get).  Returns None, leaving the nodes running, as soon as
    ``stop`` is set (a signal).  ``progress`` is called every poll while the run goes on (a
    :class:`ProgressPrinter`).
    """
    stop = stop or threading.Event()
    by_name = {p.name: p for p in processes}
    env = dict(os.environ) if env is None else env
    for process in processes:
        process.start(env)
        process.policy = policy_of(process.popen.pid)
    plant = by_name.get("plant")
    failure = None
    plant_done_at = None
    while True:
        if stop.wait(SUPERVISE_POLL_S):
            return None
        if progress is not None and plant_done_at is None:
            progress()
        for process in processes:
            code = process.popen.poll()
            # Nodes exit 0 on run_status (which may reach them before the plant has exited);
            # anything else -- a crash, a kill -- is a failure.
            if code not in (None, 0) and process.name != "plant":
                failure = _exited(process, code, "during the run")
                break
        if failure:
            break
        if plant is None:
            if all(p.popen.poll() is not None for p in processes):
                break
            continue
        plant_code = plant.popen.poll()
        if plant_code is not None and plant_done_at is None:
            if plant_code != 0:
                failure = _exited(plant, plant_code)
                break
            plant_done_at = time.monotonic()
        if plant_done_at is not None:
            if all(p.popen.poll() is not None for p in processes):
                break
            if time.monotonic() - plant_done_at > EXIT_GRACE_S:
                stuck = [p.name for p in processes if p.popen.poll() is None]
                failure = f"nodes {stuck} did not exit within {EXIT_GRACE_S} s after the run ended"
                break
    if failure:
        stop_all(processes)
    for process in processes:
        process.warn_if_teardown_hung("run_stack", "the run")
    return RunResult(EXIT_NODE_FAILED if failure else EXIT_OK, failure)


def _exited(process: NodeProcess, code: int, when: str = "") -> str:
    """What a failed node did: its exit code and its last error line."""
    said = process.last_error()
    return (f"node '{process.name}' exited with code {code}{' ' + when if when else ''}"
            + (f": {said}" if said else ""))


def stop_all(processes: list[NodeProcess]) -> None:
    """Stop the nodes: the plant first (the source of the samples: stopped late, a plant whose
    controller died re-sends its last sample after command_timeout_s while the others are still
    being stopped), the recorder last (it drains and closes the bag on SIGINT).
    """
    for process in sorted(processes, key=lambda p: (p.name == "recorder", p.name != "plant")):
        if process.popen is not None:
            process.stop()


def node_environment(discovery: str) -> dict[str, str]:
    """The nodes' environment: this process's, with the discovery range of ``--discovery``
    (``ROS_STATIC_PEERS``, ``ROS_DOMAIN_ID`` and the rest pass through).
    """
    return {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": DISCOVERY_RANGES[discovery]}


def stepping_wall_time(timing_file: Path) -> float | None:
    """The plant's stepping wall time, s, from the file it writes at the end of a run (None if
    it wrote none: it failed before, or was killed).
    """
    try:
        return float(json.loads(timing_file.read_text())["stepping_wall_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


#: What :func:`report` imports (loaded at the start of a run by :func:`main`).
REPORT_MODULES = ("abs_stack.bag_reader", "abs_stack.runs.metrics", "abs_stack.summary")


def report(out: Path, scenario, result: RunResult, plots: bool) -> int:
    """Summary and figures from the bag (whatever it holds, also after a failure)."""
    from abs_stack.bag_reader import read_run
    from abs_stack.runs.metrics import summarize
    from abs_stack.summary import (node_parameters, summary_line, true_vehicle,
                                   truth_and_belief, write_summary)
    run = read_run(out / "bag")
    parameters = node_parameters(out / "params.yaml")
    summary = summarize(run, scenario, result.stepping_wall_s,
                        true_vehicle(scenario, parameters.get("plant", {})))
    # The plant's truth (scenario and plant parameters) and the ABS's belief (its parameters).
    summary.update(truth_and_belief(scenario, parameters))
    summary["exit_code"] = result.exit_code
    if result.cpu_wakeup_latency is not None:
        summary["cpu_wakeup_latency"] = result.cpu_wakeup_latency.as_dict()
    if result.realtime_priority is not None:
        summary["realtime_priority"] = result.realtime_priority
    if result.failure:
        summary["failure"] = result.failure
    write_summary(out, summary)
    if plots:
        from abs_stack.run_figures import draw_run_figures
        draw_run_figures(run, out / "plots", scenario_name=scenario.name)
    print(summary_line(summary))
    if result.realtime_priority is not None:
        print(f"scheduling: {result.realtime_priority['description']}")
    print(f"run folder: {out}")
    return result.exit_code


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        scenario = load_scenario(args.scenario)
        user = load_user_parameters(args.ros_args_file) if args.ros_args_file else {}
        out = prepare_out_dir(args.out, scenario.name)
    except (ScenarioError, UsageError) as error:
        print(f"run_stack: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    scenario_file = out / "scenario.yaml"
    source = Path(args.scenario) if Path(args.scenario).is_file() else None
    scenario_file.write_text(source.read_text() if source else shipped_scenario_text(scenario.name))
    params_file = out / "params.yaml"
    params_file.write_text(yaml.safe_dump(run_parameters(scenario_file, user, out),
                                          sort_keys=False))
    try:
        processes = node_processes(out, params_file, args.realtime_priority, args.only)
    except UsageError as error:
        print(f"run_stack: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if "recorder" in args.only:
        # The report's modules (scipy and numba among them: a second or more) are loaded
        # before the nodes start, not after they end: a run that fails, e.g. on a lost link,
        # has its summary written that much sooner.
        for module in REPORT_MODULES:
            importlib.import_module(module)

    # The first SIGINT/SIGTERM stops the run; a second Ctrl-C cannot cut the clean-up.
    try:
        with SignalStop() as signals, cpu_wakeup_latency(args.cpu_wakeup_latency_us) as latency:
            # One status line per wall second on a terminal; nothing extra in a pipe or a log.
            progress = ProgressPrinter(out / RUN_FILES["recorder", "progress_file"], sys.stdout) \
                if sys.stdout.isatty() and "recorder" in args.only else None
            result = supervise(processes, signals.event, progress, node_environment(args.discovery))
            interrupted = result is None
            if interrupted:
                stop_all(processes)
                result = RunResult(128 + signals.signum,
                                   f"interrupted by {signal.Signals(signals.signum).name}")
        result.cpu_wakeup_latency = latency
        result.realtime_priority = scheduling_record(processes, args.realtime_priority)
    finally:
        clean_shared_memory()
    result.stepping_wall_s = stepping_wall_time(out / RUN_FILES["plant", "timing_file"])
    if result.failure:
        print(f"run_stack: {result.failure}; logs in {out / 'logs'}", file=sys.stderr)
    if "recorder" not in args.only:
        # The bag and the summary are the recording side's.
        print(f"run_stack: {', '.join(args.only)} "
              f"{'ended' if result.exit_code == EXIT_OK else 'failed'}; run folder: {out}")
        return result.exit_code
    bag = out / "bag"
    if not (bag / "metadata.yaml").exists():
        if not any(bag.glob("*.mcap")):
            print(f"run_stack: no bag was written ({bag})", file=sys.stderr)
            return result.exit_code or EXIT_NODE_FAILED
        kept = salvage_bag(bag)
        print(f"run_stack: the recorder did not close the bag; rebuilt {bag} from the "
              f"{kept} messages it had written to disk", file=sys.stderr)
    code = report(out, scenario, result, plots=not args.no_plots and not interrupted)
    return code


if __name__ == "__main__":
    sys.exit(main())
