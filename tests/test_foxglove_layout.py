"""The Foxglove layout shipped in scripts/abs_stack/config/foxglove_layout.json.

The layout (import it in Foxglove: Layouts -> Import from file, then open a run's ``bag/``) has one
Plot panel each for lambda against lambda_d, theta_hat against theta, v against R*omega, the true
and measured brake pressure, and the brake command u.  Its format is the one Foxglove exports:
``configById`` (panel id ``Type!suffix`` -> panel config), ``layout`` (the mosaic tree: a panel id
or ``{direction, first, second, splitPercentage}``), ``globalVariables``, ``userNodes``,
``playbackConfig``.  A Plot config names its series in ``paths`` (``value``: a message path
``/topic.field...``, optionally with filters ``{...}``, array slices ``[...]`` and a trailing
modifier ``.@...``; ``timestampMethod``: ``receiveTime`` or ``headerStamp``) and, for XY plots,
``xAxisPath``.

R*omega is ``/plant_state.omega.@mul(R)``: FoxQL (current Foxglove) multiplies by a constant;
the message path syntax of Foxglove Studio 1.x and Lichtblick has unary modifiers only
(``.@abs``, ``.@derivative``, ...), so the speeds panel also carries ``/plant_state.omega``
itself, disabled, to switch on in those viewers.

The path checker here strips modifiers and filters, and resolves the rest field by field on one
decoded message of the topic: on a real run's bag (graph tier) and on default messages of the
graph's own types (unit tier, which also shows that a wrong path is caught).
"""

from __future__ import annotations

import json
import numbers
import os
import re
import signal
import subprocess
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
LAYOUT = REPO / "scripts" / "abs_stack" / "config" / "foxglove_layout.json"
RUN_STACK = REPO / "scripts" / "run_stack.sh"

TOP_LEVEL_KEYS = {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"}
TIMESTAMP_METHODS = {"receiveTime", "headerStamp"}
X_AXIS_VALUES = {"timestamp", "index", "custom", "currentCustom"}
#: What the issue asks the layout to show (topic.field, modifiers stripped).
REQUIRED_SIGNALS = {
    "/plant_state.slip_ratio", "/slip_reference.slip_ratio",          # lambda vs lambda_d
    "/road_estimate.theta_hat", "/plant_state.theta",                 # theta_hat vs theta
    "/plant_state.vehicle_speed", "/plant_state.omega",               # v vs R*omega
    "/plant_state.brake_pressure", "/wheel_state.brake_pressure",     # P true, measured
    "/brake_command.pressure_rate",                                   # u
}

_REFERENCE_LINE = re.compile(r"^\s*[-+]?(\d+(\.\d*)?|\.\d+)")   # Foxglove: parseFloat(value)
_FILTER = re.compile(r"\{[^}]*\}")
_PART = re.compile(r"^(?P<name>[A-Za-z0-9_-]+)(?P<slice>\[[^\]]*\])?$")
_MUL = re.compile(r"\.@mul\((?P<factor>[^)]*)\)")


# --- the layout and its message paths ------------------------------------------------------


def load_layout() -> dict:
    return json.loads(LAYOUT.read_text(encoding="utf-8"))


def panel_type(panel_id: str) -> str:
    """``Plot!slip`` -> ``Plot`` (Foxglove's getPanelTypeFromId)."""
    return panel_id.split("!", 1)[0]


def layout_leaves(node: Any) -> list[str]:
    """The panel ids of a mosaic tree, left to right; raises on a malformed node."""
    if isinstance(node, str):
        return [node]
    if not isinstance(node, dict) or not {"direction", "first", "second"} <= node.keys():
        raise ValueError(f"not a panel id or a split node: {node!r}")
    if node["direction"] not in ("row", "column"):
        raise ValueError(f"direction {node['direction']!r} is neither row nor column")
    split = node.get("splitPercentage", 50)
    if not (isinstance(split, numbers.Real) and 0 < split < 100):
        raise ValueError(f"splitPercentage {split!r} is not in (0, 100)")
    return layout_leaves(node["first"]) + layout_leaves(node["second"])


def is_reference_line(value: str) -> bool:
    """A numeric series value is a horizontal reference line in Foxglove, not a topic."""
    return bool(_REFERENCE_LINE.match(value))


def plot_series(layout: Mapping) -> list[tuple[str, dict]]:
    """(panel id, series) for every message path a Plot panel names: its ``paths`` (enabled or
    not) and its ``xAxisPath``; reference lines left out."""
    series = []
    for panel_id, config in layout["configById"].items():
        if panel_type(panel_id) != "Plot":
            continue
        series += [(panel_id, path) for path in config.get("paths", [])]
        if config.get("xAxisPath"):
            series.append((panel_id, config["xAxisPath"]))
    return [(panel_id, s) for panel_id, s in series if not is_reference_line(s["value"])]


def split_message_path(path: str) -> tuple[str, tuple[tuple[str, bool], ...]]:
    """``/topic.a{x==1}.b[0].@mul(2)`` -> (``/topic``, ((``a``, False), (``b``, True))): the
    modifier (everything from the first ``.@``) and filters stripped, each field with whether it
    is sliced.  Raises ValueError on a path this checker cannot read."""
    base = _FILTER.sub("", path.split(".@", 1)[0])
    topic, _, rest = base.partition(".")
    if not re.fullmatch(r"(/[A-Za-z0-9_-]+)+", topic):
        raise ValueError(f"topic {topic!r} is not an absolute ROS topic name")
    parts = []
    for part in rest.split(".") if rest else []:
        match = _PART.match(part)
        if not match:
            raise ValueError(f"field {part!r} is not a field name (with an optional [slice])")
        parts.append((match["name"], match["slice"] is not None))
    return topic, tuple(parts)


def resolve(message: Any, parts: tuple[tuple[str, bool], ...]) -> Any:
    """The value at ``parts`` of a decoded message; raises LookupError naming the first part
    that does not resolve (a slice resolves on the array's first element)."""
    value = message
    for name, sliced in parts:
        fields = getattr(value, "__dataclass_fields__", None)
        if fields is None:
            raise LookupError(f"{type(value).__name__} is not a message, it has no field {name!r}")
        if name not in fields:
            raise LookupError(f"{type(value).__name__} has no field {name!r}")
        value = getattr(value, name)
        if sliced:
            if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
                raise LookupError(f"{name!r} is not an array")
            if len(value) == 0:
                raise LookupError(f"{name!r} is an empty array here")
            value = value[0]
    return value


def is_plottable(value: Any) -> bool:
    return isinstance(value, (bool, np.bool_, numbers.Real))


def path_problems(series: list[tuple[str, dict]], samples: Mapping[str, Any]) -> list[str]:
    """What is wrong with each series against ``samples`` (topic -> one decoded message): an
    unreadable path, a topic not there, a field that does not resolve or is not a number, a
    ``headerStamp`` series on a message without ``header.stamp``.  Empty when all is well."""
    problems = []
    for panel_id, s in series:
        path = s["value"]
        where = f"{panel_id}: {path!r}"
        try:
            topic, parts = split_message_path(path)
        except ValueError as error:
            problems.append(f"{where}: {error}")
            continue
        if topic not in samples:
            problems.append(f"{where}: topic {topic} not in the bag ({', '.join(sorted(samples))})")
            continue
        try:
            value = resolve(samples[topic], parts)
        except LookupError as error:
            problems.append(f"{where}: {error}")
            continue
        if not is_plottable(value):
            problems.append(f"{where}: {type(value).__name__} is not a number")
        if s.get("timestampMethod") == "headerStamp":
            try:
                resolve(samples[topic], (("header", False), ("stamp", False)))
            except LookupError:
                problems.append(f"{where}: headerStamp, but {topic} has no header.stamp")
    return problems


# --- messages to check against -------------------------------------------------------------


def first_messages(bag: Path) -> dict[str, Any]:
    """The first message of every topic of a bag, decoded with rosbags (no type registration:
    the MCAP embeds the schemas)."""
    from rosbags.highlevel import AnyReader

    samples: dict[str, Any] = {}
    with AnyReader([bag]) as reader:
        for connection, _, raw in reader.messages():
            if connection.topic not in samples:
                samples[connection.topic] = reader.deserialize(raw, connection.msgtype)
    return samples


def default_message(typestore, msgtype: str) -> Any:
    """An instance of ``msgtype`` with every field zero, empty or false."""
    from rosbags.interfaces import Nodetype

    fields = {}
    for name, (nodetype, detail) in typestore.fielddefs[msgtype][1]:
        if nodetype == Nodetype.NAME:
            fields[name] = default_message(typestore, detail)
        elif nodetype == Nodetype.BASE:
            fields[name] = {"string": "", "bool": False}.get(detail[0],
                                                             0.0 if "float" in detail[0] else 0)
        else:
            fields[name] = []
    return typestore.types[msgtype](**fields)


@lru_cache(maxsize=1)
def schema_samples() -> dict[str, Any]:
    """topic -> a default message of its type, for every topic of the graph (abs_graph.topology,
    types from abs_msgs' .msg files): the layout checked against the definitions, no run."""
    from abs_graph.topology import TOPICS
    from abs_stack.bag_types import graph_typestore

    store = graph_typestore()
    return {("" if t.name.startswith("/") else "/") + t.name: default_message(store, t.ros_type)
            for t in TOPICS}


def run_stack(out: Path, *args: str, timeout: float = 240.0) -> subprocess.CompletedProcess:
    """scripts/run_stack.sh in its own session; on a timeout the whole group (run_stack and its
    node processes) is killed, not run_stack alone as subprocess.run would."""
    process = subprocess.Popen([str(RUN_STACK), *args, "--out", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    try:
        stdout, stderr = process.communicate(timeout=timeout)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.communicate()
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


# --- tests ---------------------------------------------------------------------------------


@pytest.mark.unit
def test_layout_is_well_formed():
    layout = load_layout()
    assert TOP_LEVEL_KEYS <= layout.keys()
    leaves = layout_leaves(layout["layout"])
    assert len(leaves) == len(set(leaves)), f"a panel appears twice in the tree: {leaves}"
    assert set(leaves) == set(layout["configById"]), "tree and configById name different panels"
    for panel_id, config in layout["configById"].items():
        assert re.fullmatch(r"[A-Za-z0-9 ]+![A-Za-z0-9_-]+", panel_id), panel_id
        assert panel_type(panel_id) == "Plot", panel_id
        assert config.get("foxglovePanelTitle"), f"{panel_id} has no title"
        assert config["xAxisVal"] in X_AXIS_VALUES, panel_id
        paths = config.get("paths")
        assert isinstance(paths, list) and paths, f"{panel_id} plots nothing"
        assert any(p["enabled"] for p in paths), f"{panel_id} has no enabled series"
        for path in paths:
            assert isinstance(path["value"], str) and path["value"], panel_id
            assert isinstance(path["enabled"], bool), panel_id
            assert path["timestampMethod"] in TIMESTAMP_METHODS, panel_id


@pytest.mark.unit
def test_layout_plots_what_the_issue_asks_for():
    named = set()
    for _, s in plot_series(load_layout()):
        topic, parts = split_message_path(s["value"])
        named.add(".".join([topic, *(name for name, _ in parts)]))
    assert REQUIRED_SIGNALS <= named, REQUIRED_SIGNALS - named


@pytest.mark.unit
def test_r_omega_uses_the_plants_wheel_radius():
    """The R of ``.@mul(R)`` (and of the panel title) is the plant's rolling radius."""
    from abs_plant.quarter_car import VehicleParameters

    radius = VehicleParameters().wheel_radius_m
    layout = load_layout()
    factors = [(panel_id, float(m["factor"])) for panel_id, s in plot_series(layout)
               if s["value"].startswith("/plant_state.omega.@")
               for m in [_MUL.search(s["value"])] if m]
    assert factors, "no series plots R*omega"
    for panel_id, factor in factors:
        assert factor == radius, f"{panel_id}: R = {factor}, the plant's is {radius}"
        assert f"R = {radius:g} m" in layout["configById"][panel_id]["foxglovePanelTitle"]


@pytest.mark.unit
@pytest.mark.parametrize("path, expected", [
    ("/plant_state.slip_ratio", ("/plant_state", (("slip_ratio", False),))),
    ("/plant_state.omega.@mul(0.25)", ("/plant_state", (("omega", False),))),
    ("/plant_state.omega.@derivative", ("/plant_state", (("omega", False),))),
    ("/road_estimate{valid==true}.theta_hat", ("/road_estimate", (("theta_hat", False),))),
    ("/diagnostics.status[0].level", ("/diagnostics", (("status", True), ("level", False)))),
    ("/ns/wheel_state.header.stamp.sec",
     ("/ns/wheel_state", (("header", False), ("stamp", False), ("sec", False)))),
])
def test_split_message_path_strips_modifiers_and_filters(path, expected):
    assert split_message_path(path) == expected


@pytest.mark.unit
def test_layout_paths_resolve_on_the_message_definitions():
    assert path_problems(plot_series(load_layout()), schema_samples()) == []


@pytest.mark.unit
@pytest.mark.parametrize("wrong, reason", [
    ("/plant_state.slip", "no field 'slip'"),                    # misspelt field
    ("/plant_state.lambda_d", "no field 'lambda_d'"),            # a field of another topic
    ("/slip_referense.slip_ratio", "not in the bag"),            # misspelt topic
    ("/plant_state.header", "is not a number"),                  # a message, not a number
    ("/plant_state.header.stamp.secs", "no field 'secs'"),       # the ROS 1 name
    ("/road_estimate{valid==true}.theta", "no field 'theta'"),   # filter stripped, field wrong
    ("/brake_command.pressure_rate[0]", "not an array"),         # a slice of a scalar
    ("/clock.clock.sec", "has no header.stamp"),                 # headerStamp on /clock
    ("plant_state.slip_ratio", "not an absolute ROS topic name"),
])
def test_a_wrong_path_is_caught(wrong, reason):
    """The checker the graph test uses finds a made-up wrong path among the layout's own (which
    all pass), so that check is not vacuous."""
    series = plot_series(load_layout())
    problems = path_problems(
        series + [("Plot!made_up", {"value": wrong, "enabled": True,
                                    "timestampMethod": "headerStamp"})],
        schema_samples())
    assert len(problems) == 1, problems
    assert problems[0].startswith(f"Plot!made_up: {wrong!r}: ") and reason in problems[0]


@pytest.mark.graph
def test_every_layout_path_resolves_in_a_recorded_bag(tmp_path, ros_domain):
    out = tmp_path / "run"
    result = run_stack(out, "dry", "--no-plots")
    assert result.returncode == 0, f"run_stack failed:\n{result.stdout}\n{result.stderr}"
    samples = first_messages(out / "bag")
    series = plot_series(load_layout())
    named_topics = {split_message_path(s["value"])[0] for _, s in series}
    assert named_topics <= samples.keys(), named_topics - samples.keys()
    assert path_problems(series, samples) == []
    # The run starts free rolling (omega = v / R): the layout's R*omega is v on the first sample.
    plant = samples["/plant_state"]
    for _, s in series:
        match = _MUL.search(s["value"])
        if s["value"].startswith("/plant_state.omega.@") and match:
            assert float(match["factor"]) * plant.omega == pytest.approx(plant.vehicle_speed)
