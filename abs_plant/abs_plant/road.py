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
      pressure_noise_std_bar: 0.5         # white noise on the measured brake pressure
      vehicle_speed: false                # no speed sensor: wheel_state.vehicle_speed = NaN
      accelerometer: {bias_m_s2: 0.1, noise_std_m_s2: 0.05}   # longitudinal, per sample
      seed: 1
    vehicle:                  # optional: the plant's true constants (VehicleParameters names)
      brake_gain_nm_per_bar: 21.25
      tire.sigma0_per_m: 181.54
    brake:                    # optional: the brake actuator (default: obeys at once)
      lag_s: 0.010            # first-order lag tau of the applied pressure rate, s
      delay_s: 0.002          # transport delay, s (a whole number of samples of the run)

The ``vehicle`` block is the plant's truth only (issue 16, "truth separate from belief"): the
estimator, mapping and controller never read the scenario; they keep their own parameters.

The shipped roads live in ``abs_plant/scenarios/`` and are loaded by name; anything else is a
path.  Every error names the offending field.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

from types import MappingProxyType
from typing import Iterable, Mapping

import numpy as np
import yaml

DEFAULT_INITIAL_SPEED_M_S = 33.33

#: The plant parameter names a scenario's ``vehicle`` block may set (VehicleParameters.as_dict()
#: names; kept here as data so that road.py does not import the plant model).
VEHICLE_FIELDS = (
    "mass_kg", "wheel_radius_m", "wheel_inertia_kg_m2", "normal_force_n",
    "brake_gain_nm_per_bar", "wheel_viscous_damping_nms", "pressure_max_bar",
    "pressure_rate_max_bar_s", "tire.sigma0_per_m", "tire.sigma1_s_per_m",
    "tire.sigma2_s_per_m", "tire.mu_coulomb", "tire.mu_static", "tire.stribeck_speed_m_s",
    "tire.kappa_per_m", "tire.patch_length_m")


class ScenarioError(ValueError):
    """A scenario that cannot be loaded; the message names the scenario and the field."""


@dataclass(frozen=True)
class AccelerometerModel:
    """A longitudinal accelerometer: a_x = mean dv/dt over the sample's period + bias + noise.

    Attributes:
        bias_m_s2: constant bias, m/s^2.
        noise_std_m_s2: standard deviation of white Gaussian noise per sample, m/s^2.
    """

    bias_m_s2: float = 0.0
    noise_std_m_s2: float = 0.0


@dataclass(frozen=True)
class BrakeModel:
    """The brake actuator between the command and the caliper.

    The command u_cmd (bar/s, clipped to +-U_max) reaches the hydraulics ``delay_s`` later, and
    the applied pressure rate u_a follows it through a first-order lag,
    tau*du_a/dt = u_cmd(t - delay) - u_a; P integrates u_a within [0, P_max] as before.

    Attributes:
        lag_s: the lag's time constant tau, s (0: u_a = the delayed command).
        delay_s: transport delay, s; a whole number of sample periods (checked by the plant).
    """

    lag_s: float = 0.0
    delay_s: float = 0.0

    def delay_samples(self, period_s: float) -> int:
        """The delay in whole samples of ``period_s``; ValueError if it is not whole."""
        samples = round(self.delay_s / period_s)
        if abs(samples * period_s - self.delay_s) > 1e-9 * max(period_s, self.delay_s):
            raise ValueError(f"scenario field 'brake.delay_s' = {self.delay_s} s is not a whole "
                             f"number of sample periods ({period_s} s)")
        return samples


@dataclass(frozen=True)
class SensorModel:
    """Optional measurement models of the wheel_state topic (all off by default).

    Attributes:
        omega_noise_std_rad_s: standard deviation of white Gaussian noise on omega, rad/s.
        encoder_teeth: teeth of the toothed wheel; 0 means an ideal omega sensor.  With N teeth
            omega is measured from the time between the last two tooth edges and held until the
            next edge (what a wheel-speed sensor does).
        vehicle_speed_noise_std_m_s: standard deviation of noise on the vehicle speed, m/s.
        pressure_noise_std_bar: standard deviation of white noise on the measured pressure, bar.
        vehicle_speed: False for a car without a speed sensor (wheel_state.vehicle_speed NaN).
        accelerometer: the longitudinal accelerometer, or None (the imu topic says "no data").
        seed: seed of the noise generators (runs are reproducible).
    """

    omega_noise_std_rad_s: float = 0.0
    encoder_teeth: int = 0
    vehicle_speed_noise_std_m_s: float = 0.0
    pressure_noise_std_bar: float = 0.0
    vehicle_speed: bool = True
    accelerometer: AccelerometerModel | None = None
    seed: int = 0

    @property
    def ideal(self) -> bool:
        """No noise and no encoder on omega, P and v (the accelerometer is not looked at)."""
        return (self.omega_noise_std_rad_s == 0.0 and self.encoder_teeth == 0
                and self.vehicle_speed_noise_std_m_s == 0.0
                and self.pressure_noise_std_bar == 0.0)


@dataclass(frozen=True)
class RoadSegment:
    """theta applies from ``from_x_m`` (m of travelled distance) to the next segment."""

    from_x_m: float
    theta: float


@dataclass(frozen=True)
class Scenario:
    """A braking run: road theta(x), initial speed, sensor models, the plant's true vehicle
    (``vehicle``: plant parameter name -> value, read-only; empty = the plant's own parameters)
    and its brake actuator.
    """

    name: str
    road: tuple[RoadSegment, ...]
    initial_speed_m_s: float = DEFAULT_INITIAL_SPEED_M_S
    sensors: SensorModel = field(default_factory=SensorModel)
    description: str = ""
    # Left out of the hash (a mapping has none; equal scenarios still hash equal).
    vehicle: Mapping[str, float] = field(default_factory=dict, hash=False)
    brake: BrakeModel = field(default_factory=BrakeModel)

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
        object.__setattr__(self, "vehicle", MappingProxyType(dict(self.vehicle)))

    def __reduce__(self):
        # A mappingproxy does not pickle: rebuild from a plain dict (benchmark workers get
        # scenarios through multiprocessing).
        return (Scenario, (self.name, self.road, self.initial_speed_m_s, self.sensors,
                           self.description, dict(self.vehicle), self.brake))

    def theta_at(self, distance_m: float) -> float:
        """Road parameter theta at travelled distance x (m)."""
        if len(self.road) == 1:
            return self.road[0].theta   # a uniform road: no search, every sample
        index = bisect.bisect_right(self.road_starts_m, distance_m) - 1
        return self.road[max(index, 0)].theta


_TOP_KEYS = {"name", "description", "v0", "road", "sensors", "vehicle", "brake"}
_SEGMENT_KEYS = {"from_x", "theta"}
_SENSOR_KEYS = {"omega_noise_std_rad_s", "encoder_teeth", "vehicle_speed_noise_std_m_s",
                "pressure_noise_std_bar", "vehicle_speed", "accelerometer", "seed"}
_BRAKE_KEYS = {"lag_s", "delay_s"}
_ACCELEROMETER_KEYS = {"bias_m_s2", "noise_std_m_s2"}
#: Shipped scenarios whose name ends so carry the field vehicle (issue 16).
FIELD_SUFFIX = "_field"


def shipped_scenario_names() -> list[str]:
    """Names of the scenarios shipped with the package, sorted."""
    folder = resources.files("abs_plant") / "scenarios"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def report_scenario_names() -> list[str]:
    """The shipped scenarios of the report (perfect knowledge: no ``*_field`` ones), sorted."""
    return [name for name in shipped_scenario_names() if not name.endswith(FIELD_SUFFIX)]


def field_scenario_names() -> list[str]:
    """The shipped ``*_field`` scenarios (the issue 16 field vehicle), sorted."""
    return [name for name in shipped_scenario_names() if name.endswith(FIELD_SUFFIX)]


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
        for key in ("omega_noise_std_rad_s", "vehicle_speed_noise_std_m_s",
                    "pressure_noise_std_bar"):
            if key in raw:
                values[key] = _non_negative(raw[key], f"sensors.{key}", origin)
        if "vehicle_speed" in raw:
            if not isinstance(raw["vehicle_speed"], bool):
                raise ScenarioError(f"{origin}: field 'sensors.vehicle_speed' must be true or "
                                    f"false, got {raw['vehicle_speed']!r}")
            values["vehicle_speed"] = raw["vehicle_speed"]
        if raw.get("accelerometer") is not None:
            accelerometer = _mapping(raw["accelerometer"], "sensors.accelerometer", origin,
                                     _ACCELEROMETER_KEYS)
            values["accelerometer"] = AccelerometerModel(
                bias_m_s2=_number(accelerometer.get("bias_m_s2", 0.0),
                                  "sensors.accelerometer.bias_m_s2", origin),
                noise_std_m_s2=_non_negative(accelerometer.get("noise_std_m_s2", 0.0),
                                             "sensors.accelerometer.noise_std_m_s2", origin))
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
                    description=description, vehicle=_vehicle(data.get("vehicle"), origin),
                    brake=_brake(data.get("brake"), origin))


def _non_negative(value, where: str, origin: str) -> float:
    number = _number(value, where, origin)
    if number < 0.0:
        raise ScenarioError(f"{origin}: field '{where}' must be >= 0, got {number}")
    return number


def _vehicle(raw, origin: str) -> dict[str, float]:
    """The ``vehicle`` block: plant parameter name -> value (> 0 except the dampings)."""
    if raw is None:
        return {}
    if isinstance(raw, dict) and isinstance(raw.get("tire"), dict):
        # The nested form of a ROS parameter file: vehicle: {tire: {sigma0_per_m: ...}}.
        raw = {**{k: v for k, v in raw.items() if k != "tire"},
               **{f"tire.{k}": v for k, v in raw["tire"].items()}}
    raw = _mapping(raw, "vehicle", origin, set(VEHICLE_FIELDS))
    values = {}
    for name in VEHICLE_FIELDS:
        if name in raw:
            values[name] = _non_negative(raw[name], f"vehicle.{name}", origin)
    return values


def _brake(raw, origin: str) -> BrakeModel:
    if raw is None:
        return BrakeModel()
    raw = _mapping(raw, "brake", origin, _BRAKE_KEYS)
    return BrakeModel(**{key: _non_negative(raw[key], f"brake.{key}", origin)
                         for key in sorted(_BRAKE_KEYS) if key in raw})


def perfect_knowledge_twin(scenario: Scenario) -> Scenario:
    """The yardstick of a field scenario (issue 16): the same road, v0, true vehicle and brake,
    with ideal sensors (no noise, no encoder), the speed sensor on and, if the scenario has an
    accelerometer, an ideal one (bias 0, noise 0).  Pair it with :func:`belief_of_truth`.
    """
    accelerometer = None if scenario.sensors.accelerometer is None else AccelerometerModel()
    return replace(scenario, name=f"{scenario.name}_perfect_knowledge",
                   sensors=SensorModel(accelerometer=accelerometer),
                   vehicle=dict(scenario.vehicle))


def belief_of_truth(scenario: Scenario,
                    declared: Mapping[str, Iterable[str]]) -> dict[str, dict[str, float]]:
    """Parameter overrides that tell the ABS the plant's truth (the perfect-knowledge run).

    Args:
        scenario: the scenario to run; its ``vehicle`` block and its wheel sensor's
            ``encoder_teeth`` are the truth.
        declared: {node name: the parameter names it declares} of the ABS nodes (e.g.
            :func:`abs_stack.runs.one_process.graph_parameters` without the plant).

    Returns:
        {node name: {parameter name: true value}} for every vehicle value a node declares
        under its own name, and for every parameter whose last dotted part is
        ``encoder_teeth`` (the estimator's ``fusion.encoder_teeth``); the ``user`` shape of
        graph_parameters, a node that declares none gets an empty dict.
    """
    truth = {}
    for node, names in declared.items():
        values = {name: value for name, value in scenario.vehicle.items() if name in names}
        values.update({name: scenario.sensors.encoder_teeth for name in names
                       if name.rsplit(".", 1)[-1] == "encoder_teeth"})
        truth[node] = values
    return truth
