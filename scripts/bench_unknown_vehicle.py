#!/usr/bin/env python3
"""The slip law on a vehicle it does not know (issue 17): the self-tuning DAFC against the PID.

    . scripts/env.sh
    python scripts/bench_unknown_vehicle.py [--workers 2] [--sensors ideal,noisy]
                                            [--laws dafc,pid] [--out bench_results/unknown_vehicle]

Grid (DESIGN §9): wheel inertia I x0.1/0.3/1/3 of 12.891 kg*m^2, brake gain K_b x0.5/1/2 of
25 N*m/bar, brake lag none / 10 ms + 2 ms delay / 20 ms + 5 ms, roads dry, wet, ice,
dry_to_ice: 144 plants, each a Scenario built from the shipped road with its truth in
``vehicle`` and ``brake``.  Every law is told the nominal constants (the controller's
defaults); the estimator is told the truth (this benchmark is about the slip law); lambda_d
comes from the mapping as in the graph.  Each plant runs once with ideal sensors (speed sensor
on) and once with noisy ones: the field sensors of DESIGN §8 (48-tooth wheel sensor, 0.5 bar
pressure noise, accelerometer, seed 7) with the speed sensor on, plus 0.05 rad/s omega noise.

Slip RMS as in DESIGN §9: true lambda - lambda_d from 0.3 s after onset while v > 3 m/s; on
dry_to_ice from recovery (the first sample after the jump with |lambda - lambda_d| <= 0.02),
the recovery time reported.  Reachable cases: all but the 9 dry ones at P_max named in DESIGN
§9.  The DAFC's identified gain constant is recorded per sample (the law is wrapped in this
process only) to report when it is within 10 % of the truth R*K_b/I.

Writes OUT/results.json and OUT.md (beside OUT: bench_results/unknown_vehicle.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import sys
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np

import abs_stack.runs.one_process as one_process
from abs_plant.road import (AccelerometerModel, BrakeModel, SensorModel, belief_of_truth,
                            load_scenario)
from abs_stack.bench.common import machine_line, machine_summary, markdown_table, repository
from abs_stack.runs.metrics import braking_onset_ns, summarize

REPO = repository()
DEFAULT_OUT = REPO / "bench_results" / "unknown_vehicle"
NOMINAL_INERTIA, NOMINAL_BRAKE_GAIN, RADIUS_M = 12.891, 25.0, 0.25
INERTIA_FACTORS = (0.1, 0.3, 1.0, 3.0)
BRAKE_GAIN_FACTORS = (0.5, 1.0, 2.0)
LAGS = {"none": (0.0, 0.0), "10ms+2ms": (0.010, 0.002), "20ms+5ms": (0.020, 0.005)}
ROADS = ("dry", "wet", "ice", "dry_to_ice")
#: DESIGN §9: P sits at P_max for every law (dry, K_b x0.5 with I x1 or x3, K_b x1 with I x3).
UNREACHABLE = {(1.0, 0.5), (3.0, 0.5), (3.0, 1.0)}
SENSORS = {
    "ideal": SensorModel(),
    "noisy": SensorModel(omega_noise_std_rad_s=0.05, encoder_teeth=48,
                         pressure_noise_std_bar=0.5, vehicle_speed=True,
                         accelerometer=AccelerometerModel(bias_m_s2=0.1, noise_std_m_s2=0.05),
                         seed=7),
}
SKIP_S, MIN_SPEED_M_S, RECOVERY_SLIP = 0.3, 3.0, 0.02
GAIN_TOLERANCE = 0.10


def plant_scenario(road: str, inertia_factor: float, gain_factor: float, lag: str,
                   sensors: str):
    """The shipped road with the plant's truth (vehicle, brake) and the sensor set."""
    lag_s, delay_s = LAGS[lag]
    base = load_scenario(road)
    return dataclasses.replace(
        base, name=f"{road}_I{inertia_factor}_Kb{gain_factor}_{lag}_{sensors}",
        vehicle={"wheel_inertia_kg_m2": NOMINAL_INERTIA * inertia_factor,
                 "brake_gain_nm_per_bar": NOMINAL_BRAKE_GAIN * gain_factor},
        brake=BrakeModel(lag_s=lag_s, delay_s=delay_s), sensors=SENSORS[sensors])


class _GainRecorder:
    """Wraps the controller builder of the one-process loop so that the DAFC's identified gain
    constant is recorded at each law update (benchmark instrumentation, this process only).
    """

    def __init__(self):
        self.gains: list[float] = []
        self._build = one_process.build_command_stage

    def __call__(self, values):
        stage = self._build(values)
        law = stage.controller.law
        identifier = getattr(law, "identifier", None)
        if identifier is not None:
            update = law.update

            def recorded(*args, **kwargs):
                command = update(*args, **kwargs)
                self.gains.append(identifier.gain_constant)
                return command

            law.update = recorded
        return stage


def tracking(run, road: str) -> dict:
    """Slip RMS (DESIGN §9), recovery time on dry_to_ice, onset."""
    truth, reference = run.plant_state, run.slip_reference
    onset_ns = braking_onset_ns(run)
    t = truth.time_s
    slip_error = truth.slip_ratio - reference.slip_ratio
    start_s = onset_ns * 1e-9 + SKIP_S
    recovery_s = None
    if road == "dry_to_ice":
        jump = np.flatnonzero(truth.distance_m >= 10.0)
        # Recovery: back within 0.02 of lambda_d after the excursion the jump causes (at the
        # jump itself the slip has not reacted yet).
        excursion = jump[:1]
        if jump.size:
            outside = np.flatnonzero(np.abs(slip_error[jump[0]:]) > RECOVERY_SLIP)
            excursion = jump[0] + outside[:1] if outside.size else jump[:1]
        if jump.size:
            after = excursion[0] + np.flatnonzero(np.abs(slip_error[excursion[0]:])
                                                  <= RECOVERY_SLIP)
            if after.size:
                recovery_s = float(t[after[0]] - t[jump[0]])
                start_s = max(start_s, float(t[after[0]]))
            else:
                start_s = math.inf
    judged = (t >= start_s) & (truth.vehicle_speed_m_s > MIN_SPEED_M_S)
    rms = float(np.sqrt(np.mean(slip_error[judged] ** 2))) if judged.any() else None
    return {"slip_rms": rms, "recovery_s": recovery_s, "onset_s": onset_ns * 1e-9}


def run_case(case) -> dict:
    road, inertia_factor, gain_factor, lag, sensors, law = case
    scenario = plant_scenario(road, inertia_factor, gain_factor, lag, sensors)
    truth = scenario.vehicle
    # The estimator is told the plant's constants and its wheel sensor (an ideal one: no teeth).
    estimator_truth = belief_of_truth(
        scenario, {"estimator": one_process.graph_parameters()["estimator"]})["estimator"]
    recorder = _GainRecorder()
    one_process.build_command_stage = recorder
    started = time.monotonic()
    try:
        run = one_process.run_stack_loop(scenario, {"estimator": estimator_truth,
                                                    "controller": {"controller_type": law}})
    finally:
        one_process.build_command_stage = recorder._build
    metrics = summarize(run, scenario)
    result = {"road": road, "inertia_factor": inertia_factor, "gain_factor": gain_factor,
              "lag": lag, "sensors": sensors, "law": law,
              "reachable": not (road == "dry" and (inertia_factor, gain_factor) in UNREACHABLE),
              "stop_distance_m": metrics["stop_distance_m"], "stop_time_s": metrics["stop_time_s"],
              "locked_s": metrics["locked_time_s"], "end_reason": metrics["end_reason"],
              "wall_s": time.monotonic() - started,
              **tracking(run, road)}
    if recorder.gains:
        true_gain = RADIUS_M * truth["brake_gain_nm_per_bar"] / truth["wheel_inertia_kg_m2"]
        gains = np.array(recorder.gains)
        within = np.abs(gains / true_gain - 1.0) <= GAIN_TOLERANCE
        # Law updates are one per sample from the first (the law runs from t = 0).
        outside = np.flatnonzero(~within)
        first_settled = 0 if outside.size == 0 else outside[-1] + 1 \
            if outside[-1] + 1 < gains.size else None
        result["gain_final_ratio"] = float(gains[-1] / true_gain)
        result["gain_within_10pct_s"] = (None if first_settled is None
                                         else first_settled * 1e-3 - result["onset_s"])
    return result


def cases(sensor_sets, laws):
    for sensors, law, road, i, k, lag in itertools.product(
            sensor_sets, laws, ROADS, INERTIA_FACTORS, BRAKE_GAIN_FACTORS, LAGS):
        yield road, i, k, lag, sensors, law


def summary_rows(results: list[dict], sensors: str) -> tuple[list[list], dict]:
    by_key = {(r["road"], r["inertia_factor"], r["gain_factor"], r["lag"], r["law"]): r
              for r in results if r["sensors"] == sensors}
    laws = sorted({r["law"] for r in results if r["sensors"] == sensors})
    rows, facts = [], {}
    for law in laws:
        mine = [r for r in by_key.values() if r["law"] == law]
        reachable = [r for r in mine if r["reachable"]]
        rms = [r["slip_rms"] for r in reachable if r["slip_rms"] is not None]
        ratios, named = [], []
        for r in mine:
            pid = by_key.get((r["road"], r["inertia_factor"], r["gain_factor"], r["lag"], "pid"))
            if pid and pid["stop_distance_m"]:
                ratios.append(r["stop_distance_m"] / pid["stop_distance_m"])
                named.append(f"{r['road']} I×{r['inertia_factor']} K_b×{r['gain_factor']} "
                             f"{r['lag']}")
        gain_times = [r.get("gain_within_10pct_s") for r in mine if "gain_final_ratio" in r]
        facts[law] = {
            "cases": len(mine), "reachable": len(reachable),
            "rms_le_0.01": sum(x <= 0.01 for x in rms),
            "rms_le_0.015": sum(x <= 0.015 for x in rms),
            "rms_median": float(np.median(rms)) if rms else None,
            "rms_max": max(rms) if rms else None,
            "locked_cases": sum((r["locked_s"] or 0.0) > 0.0 for r in mine),
            "locked_s_total": sum(r["locked_s"] or 0.0 for r in mine),
            "stop_vs_pid_mean": float(np.mean(ratios)) if ratios else None,
            "stop_vs_pid_max": max(ratios) if ratios else None,
            "stop_vs_pid_worst_case": named[int(np.argmax(ratios))] if ratios else None,
            "stop_vs_pid_above_1.003": sum(x > 1.003 for x in ratios),
            "stops_completed": sum(r.get("end_reason") == "stopped" for r in mine),
            "gain_within_10pct_by_50ms": (sum(g is not None and g <= 0.05 for g in gain_times)
                                          if gain_times else None),
            "gain_within_10pct_worst_s": (max((g for g in gain_times if g is not None),
                                              default=None) if gain_times else None),
            "gain_never_within": sum(g is None for g in gain_times) if gain_times else None,
        }
        f = facts[law]
        rows.append([law, f"{f['rms_le_0.01']} / {f['reachable']}",
                     f"{f['rms_le_0.015']} / {f['reachable']}",
                     _fmt(f["rms_median"], ".4f"), _fmt(f["rms_max"], ".4f"),
                     f"{f['locked_cases']} ({f['locked_s_total']:.2f} s)",
                     f"{f['stops_completed']} / {f['cases']}",
                     _fmt(f["stop_vs_pid_mean"], ".4f"),
                     _fmt(f["stop_vs_pid_max"], ".4f") + ("" if f["stop_vs_pid_worst_case"] is None
                                                          else f" ({f['stop_vs_pid_worst_case']})"),
                     f"{f['stop_vs_pid_above_1.003']}",
                     "–" if f["gain_within_10pct_by_50ms"] is None else
                     f"{f['gain_within_10pct_by_50ms']} / {len(gain_times)} (worst "
                     f"{_fmt(f['gain_within_10pct_worst_s'], '.3f')} s, never "
                     f"{f['gain_never_within']})"])
    return rows, facts


def _plain(value):
    """numpy scalars as Python numbers (json)."""
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


def _fmt(value, spec):
    return "–" if value is None else f"{value:{spec}}"


def case_table(results: list[dict], sensors: str) -> str:
    rows = []
    for r in sorted((r for r in results if r["sensors"] == sensors and r["law"] == "dafc"),
                    key=lambda r: (r["road"], r["inertia_factor"], r["gain_factor"], r["lag"])):
        pid = next((p for p in results if p["sensors"] == sensors and p["law"] == "pid"
                    and all(p[k] == r[k] for k in ("road", "inertia_factor", "gain_factor",
                                                   "lag"))), None)
        rows.append([r["road"], r["inertia_factor"], r["gain_factor"], r["lag"],
                     "" if r["reachable"] else "P_max", _fmt(r["slip_rms"], ".4f"),
                     _fmt(pid and pid["slip_rms"], ".4f"), f"{r['stop_distance_m']:.2f}",
                     _fmt(pid and pid["stop_distance_m"], ".2f"),
                     f"{r['locked_s'] or 0.0:.3f}", _fmt(r.get("recovery_s"), ".3f"),
                     _fmt(pid and pid.get("recovery_s"), ".3f"),
                     _fmt(r.get("gain_final_ratio"), ".3f"),
                     _fmt(r.get("gain_within_10pct_s"), ".3f")])
    return markdown_table(["road", "I ×", "K_b ×", "lag", "", "DAFC RMS", "PID RMS",
                           "DAFC stop (m)", "PID stop (m)", "DAFC locked (s)",
                           "DAFC recovery (s)", "PID recovery (s)", "gain ÷ truth (end)",
                           "gain ±10 % after onset (s)"], rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--sensors", default="ideal,noisy")
    parser.add_argument("--laws", default="dafc,pid")
    parser.add_argument("--roads", default=",".join(ROADS))
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    machine = machine_summary()
    started = time.monotonic()
    wall_note = ""
    sensor_sets = args.sensors.split(",")
    roads = args.roads.split(",")
    todo = [case for case in cases(sensor_sets, args.laws.split(",")) if case[0] in roads]
    with Pool(args.workers) as pool:
        results = []
        for k, result in enumerate(pool.imap_unordered(run_case, todo), 1):
            results.append(result)
            print(f"[{k}/{len(todo)}] {result['law']} {result['sensors']} {result['road']} "
                  f"I{result['inertia_factor']} Kb{result['gain_factor']} {result['lag']}: "
                  f"RMS {_fmt(result['slip_rms'], '.4f')} stop {result['stop_distance_m']:.2f} "
                  f"locked {result['locked_s'] or 0.0:.3f}", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    # Results of the sensor sets and roads not run this time are kept (runs may be split).
    stored = args.out / "results.json"
    if stored.exists():
        previous = json.loads(stored.read_text())
        results += [r for r in previous["results"]
                    if r["sensors"] not in sensor_sets or r["road"] not in roads]
        if not todo:   # only the tables written again: the record of the measurement stays
            machine = previous["machine"]
            wall_note = previous.get("wall_note", "")
    sensor_sets = [s for s in SENSORS if s in {r["sensors"] for r in results}]
    facts = {}
    if todo:
        wall_note = f"{time.monotonic() - started:.0f} s in all ({args.workers} workers)"
    lines = [f"Measured {machine_line(machine)}; {wall_note}.", "",
             "`python scripts/bench_unknown_vehicle.py` (issue 17, DESIGN §9 grid). Every law "
             "told the nominal constants (I 12.891, K_b 25, R 0.25), the estimator the truth; "
             "RMS of true λ − λ_d from 0.3 s after onset while v > 3 m/s (dry_to_ice: from "
             "recovery). Reachable: the grid less the 9 dry cases at P_max.", "",
             "Targets (ideal sensors): RMS ≤ 0.01 in ≥ 128 of 135, ≤ 0.015 in all 135; no lock "
             "above 3 m/s on 144; stop ≤ 1.003 × PID each, ≤ 1.0 mean; gain within 10 % within "
             "50 ms of onset. Noisy: no lock, stop ≤ 1.01 × PID each.", ""]
    header = ["law", "RMS ≤ 0.01", "RMS ≤ 0.015", "RMS median", "RMS max", "locked cases",
              "stops completed", "stop ÷ PID mean", "stop ÷ PID max", "stop ÷ PID > 1.003",
              "gain ±10 % by 50 ms after onset"]
    for sensors in sensor_sets:
        rows, facts[sensors] = summary_rows(results, sensors)
        covered = [road for road in ROADS if any(r["road"] == road and r["sensors"] == sensors
                                                 for r in results)]
        note = "" if covered == list(ROADS) else \
            f"Only the roads {', '.join(covered)} were run with these sensors. "
        lines += [f"## {sensors} sensors", "", note + "RMS counts are of the reachable cases "
                  "run; stop ÷ PID of every case run.", "", markdown_table(header, rows), "",
                  "<details><summary>every case</summary>", "", case_table(results, sensors),
                  "", "</details>", ""]
    (args.out / "results.json").write_text(json.dumps({"machine": machine, "facts": facts,
                                                       "wall_note": wall_note,
                                                       "results": results}, indent=1,
                                                      default=_plain))
    args.out.with_suffix(".md").write_text("\n".join(lines))
    print("\n".join(lines[:12]))
    for sensors in sensor_sets:
        print(sensors, json.dumps(facts[sensors], indent=1, default=_plain))
    return 0


if __name__ == "__main__":
    sys.exit(main())
