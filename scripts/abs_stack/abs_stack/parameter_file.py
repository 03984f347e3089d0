"""The one parameter file of a run: every node's shipped defaults, the graph's wiring, the
scenario, then the user's ``--ros-args-file`` on top.

run_stack writes it to DIR/params.yaml and hands it to every node; the one-process loop builds
its cores from the same values (:func:`abs_stack.runs.one_process.graph_parameters`), which is
why a run there reproduces a graph run.  No rclpy.
"""

from __future__ import annotations

import difflib
from pathlib import Path

import yaml

from abs_graph import topology
from abs_stack.processes import shipped_parameters


class UsageError(Exception):
    """Bad input from the user: reported in one line, exit code 2."""


def _merge(base: dict, extra: dict) -> dict:
    merged = dict(base)
    for key, value in extra.items():
        merged[key] = _merge(merged[key], value) if isinstance(value, dict) and \
            isinstance(merged.get(key), dict) else value
    return merged


def flatten_parameters(section: dict, prefix: str = "") -> dict:
    """ROS parameter names of a nested ``ros__parameters`` mapping: {"tire": {"kappa_per_m": 1}}
    -> {"tire.kappa_per_m": 1} (how rclpy names nested YAML keys).
    """
    flat = {}
    for key, value in section.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten_parameters(value, name + "."))
        else:
            flat[name] = value
    return flat


#: Parameters rclpy declares on every node itself (not in a shipped file); qos_overrides.* are
#: read by publishers and subscriptions that allow them.
RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")
RCLPY_PARAMETER_PREFIXES = ("qos_overrides.",)


def check_user_parameters(user: dict, shipped: dict | None = None) -> None:
    """Refuse a parameter no node of the graph has (a typo would otherwise run the defaults
    without a word: a node ignores parameters it did not declare).

    Args:
        user: {node name or "/**": {parameter: value}}, nested or dotted names.
        shipped: {node name: ros__parameters} to check against; the shipped files by default.

    Raises:
        UsageError: naming the node, the parameter and the closest known names.
    """
    if shipped is None:
        shipped = {node.name: shipped_parameters(node) for node in topology.NODES}
    known = {node: set(flatten_parameters(values)) for node, values in shipped.items()}
    for node, values in user.items():
        names = set().union(*known.values()) if node == "/**" else known.get(node, set())
        for name in flatten_parameters(values):
            if name in names or name in RCLPY_PARAMETERS \
                    or name.startswith(RCLPY_PARAMETER_PREFIXES):
                continue
            close = difflib.get_close_matches(name, sorted(names), n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            where = "any node" if node == "/**" else f"node '{node}'"
            raise UsageError(f"unknown parameter '{name}' for {where}{hint}")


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
    known = set(topology.NODES_BY_NAME) | {"/**"}
    parameters = {}
    for node, section in data.items():
        name = str(node).lstrip("/") if node != "/**" else node
        if name not in known:
            raise UsageError(f"--ros-args-file {path}: unknown node '{node}' "
                             f"(nodes: {', '.join(sorted(known))})")
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise UsageError(f"--ros-args-file {path}: '{node}' needs a ros__parameters mapping")
        parameters[name] = section["ros__parameters"]
    try:
        check_user_parameters(parameters)
    except UsageError as error:
        raise UsageError(f"--ros-args-file {path}: {error}") from error
    return parameters


#: A run's input watchdog (abs_graph.watchdog), s: a node downstream of the plant that hears
#: nothing for this long after its first input ends with exit code 1.  Above the plant's 2 s
#: command time-out, after which a live plant re-sends its sample; low enough that the ABS side
#: of a graph split across hosts ends well within 10 s of losing the link.
RUN_INPUT_TIMEOUT_S = 5.0

#: Files in the run folder that nodes write: (node, parameter) -> file name.  They hold wall-time
#: figures, so they stay out of the bag, whose values are sim-time only.
RUN_FILES = {("plant", "timing_file"): "plant_timing.json",
             ("recorder", "progress_file"): "progress.json"}


def run_parameters(scenario_file: Path, user: dict, run_folder: Path | None = None) -> dict:
    """The one parameter file of the run (see the module docstring): for every node of the
    graph its shipped defaults, the start-up match counts of :func:`abs_graph.topology.
    start_up_wiring`, the scenario, the input watchdog (:data:`RUN_INPUT_TIMEOUT_S`) and,
    given the run folder, the :data:`RUN_FILES` in it, then the user's file.  Every node of the
    graph is in it, also when run_stack starts only some (``--only``): the others run elsewhere
    and the match counts include them.

    Raises:
        UsageError: ``user`` names a parameter no node has (:func:`check_user_parameters`).
    """
    wiring = topology.start_up_wiring()
    sections = {}
    for node in topology.NODES:
        sections[node.name] = _merge(shipped_parameters(node), wiring[node.name])
    check_user_parameters(user, sections)
    sections["plant"]["scenario"] = str(scenario_file)
    for values in sections.values():
        if "input_timeout_s" in values:
            values["input_timeout_s"] = RUN_INPUT_TIMEOUT_S
    if run_folder is not None:
        for (node, parameter), name in RUN_FILES.items():
            sections[node][parameter] = str(run_folder / name)
    for node in sections:
        sections[node] = _merge(sections[node], user.get("/**", {}))
        sections[node] = _merge(sections[node], user.get(node, {}))
    return {node: {"ros__parameters": values} for node, values in sections.items()}
