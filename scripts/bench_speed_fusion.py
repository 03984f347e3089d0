#!/usr/bin/env python3
"""Accuracy of the speed fusion (abs_estimator.speed_fusion) in a closed loop without a speed
sensor, on a vehicle the ABS does not know (issue 16, docs/field_conditions.md).

    . scripts/env.sh
    python scripts/bench_speed_fusion.py [--scenarios dry,ice] [--bias 0.1,-0.2,0.2]
                                         [--brake-gain-scale 0.85] [--mass-scale 1.2]

Plant (truth): abs_plant's PlantRun with K_b x brake-gain-scale and m, F_z x mass-scale (F_z/m
stays g), a 48-tooth wheel sensor; no brake lag and no accelerometer on this branch, so the
accelerometer is made here from the true state: a_x,k = (v_k - v_{k-1})/T_s + bias + white noise
(0.05 m/s^2, seeded).  ABS (belief): Table 1.  Per sample, the graph's order: the fusion steps on
(omega, a_x); the mapping gets its theta_hat and valid; the controller (the shipped DAFC stage)
gets v_hat as its vehicle speed and tracks slip_scale * lambda_d.

Yardsticks: /true v -- the same run (same sensors, belief and fusion theta_hat), but the
controller is given the true v and the plain lambda_d (what v_hat and its probes cost); /twin --
the perfect-knowledge twin: the same plant with ideal sensors and the speed sensor
on, the ABS (the report's observer, mapping, controller) told the true constants, the true v
to the controller (what abs_stack.runs.one_process.run_stack_loop runs).

Per run: the stop completes; locked time while v > 3 m/s; max and RMS of |v_hat - v|/v while
v > 3 m/s; theta_hat's worst relative error from 0.5 s after the onset and after each road change
while v > 3 m/s; stop distance / both yardsticks; probes.  Also the cost of one fusion step.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

from abs_controller.laws import build_command_stage
from abs_estimator.observer import build_observer
from abs_estimator.speed_fusion import build_speed_fusion
from abs_mapping.slip_reference import build_reference_stage
from abs_plant.quarter_car import VehicleParameters
from abs_plant.road import load_scenario
from abs_plant.simulation import PlantRun
from abs_stack.parameter_file import run_parameters
from abs_stack.runs.stops import LOCKED_SLIP, LOCK_CHECK_MIN_SPEED_M_S

ROADS = ("dry", "wet", "snow", "ice", "dry_to_ice", "ice_to_dry")
ACCELEROMETER_NOISE_STD_M_S2 = 0.05
ENCODER_TEETH = 48
THETA_SETTLE_S = 0.5


def true_vehicle(brake_gain_scale: float, mass_scale: float) -> VehicleParameters:
    """Table 1 with K_b and m, F_z scaled (the load scales with the mass: F_z/m stays g)."""
    belief = VehicleParameters()
    return belief.with_overrides(
        brake_gain_nm_per_bar=belief.brake_gain_nm_per_bar * brake_gain_scale,
        mass_kg=belief.mass_kg * mass_scale,
        normal_force_n=belief.normal_force_n * mass_scale)


def node_values(user: dict | None = None) -> dict[str, dict]:
    """Flat parameter values of the estimator, mapping and controller of a run_stack.sh run
    (shipped defaults, run_stack's wiring, then ``user`` as {node or "/**": {name: value}}).

    abs_stack.runs.one_process.graph_parameters does the same, but that module does not import
    on this branch (abs_stack.runs.data has no series for the new imu topic yet).
    """
    sections = run_parameters(Path("scenario.yaml"), user or {})
    return {node: _flat(sections[node]["ros__parameters"])
            for node in ("estimator", "mapping", "controller")}


def _flat(section: dict, prefix: str = "") -> dict:
    flat = {}
    for key, value in section.items():
        if isinstance(value, dict):
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def closed_loop_run(scenario_name: str, truth: VehicleParameters, bias_m_s2: float,
                    perfect_knowledge: bool = False, seed: int = 7,
                    fusion_values: dict | None = None, true_speed: bool = False) -> dict:
    """One closed-loop stop on the plant ``truth``.

    The fusion run: belief Table 1, 48-tooth wheel sensor, the accelerometer with ``bias_m_s2``,
    the fusion's v_hat to the controller and its slip_scale on the reference.  With
    ``perfect_knowledge`` the twin: ideal sensors, the report's observer and the controller told
    the true constants, the true v to the controller.  ``true_speed``: the fusion run, but the
    controller is given the true v and the plain lambda_d (no probes): what v_hat alone costs.
    ``fusion_values``: the fusion's parameters (``fusion.<field>``).  Returns per-sample arrays
    and counters.
    """
    scenario = load_scenario(scenario_name)
    if perfect_knowledge:
        belief = VehicleParameters().as_dict()
        told = {name: value for name, value in truth.as_dict().items() if value != belief[name]}
        values = node_values({"/**": _nest(told)})
        observer = build_observer(values["estimator"])
    else:
        scenario = dataclasses.replace(scenario, sensors=dataclasses.replace(
            scenario.sensors, encoder_teeth=ENCODER_TEETH, seed=seed))
        values = node_values({"estimator": _nest(fusion_values or {})})
        fusion = build_speed_fusion(values["estimator"])
    plant = PlantRun(scenario, truth)
    controller = build_command_stage(values["controller"])
    mapping = build_reference_stage(values["mapping"])
    rng = np.random.default_rng(seed + 1000)
    period_s = plant.period_s
    variance = ACCELEROMETER_NOISE_STD_M_S2 ** 2
    rows = []
    previous_speed = None
    step_cost_s = 0.0
    while True:
        sample = plant.sample()
        state, measured = sample.state, sample.measurement
        stamp = sample.time_ns
        speed_true = state.vehicle_speed_m_s
        dt = 0.0 if previous_speed is None else period_s
        if perfect_knowledge:
            estimate = observer.step(measured.omega_rad_s, measured.brake_pressure_bar, dt)
            speed_hat, slip_scale, bias_hat = speed_true, 1.0, 0.0
        else:
            mean_accel = 0.0 if previous_speed is None else (speed_true - previous_speed) / period_s
            accel = mean_accel + bias_m_s2 + ACCELEROMETER_NOISE_STD_M_S2 * rng.standard_normal()
            started = time.perf_counter()
            estimate = fusion.step(measured.omega_rad_s, accel, variance, dt)
            step_cost_s += time.perf_counter() - started
            speed_hat, slip_scale = estimate.vehicle_speed_hat_m_s, estimate.slip_scale
            if true_speed:
                speed_hat, slip_scale = speed_true, 1.0
            bias_hat = estimate.accelerometer_bias_m_s2
        references = mapping.on_wheel_state(stamp, measured.omega_rad_s)
        references += mapping.on_road_estimate(stamp, estimate.theta_hat, bool(estimate.valid))
        (reference,) = references
        commands = controller.on_wheel_state(stamp, measured.omega_rad_s,
                                             measured.brake_pressure_bar, speed_hat, 0.0)
        commands += controller.on_slip_reference(stamp, slip_scale * reference.slip_ratio, 0.0)
        (command,) = commands
        rows.append((sample.time_ns * 1e-9, speed_true, sample.slip_ratio, sample.theta,
                     state.distance_m, speed_hat, estimate.theta_hat, slip_scale, bias_hat,
                     estimate.valid))
        previous_speed = speed_true
        if sample.end_reason is not None:
            break
        plant.advance(command.pressure_rate_bar_s)
    names = ("time_s", "speed", "slip", "theta", "distance", "speed_hat", "theta_hat",
             "slip_scale", "bias_hat", "valid")
    run = {name: np.array(column) for name, column in zip(names, zip(*rows))}
    run.update(end_reason=sample.end_reason, step_cost_us=step_cost_s / len(rows) * 1e6,
               counters={} if perfect_knowledge else dataclasses.asdict(fusion.counters))
    return run


def _nest(values: dict) -> dict:
    """{"tire.kappa_per_m": x} -> {"tire": {"kappa_per_m": x}} (run_parameters' layout)."""
    nested: dict = {}
    for name, value in values.items():
        *path, last = name.split(".")
        target = nested
        for part in path:
            target = target.setdefault(part, {})
        target[last] = value
    return nested


def judge(run: dict, twin_distance_m: float, true_speed_distance_m: float) -> dict:
    """The issue's figures for one run (see the module docstring)."""
    fast = run["speed"] > LOCK_CHECK_MIN_SPEED_M_S
    relative = np.abs(run["speed_hat"] - run["speed"]) / np.maximum(run["speed"], 1e-9)
    time_s, theta = run["time_s"], run["theta"]
    # Judged from 0.5 s after the onset (t = 0) and after each change of the true theta.
    changes = [0.0] + [float(time_s[i]) for i in np.flatnonzero(np.diff(theta) != 0.0) + 1]
    settled = np.ones(time_s.size, bool)
    for change in changes:
        settled &= ~((time_s >= change) & (time_s < change + THETA_SETTLE_S))
    judged = settled & fast
    theta_error = np.abs(run["theta_hat"] - theta) / theta
    dt = time_s[1] - time_s[0]
    locked = (run["slip"] > LOCKED_SLIP) & fast
    return {
        "stopped": run["end_reason"] == "stopped",
        "locked_time_s": float(np.count_nonzero(locked) * dt),
        "speed_error_max": float(relative[fast].max()),
        "speed_error_rms": float(np.sqrt(np.mean(relative[fast] ** 2))),
        "theta_error_max": float(theta_error[judged].max()) if judged.any() else math.nan,
        "distance_m": float(run["distance"][-1]),
        "distance_ratio": float(run["distance"][-1] / twin_distance_m),
        "true_speed_ratio": float(run["distance"][-1] / true_speed_distance_m),
        "probes": run["counters"]["probes"],
        "road_changes": run["counters"]["road_changes"],
        "bias_hat_end": float(run["bias_hat"][-1]),
        "step_cost_us": run["step_cost_us"],
    }


def bench(scenarios=ROADS, biases=(0.1,), brake_gain_scale=0.85, mass_scale=1.2,
          fusion_values: dict | None = None) -> list[dict]:
    """Every (scenario, bias) run, judged; prints one table row per run as it finishes."""
    truth = true_vehicle(brake_gain_scale, mass_scale)
    print(f"plant: K_b x{brake_gain_scale}, m and F_z x{mass_scale}; ABS believes Table 1; "
          f"{ENCODER_TEETH}-tooth wheel sensor; a_x noise {ACCELEROMETER_NOISE_STD_M_S2} m/s^2")
    print(f"{'road':<11} {'bias':>5} {'stop':>4} {'lock s':>6} {'|dv|/v max':>10} "
          f"{'rms':>6} {'dth/th max':>10} {'dist m':>7} {'/twin':>7} {'/true v':>7} "
          f"{'probes':>6} "
          f"{'gates':>5} {'b_hat':>6} {'us/step':>7}")
    results = []
    twins = {}
    for name in scenarios:
        twins[name] = float(closed_loop_run(name, truth, 0.0, perfect_knowledge=True)
                            ["distance"][-1])
        for bias in biases:
            true_speed = closed_loop_run(name, truth, bias, fusion_values=fusion_values,
                                         true_speed=True)["distance"][-1]
            figures = judge(closed_loop_run(name, truth, bias, fusion_values=fusion_values),
                            twins[name], true_speed)
            figures.update(scenario=name, bias_m_s2=bias)
            results.append(figures)
            f = figures
            print(f"{name:<11} {bias:>5.2f} {'yes' if f['stopped'] else 'NO':>4} "
                  f"{f['locked_time_s']:>6.3f} {100 * f['speed_error_max']:>9.2f}% "
                  f"{100 * f['speed_error_rms']:>5.2f}% {100 * f['theta_error_max']:>9.1f}% "
                  f"{f['distance_m']:>7.2f} {f['distance_ratio']:>7.4f} "
                  f"{f['true_speed_ratio']:>7.4f} {f['probes']:>6d} "
                  f"{f['road_changes']:>5d} {f['bias_hat_end']:>6.3f} "
                  f"{f['step_cost_us']:>7.1f}", flush=True)
    return results


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default=",".join(ROADS))
    parser.add_argument("--bias", default="0.1", help="accelerometer biases, m/s^2, comma list")
    parser.add_argument("--brake-gain-scale", type=float, default=0.85)
    parser.add_argument("--mass-scale", type=float, default=1.2)
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="a FusionSettings field for the fusion, e.g. probe_spacing_s=0.3")
    args = parser.parse_args(argv)
    fusion_values = {}
    for item in args.set:
        name, _, value = item.partition("=")
        fusion_values[f"fusion.{name}"] = int(value) if name == "substeps" else float(value)
    bench(args.scenarios.split(","), tuple(float(b) for b in args.bias.split(",")),
          args.brake_gain_scale, args.mass_scale, fusion_values)
    return 0


if __name__ == "__main__":
    sys.exit(main())
