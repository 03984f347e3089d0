"""Braking scenarios: the road parameter theta as a function of travelled distance, v0, sensors.

A scenario is a YAML file (docs/design.md §2)::

    name: dry_to_ice
    v0: 33.33                 # m/s, optional (default: the pinned 33.33)
    road:                     # theta(x), piecewise constant in travelled distance x (m)
      - {from_x: 0.0,  theta: 0.425}
      - {from_x: 10.0, theta: 8.0}
    sensors:                  # optional; every model is off by default
      omega_noise_std_rad_s: 0.05
      encoder_teeth: 48
      vehicle_speed_noise_std_m_s: 0.1
      seed: 1

The shipped roads live in ``abs_plant/scenarios/`` and are loaded by name; anything else is a
path.  Every error names the offending field.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

DEFAULT_INITIAL_SPEED_M_S = 33.33


class ScenarioError(ValueError):
    """A scenario that cannot be loaded; the message names the scenario and the field."""


@dataclass(frozen=True)
class SensorModel:
    """Optional measurement models of the wheel_state topic (all off by default).

    Attributes:
        omega_noise_std_rad_s: standard deviation of white Gaussian noise on omega, rad/s.
        encoder_teeth: teeth of the toothed wheel; 0 means an ideal omega sensor.  With N teeth
            omega is measured from the time between the last two tooth edges and held until the
            next edge (what a wheel-speed sensor does).
        vehicle_speed_noise_std_m_s: standard deviation of noise on the vehicle speed, m/s.
        seed: seed of the noise generator (runs are reproducible).
    """

    omega_noise_std_rad_s: float = 0.0
    encoder_teeth: int = 0
    vehicle_speed_noise_std_m_s: float = 0.0
    seed: int = 0

    @property
    def ideal(self) -> bool:
        return (self.omega_noise_std_rad_s == 0.0 and self.encoder_teeth == 0
                and self.vehicle_speed_noise_std_m_s == 0.0)


@dataclass(frozen=True)
class RoadSegment:
    """theta applies from ``from_x_m`` (m of travelled distance) to the next segment."""

    from_x_m: float
    theta: float


@dataclass(frozen=True)
class Scenario:
    """A braking run: road theta(x), initial speed, sensor models."""

    name: str
    road: tuple[RoadSegment, ...]
    initial_speed_m_s: float = DEFAULT_INITIAL_SPEED_M_S
    sensors: SensorModel = field(default_factory=SensorModel)
    description: str = ""

    #: The road as arrays (read-only), for theta_at and the plant's compiled sub-steps: each
    #: segment's from_x, m (sorted), and its theta.
    road_starts_m: np.ndarray = field(init=False, repr=False, compare=False)
    road_thetas: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if not self.road:  # the compiled sub-steps read road_thetas[0] unchecked
            raise ValueError(f"scenario '{self.name}': the road has no segment")
        for name, values in (("road_starts_m", [s.from_x_m for s in self.road]),
                             ("road_thetas", [s.theta for s in self.road])):
            array = np.array(values, dtype=float)
            array.flags.writeable = False
            object.__setattr__(self, name, array)

    def theta_at(self, distance_m: float) -> float:
        """Road parameter theta at travelled distance x (m)."""
        if len(self.road) == 1:
            return self.road[0].theta   # a uniform road: no search, every sample
        index = bisect.bisect_right(self.road_starts_m, distance_m) - 1
        return self.road[max(index, 0)].theta


_TOP_KEYS = {"name", "description", "v0", "road", "sensors"}
_SEGMENT_KEYS = {"from_x", "theta"}
_SENSOR_KEYS = {"omega_noise_std_rad_s", "encoder_teeth", "vehicle_speed_noise_std_m_s", "seed"}


def shipped_scenario_names() -> list[str]:
    """Names of the scenarios shipped with the package, sorted."""
    folder = resources.files("abs_plant") / "scenarios"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def shipped_scenario_text(name: str) -> str:
    """The YAML text of the shipped scenario ``name`` (one of :func:`shipped_scenario_names`)."""
    return (resources.files("abs_plant") / "scenarios" / f"{name}.yaml").read_text()


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped scenario by name, or a scenario file by path.

    Raises:
        ScenarioError: unknown name (the message lists the shipped ones), unreadable or
            malformed YAML, or an invalid field (the message names it).
    """
    text_name = str(name_or_path)
    looks_like_path = text_name.endswith((".yaml", ".yml")) or "/" in text_name
    if not looks_like_path:
        names = shipped_scenario_names()
        if text_name not in names:
            raise ScenarioError(
                f"unknown scenario '{text_name}'; shipped scenarios: {', '.join(names)} "
                "(or give a path to a scenario .yaml file)")
        return parse_scenario(shipped_scenario_text(text_name), origin=text_name)
    path = Path(text_name)
    try:
        text = path.read_text()
    except OSError as error:
        raise ScenarioError(f"cannot read scenario file '{path}': {error.strerror}") from error
    return parse_scenario(text, origin=str(path))


def _number(value, where: str, origin: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{origin}: field '{where}' must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ScenarioError(f"{origin}: field '{where}' must be finite, got {value!r}")
    return number


def _mapping(value, where: str, origin: str, allowed: set[str]) -> dict:
    if not isinstance(value, dict):
        raise ScenarioError(f"{origin}: field '{where}' must be a mapping, got {value!r}")
    unknown = sorted(set(map(str, value)) - allowed)
    if unknown:
        raise ScenarioError(
            f"{origin}: unknown field '{where + '.' if where else ''}{unknown[0]}' "
            f"(allowed: {', '.join(sorted(allowed))})")
    return value


def parse_scenario(text: str, origin: str = "<scenario>") -> Scenario:
    """Validate and build a :class:`Scenario` from YAML text (see the module docstring)."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ScenarioError(f"{origin}: malformed YAML: {error}") from error
    data = _mapping(data, "", origin, _TOP_KEYS)
    if "road" not in data:
        raise ScenarioError(f"{origin}: missing field 'road' (a list of {{from_x, theta}})")
    name = data.get("name", Path(origin).stem)
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{origin}: field 'name' must be a non-empty string")
    v0 = _number(data.get("v0", DEFAULT_INITIAL_SPEED_M_S), "v0", origin)
    if v0 <= 0.0:
        raise ScenarioError(f"{origin}: field 'v0' must be > 0 m/s, got {v0}")

    road_data = data["road"]
    if not isinstance(road_data, list) or not road_data:
        raise ScenarioError(f"{origin}: field 'road' must be a non-empty list of {{from_x, theta}}")
    segments = []
    for index, item in enumerate(road_data):
        where = f"road[{index}]"
        item = _mapping(item, where, origin, _SEGMENT_KEYS)
        for key in sorted(_SEGMENT_KEYS - set(item)):
            raise ScenarioError(f"{origin}: missing field '{where}.{key}'")
        from_x = _number(item["from_x"], f"{where}.from_x", origin)
        theta = _number(item["theta"], f"{where}.theta", origin)
        if theta <= 0.0:
            raise ScenarioError(f"{origin}: field '{where}.theta' must be > 0, got {theta}")
        if index == 0 and from_x != 0.0:
            raise ScenarioError(f"{origin}: field 'road[0].from_x' must be 0, got {from_x}")
        if segments and from_x <= segments[-1].from_x_m:
            raise ScenarioError(
                f"{origin}: field '{where}.from_x' must be greater than the previous segment's "
                f"({segments[-1].from_x_m}), got {from_x}")
        segments.append(RoadSegment(from_x_m=from_x, theta=theta))

    sensors = SensorModel()
    if "sensors" in data and data["sensors"] is not None:
        raw = _mapping(data["sensors"], "sensors", origin, _SENSOR_KEYS)
        values = {}
        for key in ("omega_noise_std_rad_s", "vehicle_speed_noise_std_m_s"):
            if key in raw:
                values[key] = _number(raw[key], f"sensors.{key}", origin)
                if values[key] < 0.0:
                    raise ScenarioError(f"{origin}: field 'sensors.{key}' must be >= 0")
        for key in ("encoder_teeth", "seed"):
            if key in raw:
                if isinstance(raw[key], bool) or not isinstance(raw[key], int) or raw[key] < 0:
                    raise ScenarioError(
                        f"{origin}: field 'sensors.{key}' must be an integer >= 0, "
                        f"got {raw[key]!r}")
                values[key] = raw[key]
        sensors = SensorModel(**values)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError(f"{origin}: field 'description' must be a string")
    return Scenario(name=name, road=tuple(segments), initial_speed_m_s=v0, sensors=sensors,
                    description=description)
