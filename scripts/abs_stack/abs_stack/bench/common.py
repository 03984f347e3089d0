"""What the benchmark scripts (scripts/bench_*.py) share: the machine record, Markdown tables,
parameter overrides, a leased DDS domain and one graph run through scripts/run_stack.sh.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import platform
import shutil
import subprocess
import time
from pathlib import Path

import yaml

from abs_plant.road import report_scenario_names
from abs_stack.domains import DomainLease
from abs_stack.parameter_file import UsageError, check_user_parameters

#: The shipped scenarios in the order of the design's road table (docs/design.md §2).
SCENARIO_ORDER = ("dry", "wet", "snow", "ice", "dry_to_ice", "ice_to_dry")


def repository() -> Path:
    """The repository root (``$ABS_REPO``, set by scripts/env.sh)."""
    try:
        return Path(os.environ["ABS_REPO"])
    except KeyError:
        raise SystemExit("ABS_REPO is not set: source scripts/env.sh first") from None


def shipped_scenarios_in_order() -> list[str]:
    """The report's shipped scenario names (not the ``*_field`` ones, whose ABS lacks the
    estimator's speed until issue 16 is done), the design's roads (docs/design.md §2) first in
    its order, any others after.
    """
    names = report_scenario_names()
    return [n for n in SCENARIO_ORDER if n in names] + [n for n in names if n not in SCENARIO_ORDER]


def machine_summary() -> dict:
    """Date, host, cores, CPU model and load, for the record of a measurement."""
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg()
    return {"date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
            "host": platform.node(), "nproc": os.cpu_count(), "cpu": cpu,
            "loadavg_1_5_15": [round(x, 2) for x in load], "python": platform.python_version()}


def machine_line(machine: dict) -> str:
    return (f"{machine['date']}, {machine['nproc']} cores ({machine['cpu']}), load average "
            f"{' / '.join(f'{x:.2f}' for x in machine['loadavg_1_5_15'])} (1/5/15 min) at the "
            "start")


def markdown_table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines)


def number(value, spec: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:{spec}}"


def parse_overrides(items: list[str]) -> dict:
    """["estimator.valid_excited_time_s=0.05"] -> {"estimator": {"valid_excited_time_s": 0.05}}
    (values parsed as YAML; NODE is plant, estimator, mapping, controller or /**).  A malformed
    item or a parameter no node has ends the benchmark with a one-line message.
    """
    user: dict = {}
    for item in items:
        name, sep, text = item.partition("=")
        node, dot, parameter = name.partition(".")
        if not sep or not dot or not parameter:
            raise SystemExit(f"--set {item!r}: expected NODE.PARAMETER=VALUE")
        user.setdefault(node, {})[parameter] = yaml.safe_load(text)
    try:
        check_user_parameters(user)
    except UsageError as error:
        raise SystemExit(f"--set: {error}") from error
    return user


def ros_args_file(user: dict, path: Path) -> Path:
    """The overrides as a ROS parameter file for run_stack.sh --ros-args-file."""
    path.write_text(yaml.safe_dump({node: {"ros__parameters": values}
                                    for node, values in user.items()}, sort_keys=False))
    return path


class DomainScope:
    """Use $ROS_DOMAIN_ID if set, else lease a free one the way the tests do
    (:class:`abs_stack.domains.DomainLease`), so a benchmark never shares a DDS domain with a
    test run.
    """

    def __enter__(self):
        self.lease = None
        if "ROS_DOMAIN_ID" not in os.environ:
            self.lease = DomainLease.acquire()
            os.environ["ROS_DOMAIN_ID"] = str(self.lease.domain_id)
        return int(os.environ["ROS_DOMAIN_ID"])

    def __exit__(self, *exc):
        if self.lease is not None:
            self.lease.release()
            del os.environ["ROS_DOMAIN_ID"]


def run_graph(scenario_name: str, out: Path, user: dict, plots: bool = False,
              options: tuple[str, ...] = ()) -> dict:
    """One run_stack.sh run into ``out`` (replaced), with more run_stack ``options``; returns
    its summary.json plus the wall time of the whole command (start-up and recording included)
    as ``command_wall_s``.
    """
    if out.exists():
        shutil.rmtree(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    command = [str(repository() / "scripts" / "run_stack.sh"), scenario_name, "--out", str(out),
               *options]
    if not plots:
        command.append("--no-plots")
    if user:
        parameter_file = ros_args_file(user, out.parent / f"{out.name}.params.yaml")
        command += ["--ros-args-file", str(parameter_file)]
    started = time.monotonic()
    result = subprocess.run(command, capture_output=True, text=True)
    wall = time.monotonic() - started
    (out.parent / f"{out.name}.log").write_text(result.stdout + result.stderr)
    if result.returncode != 0:
        raise RuntimeError(f"run_stack.sh {scenario_name} failed ({result.returncode}): "
                           f"{result.stderr.strip()[-2000:]}")
    summary = json.loads((out / "summary.json").read_text())
    summary["command_wall_s"] = wall
    return summary
