"""Run the whole graph once: plant, estimator, mapping, controller and recorder, one process each.

    scripts/run_stack.sh SCENARIO [--out DIR] [--no-plots] [--ros-args-file YAML]
                                  [--cpu-wakeup-latency-us {US|off}] [--realtime-priority {1-99|off}]

SCENARIO is a shipped name or a scenario file.  Every node gets the same parameter file,
DIR/params.yaml: the shipped defaults of each node, the run's wiring (start-up match counts, the
scenario) and then the user's --ros-args-file on top.  The plant starts the clock only once all
its readers are matched, and every other node subscribes its inputs only once its output is
matched (abs_graph.gating), so nothing waits on a fixed sleep and no first message is lost.
While the nodes run, run_stack asks the kernel to keep idle CPUs within 0 us of waking (a PM QoS
request, :mod:`abs_stack.cpu_latency`; 1.26x the steps/s on the Xeon VM of 2026-12-14, no effect
on a machine without a cpuidle driver, needs root, ``--cpu-wakeup-latency-us off`` to leave the
machine's default); summary.json records whether it was held and the cpuidle driver.  The four
lockstep nodes run under SCHED_FIFO at priority 10 where that is permitted
(:mod:`abs_stack.realtime`; 1.3-1.6x the steps/s on the AMD EPYC VM of 2026-12-17), the recorder
one priority below them (so other work cannot make it lose messages), ``--realtime-priority off``
for none; summary.json records the policy each process got.

DIR (default runs/<timestamp>-<scenario>/) gets bag/ (rosbag2, MCAP), summary.json, plots/,
logs/<node>.log, params.yaml and scenario.yaml.  Exit codes: 0 run completed; 1 a node failed
(named on stderr), 2 bad input (scenario, parameter file, output folder), 130/143 interrupted.
"""

from __future__ import annotations

import argparse
import datetime
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import yaml

from abs_graph.signal_stop import SignalStop, StopFlag
from abs_plant.road import ScenarioError, load_scenario, shipped_scenario_names
from abs_stack.cpu_latency import DEFAULT_MAX_LATENCY_US, LatencyRequest, cpu_wakeup_latency, \
    request_argument
from abs_stack.realtime import DEFAULT_PRIORITY, describe as describe_scheduling, fifo_in_child, \
    missed as missed_realtime, policy_of, priority_argument, recorder_priority
from abs_stack.salvage import salvage_bag

REPO = Path(__file__).resolve().parents[2]
INSTALL = REPO / "ros2_ws" / "install"

#: node name -> (package, console script, shipped parameter file)
NODES = {
    "controller": ("abs_controller", "controller_node", "abs_controller/config/controller.yaml"),
    "mapping": ("abs_mapping", "mapping_node", "abs_mapping/config/mapping.yaml"),
    "estimator": ("abs_estimator", "estimator_node", "abs_estimator/config/estimator.yaml"),
    "plant": ("abs_plant", "plant_node", "abs_plant/config/plant.yaml"),
}

#: What the run wires on top of the defaults: every output has its reader plus the recorder.
RUN_WIRING = {
    "plant": {"expected_wheel_state_subscribers": 4, "expected_plant_state_subscribers": 1,
              "expected_clock_subscribers": 1, "expected_run_status_subscribers": 4,
              "expected_command_publishers": 1},
    "estimator": {"expected_subscribers": 2},
    "mapping": {"expected_subscribers": 2},
    "controller": {"expected_subscribers": 2, "expected_diagnostics_subscribers": 1},
    "recorder": {},
}

#: Wall time the other nodes get to exit after the plant ended the run (they exit on run_status).
EXIT_GRACE_S = 20.0
#: Period of supervise's checks on the processes and for a signal, wall s.
SUPERVISE_POLL_S = 0.02
STOP_SIGNALS = ((signal.SIGINT, 3.0), (signal.SIGTERM, 1.0), (signal.SIGKILL, 1.0))

EXIT_OK, EXIT_NODE_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class UsageError(Exception):
    """Bad input from the user: reported in one line, exit code 2."""


@dataclass
class NodeProcess:
    name: str
    argv: list[str]
    log_path: Path
    #: SCHED_FIFO priority to start it with (None: the normal policy).
    realtime_priority: int | None = None
    popen: subprocess.Popen | None = None
    #: The scheduling policy it got ("SCHED_FIFO 10", "SCHED_OTHER"), read back after start.
    policy: str = ""

    def start(self, env: dict[str, str]) -> None:
        with open(self.log_path, "wb") as log:
            # Own process group: Ctrl-C in the terminal reaches only run_stack, which then stops
            # every node in order (the recorder must close its bag last).  run_stack has no
            # threads of its own, so a preexec_fn is safe here.
            self.popen = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL, stdout=log,
                                          stderr=subprocess.STDOUT, env=env,
                                          start_new_session=True,
                                          preexec_fn=fifo_in_child(self.realtime_priority))
        self.policy = policy_of(self.popen.pid)

    def stop(self) -> None:
        """SIGINT to the group, then SIGTERM, then SIGKILL; returns when it is gone."""
        for sig, wait_s in STOP_SIGNALS:
            if self.popen.poll() is not None:
                break
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.popen.wait(wait_s)
            except subprocess.TimeoutExpired:
                continue
        try:
            os.killpg(self.popen.pid, signal.SIGKILL)  # stragglers of the group
        except (ProcessLookupError, PermissionError):
            pass
        self.popen.wait()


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
    parser.add_argument("scenario", help=f"shipped scenario ({', '.join(shipped_scenario_names())}) "
                        "or a scenario .yaml file")
    parser.add_argument("--out", type=Path, help="run folder (default runs/<timestamp>-<scenario>)")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")
    parser.add_argument("--ros-args-file", type=Path,
                        help="ROS parameter file applied on top of the defaults (node names or /**)")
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
    return parser.parse_args(argv)


def prepare_out_dir(out: Path | None, scenario_name: str) -> Path:
    if out is None:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        out = REPO / "runs" / f"{stamp}-{scenario_name}"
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


def _merge(base: dict, extra: dict) -> dict:
    merged = dict(base)
    for key, value in extra.items():
        merged[key] = _merge(merged[key], value) if isinstance(value, dict) and \
            isinstance(merged.get(key), dict) else value
    return merged


def load_user_parameters(path: Path) -> dict:
    """{node or '/**': {parameter: value}} from a ROS parameter file, validated."""
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as error:
        raise UsageError(f"--ros-args-file {path}: {error.strerror}") from error
    except yaml.YAMLError as error:
        raise UsageError(f"--ros-args-file {path}: malformed YAML: {error}") from error
    if not isinstance(data, dict):
        raise UsageError(f"--ros-args-file {path}: expected a mapping of node names")
    known = set(NODES) | {"recorder", "/**"}
    parameters = {}
    for node, section in data.items():
        name = str(node).lstrip("/") if node != "/**" else node
        if name not in known:
            raise UsageError(f"--ros-args-file {path}: unknown node '{node}' "
                             f"(nodes: {', '.join(sorted(known))})")
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise UsageError(f"--ros-args-file {path}: '{node}' needs a ros__parameters mapping")
        parameters[name] = section["ros__parameters"]
    return parameters


def run_parameters(scenario_file: Path, user: dict) -> dict:
    """The one parameter file of the run (see the module docstring)."""
    sections = {}
    for node, (_, _, config) in NODES.items():
        shipped = yaml.safe_load((REPO / config).read_text())[node]["ros__parameters"]
        sections[node] = _merge(shipped, RUN_WIRING[node])
    sections["recorder"] = yaml.safe_load(
        (REPO / "scripts" / "abs_stack" / "recorder.yaml").read_text())["recorder"]["ros__parameters"]
    sections["plant"]["scenario"] = str(scenario_file)
    for node in sections:
        sections[node] = _merge(sections[node], user.get("/**", {}))
        sections[node] = _merge(sections[node], user.get(node, {}))
    return {node: {"ros__parameters": values} for node, values in sections.items()}


def node_processes(out: Path, params_file: Path,
                   realtime_priority: int | None = DEFAULT_PRIORITY) -> list[NodeProcess]:
    """The recorder and the four nodes; the nodes start under SCHED_FIFO at
    ``realtime_priority`` (None: the normal policy), the recorder one below
    (:func:`abs_stack.realtime.recorder_priority`)."""
    ros_args = ["--ros-args", "--params-file", str(params_file)]
    processes = [NodeProcess("recorder", [sys.executable, "-m", "abs_stack.recorder",
                                          str(out / "bag"), *ros_args], out / "logs" / "recorder.log",
                             recorder_priority(realtime_priority))]
    for node, (package, script, _) in NODES.items():
        executable = INSTALL / package / "lib" / package / script
        if not executable.exists():
            raise UsageError(f"{executable} is missing: run scripts/setup.sh")
        processes.append(NodeProcess(node, [str(executable), *ros_args],
                                     out / "logs" / f"{node}.log", realtime_priority))
    return processes


def scheduling_record(processes: list[NodeProcess], priority: int | None) -> dict:
    """summary.json's ``realtime_priority``: what was asked, what each process got, and
    whether every node got it."""
    policies = {p.name: p.policy for p in processes}
    nodes = {name: policy for name, policy in policies.items() if name in NODES}
    return {"requested": priority, "policies": policies,
            "held": priority is not None and not missed_realtime(priority, nodes),
            "description": f"{describe_scheduling(priority, nodes)}; recorder at "
                           f"{policies['recorder']}"}


def supervise(processes: list[NodeProcess],
              stop: StopFlag | threading.Event | None = None) -> RunResult | None:
    """Start every process, wait for the plant to end the run, then for the others to exit.

    A node that exits before the plant has ended the run is a failure: the others are stopped
    at once (the recorder last, so it closes the bag after everything it can still get).
    Returns None, leaving the nodes running, as soon as ``stop`` is set (a signal)."""
    stop = stop or threading.Event()
    by_name = {p.name: p for p in processes}
    env = dict(os.environ)
    for process in processes:
        process.start(env)
    plant = by_name["plant"]
    failure = None
    plant_done_at = None
    while True:
        if stop.wait(SUPERVISE_POLL_S):
            return None
        for process in processes:
            code = process.popen.poll()
            # Nodes exit 0 on run_status (which may reach them before the plant has exited);
            # anything else -- a crash, a kill -- is a failure.
            if code not in (None, 0) and process.name != "plant":
                failure = f"node '{process.name}' exited with code {code} during the run"
                break
        if failure:
            break
        plant_code = plant.popen.poll()
        if plant_code is not None and plant_done_at is None:
            if plant_code != 0:
                failure = f"node 'plant' exited with code {plant_code}"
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
    return RunResult(EXIT_NODE_FAILED if failure else EXIT_OK, failure)


def stop_all(processes: list[NodeProcess]) -> None:
    """Stop the nodes (recorder last: it drains and closes the bag on SIGINT)."""
    for process in sorted(processes, key=lambda p: p.name == "recorder"):
        if process.popen is not None:
            process.stop()


def stepping_wall_time(plant_log: Path) -> float | None:
    match = re.search(r"stepping wall time ([0-9.]+) s", plant_log.read_text(errors="replace"))
    return float(match.group(1)) if match else None


def clean_shared_memory() -> None:
    """Remove the Fast DDS shared-memory segments of processes that no longer exist (a killed
    node leaves its segments behind); segments in use are left alone."""
    fastdds = shutil.which("fastdds")
    if fastdds:
        subprocess.run([fastdds, "shm", "clean"], stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, check=False, timeout=30)


def report(out: Path, scenario, result: RunResult, plots: bool) -> int:
    """Summary and figures from the bag (whatever it holds, also after a failure)."""
    from abs_stack.summary import read_run, summarize, summary_line, write_summary
    run = read_run(out / "bag")
    summary = summarize(run, scenario, result.stepping_wall_s)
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
    scenario_file.write_text(source.read_text() if source else
                             (REPO / "abs_plant" / "abs_plant" / "scenarios" /
                              f"{scenario.name}.yaml").read_text())
    params_file = out / "params.yaml"
    params_file.write_text(yaml.safe_dump(run_parameters(scenario_file, user), sort_keys=False))
    try:
        processes = node_processes(out, params_file, args.realtime_priority)
    except UsageError as error:
        print(f"run_stack: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT

    # The first SIGINT/SIGTERM stops the run; a second Ctrl-C cannot cut the clean-up.
    try:
        with SignalStop() as signals, cpu_wakeup_latency(args.cpu_wakeup_latency_us) as latency:
            result = supervise(processes, signals.event)
            interrupted = result is None
            if interrupted:
                stop_all(processes)
                result = RunResult(128 + signals.signum,
                                   f"interrupted by {signal.Signals(signals.signum).name}")
        result.cpu_wakeup_latency = latency
        result.realtime_priority = scheduling_record(processes, args.realtime_priority)
    finally:
        clean_shared_memory()
    result.stepping_wall_s = stepping_wall_time(out / "logs" / "plant.log")
    if result.failure:
        print(f"run_stack: {result.failure}; logs in {out / 'logs'}", file=sys.stderr)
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
