"""Run summary: one line and summary.json for a recorded run (rosbag2 MCAP bag).

    summary BAG_DIR --scenario NAME_OR_PATH [--params PARAMS_YAML] [--json OUT]
            [--namespace NS] [--wall-s S]

prints one line (:func:`summary_line`) and, with ``--json``, writes the summary dictionary
(:func:`abs_stack.runs.metrics.summarize`, whose docstring defines every metric).  With
``--params`` (a run folder's params.yaml) the summary also records the run's truth and belief
(:func:`truth_and_belief`) and the ideal stop uses the true vehicle.  Exit status 2 for a bag
that cannot be read or a scenario that cannot be loaded.  ROS-free (no rclpy).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np
import yaml

from abs_plant.quarter_car import VehicleParameters
from abs_plant.road import Scenario, load_scenario
from abs_stack.bag_reader import BagError, read_run
from abs_stack.parameter_file import flatten_parameters
from abs_stack.runs.metrics import summarize


def _json_ready(value):
    """NaN and inf -> None (JSON has neither), numpy scalars -> Python, recursively."""
    if isinstance(value, dict):
        return {str(key): _json_ready(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(item) for item in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def summary_json(summary: dict) -> str:
    """The summary as JSON text: sorted keys, floats as they are, NaN/inf as null."""
    return json.dumps(_json_ready(summary), sort_keys=True, indent=2, allow_nan=False) + "\n"


def write_summary(run_dir: str | Path, summary: dict) -> Path:
    """Write ``run_dir/summary.json`` (see :func:`summary_json`); returns its path."""
    path = Path(run_dir) / "summary.json"
    path.write_text(summary_json(summary))
    return path


#: The nodes whose vehicle parameters are the ABS's belief (what the car's ABS was told).
BELIEF_NODES = ("estimator", "mapping", "controller")


def node_parameters(params_file: str | Path) -> dict[str, dict]:
    """{node name: {flat parameter name: value}} of a run folder's params.yaml (nested YAML
    keys joined with dots, as rclpy names them).
    """
    sections = yaml.safe_load(Path(params_file).read_text()) or {}
    return {node: flatten_parameters((section or {}).get("ros__parameters", {}))
            for node, section in sections.items() if isinstance(section, dict)}


def true_vehicle(scenario: Scenario, plant_parameters: dict) -> VehicleParameters:
    """The plant's true vehicle: its parameters with the scenario's ``vehicle`` block applied
    (what abs_plant.simulation.PlantRun integrates).
    """
    return VehicleParameters().with_values_from(plant_parameters).with_overrides(
        **scenario.vehicle)


def truth_and_belief(scenario: Scenario, parameters: dict[str, dict]) -> dict:
    """summary.json's ``truth`` and ``belief`` of a run.

    Args:
        scenario: the scenario the run drove.
        parameters: :func:`node_parameters` of the run.

    Returns:
        ``{"truth": {"vehicle": {name: value}, "vehicle_overrides": the scenario's block,
        "brake": {lag_s, delay_s}, "sensors": {...}}, "belief": {node: {name: value}}}``: the
        plant's vehicle (VehicleParameters.as_dict() names), its actuator and sensors; for each
        ABS node the vehicle parameters it declares, as the run gave them.
    """
    vehicle_names = set(VehicleParameters().as_dict())
    return {
        "truth": {"vehicle": true_vehicle(scenario, parameters.get("plant", {})).as_dict(),
                  "vehicle_overrides": dict(scenario.vehicle),
                  "brake": dataclasses.asdict(scenario.brake),
                  "sensors": dataclasses.asdict(scenario.sensors)},
        "belief": {node: {name: value for name, value in parameters.get(node, {}).items()
                          if name in vehicle_names}
                   for node in BELIEF_NODES if node in parameters},
    }


def _number(value, spec: str, unit: str = "") -> str:
    return "n/a" if value is None else f"{value:{spec}}{unit}"


def summary_line(summary: dict) -> str:
    """One human line, e.g. ``dry: stopped in 1.43 s / 26.9 m (ideal 24.6 m, 1.09x), slip RMS
    0.004, locked 0.00 s, theta_hat 0.425, 1426 steps, 1850 steps/s``.
    """
    verb = {"stopped": "stopped in", "time_limit": "time limit after",
            "error": "aborted after"}.get(summary["end_reason"], "ended after")
    ratio = summary["stop_distance_ratio"]
    line = (f"{summary['scenario']}: {verb} {_number(summary['stop_time_s'], '.2f', ' s')} / "
            f"{_number(summary['stop_distance_m'], '.1f', ' m')} "
            f"(ideal {summary['ideal_stop_distance_m']:.1f} m"
            f"{'' if ratio is None else f', {ratio:.2f}x'}), "
            f"slip RMS {_number(summary['slip_rms_error'], '.3f')}, "
            f"locked {_number(summary['locked_time_s'], '.2f', ' s')}, "
            f"theta_hat {_number(summary['theta_hat_final'], '.3f')}, {summary['steps']} steps")
    if summary["steps_per_s"] is not None:
        line += f", {summary['steps_per_s']:.0f} steps/s"
    if summary["end_reason"] == "error":
        line += f" ({summary['end_detail']})"
    return line


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Summarise a recorded ABS run (one line).")
    parser.add_argument("bag", help="rosbag2 directory of the run")
    parser.add_argument("--scenario", required=True,
                        help="shipped scenario name or scenario .yaml path the run drove")
    parser.add_argument("--params", default=None,
                        help="the run's params.yaml: record its truth and belief")
    parser.add_argument("--json", default=None, help="also write the summary to this JSON file")
    parser.add_argument("--namespace", default=None, help="namespace of the graph's topics")
    parser.add_argument("--wall-s", type=float, default=None,
                        help="wall time of the run, s (gives steps/s)")
    args = parser.parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
        parameters = node_parameters(args.params) if args.params else None
        truth = None if parameters is None else true_vehicle(scenario, parameters.get("plant", {}))
        summary = summarize(read_run(args.bag, args.namespace), scenario, args.wall_s, truth)
        if parameters is not None:
            summary.update(truth_and_belief(scenario, parameters))
    except (BagError, ValueError, OSError, yaml.YAMLError) as error:
        # ScenarioError is a ValueError
        print(f"summary: {error}", file=sys.stderr)
        return 2
    if args.json:
        Path(args.json).write_text(summary_json(summary))
    print(summary_line(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
