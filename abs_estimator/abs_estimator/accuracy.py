"""Offline accuracy of the theta observer on the plant model (docs/design.md §4; the tests and
the theta figure use the same functions).

A run: the pinned plant on a scenario, the slip held at the true lambda*(theta, v) by the
full-state oracle (:class:`abs_plant.oracle.FullStateSlipTracker`), and the observer fed the
measured omega and brake pressure of every sample.  The oracle does not read the estimate, so
running the observer after the plant gives exactly what it gives in lockstep.

Run ``python -m abs_estimator.accuracy`` after ``. scripts/env.sh`` to print the accuracy
tables (docs/design.md §4).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, replace

import numpy as np
import yaml

from abs_estimator.observer import EstimateRecord, ObserverParameters, ThetaObserver, estimate_run
from abs_plant.oracle import FullStateSlipTracker
from abs_plant.quarter_car import VehicleParameters
from abs_plant.road import Scenario, load_scenario, parse_scenario
from abs_plant.simulation import Trajectory, simulate

#: The report's own case (Fig. 5): plain gradient law with gamma = 1e5, theta_max = 0.5, no
#: extra injection beyond eq. (14)'s I*sigma0/sigma1, and the alpha(.) term of eq. (15).  Its
#: adaptation mode is ~6 kHz fast, hence the 25 us sub-steps.
REPORT_CASE = ObserverParameters(
    normalise_adaptation=False, adaptation_gain=1e5, theta_min=0.3, theta_max=0.5,
    theta_initial=0.5, wheel_speed_injection_per_s=181.54, alpha_scale=1e-3, substeps=40)

#: Speed below which the accuracy requirements no longer apply (the issue's "while v > 3 m/s").
MIN_SPEED_M_S = 3.0


@dataclass(frozen=True)
class OfflineRun:
    """A plant run and the observer's outputs at its samples."""

    scenario: Scenario
    trajectory: Trajectory
    estimate: EstimateRecord

    @property
    def relative_error(self) -> np.ndarray:
        """|theta_hat - theta| / theta per sample (dimensionless)."""
        theta = self.trajectory.theta
        return np.abs(self.estimate.theta_hat - theta) / theta

    def segments(self) -> list[tuple[float, float]]:
        """(start_s, end_s) of each stretch of constant true theta: brake onset, then each jump."""
        time, theta = self.trajectory.time_s, self.trajectory.theta
        starts = [0] + list(np.flatnonzero(np.diff(theta) != 0.0) + 1)
        ends = starts[1:] + [time.size]
        return [(float(time[s]), float(time[e - 1]) + 1e-12) for s, e in zip(starts, ends)]

    def settling_time_s(self, segment: int, tolerance: float,
                        min_speed_m_s: float = MIN_SPEED_M_S) -> float:
        """Time from the start of ``segment`` after which the relative error stays within
        ``tolerance`` for every sample of the segment with v > min_speed (inf: never).
        """
        start, end = self.segments()[segment]
        time = self.trajectory.time_s
        inside = ((time >= start) & (time <= end)
                  & (self.trajectory.vehicle_speed_m_s > min_speed_m_s))
        bad = np.flatnonzero(inside & (self.relative_error > tolerance))
        if bad.size == 0:
            return 0.0
        if bad[-1] == np.flatnonzero(inside)[-1]:
            return math.inf
        return float(time[bad[-1] + 1] - start)

    def max_error_after(self, segment: int, delay_s: float,
                        min_speed_m_s: float = MIN_SPEED_M_S) -> float:
        """Largest relative error in ``segment`` from delay_s after its start on, v > min speed."""
        start, end = self.segments()[segment]
        time = self.trajectory.time_s
        inside = ((time >= start + delay_s) & (time <= end)
                  & (self.trajectory.vehicle_speed_m_s > min_speed_m_s))
        return float(np.max(self.relative_error[inside])) if inside.any() else 0.0


def with_omega_noise(scenario: Scenario, std_rad_s: float, seed: int) -> Scenario:
    """The same scenario with white omega noise, built through the scenario parser."""
    text = yaml.safe_dump({
        "name": f"{scenario.name}_noise{std_rad_s:g}_seed{seed}",
        "v0": scenario.initial_speed_m_s,
        "road": [{"from_x": s.from_x_m, "theta": s.theta} for s in scenario.road],
        "sensors": {"omega_noise_std_rad_s": std_rad_s, "seed": seed},
    })
    return parse_scenario(text, origin=f"{scenario.name} with omega noise")


def offline_run(scenario: Scenario | str, observer_params: ObserverParameters | None = None,
                observer_vehicle: VehicleParameters | None = None,
                plant_vehicle: VehicleParameters | None = None) -> OfflineRun:
    """Plant + oracle on ``scenario``, then the observer on the measured samples.

    Args:
        scenario: a Scenario or a shipped scenario name.
        observer_params: observer tuning (default: the shipped defaults).
        observer_vehicle: the vehicle model inside the observer (default: the plant's), e.g.
            with a wrong K_b to measure the sensitivity to it.
        plant_vehicle: the plant's parameters (default: the pinned ones).
    """
    if isinstance(scenario, str):
        scenario = load_scenario(scenario)
    plant_vehicle = plant_vehicle or VehicleParameters()
    trajectory = simulate(scenario, FullStateSlipTracker(scenario, plant_vehicle), plant_vehicle)
    observer = ThetaObserver(observer_vehicle or plant_vehicle, observer_params)
    estimate = estimate_run(observer, trajectory.time_s, trajectory.measured_omega_rad_s,
                            trajectory.brake_pressure_bar)
    return OfflineRun(scenario, trajectory, estimate)


ROADS = ("dry", "wet", "snow", "ice", "dry_to_ice", "ice_to_dry")


def _settling_rows(noise_seeds: list[int], noise_std_rad_s: float) -> list[str]:
    rows = ["| scenario | stretch | theta | clean: 5 % settle (s) | clean: max err after limit "
            f"| noise {noise_std_rad_s} rad/s: 10 % settle (s), worst of {len(noise_seeds)} seeds "
            "| noise: max err after limit, worst |",
            "|---|---|---|---|---|---|---|"]
    for name in ROADS:
        clean = offline_run(name)
        noisy = [offline_run(with_omega_noise(clean.scenario, noise_std_rad_s, seed))
                 for seed in noise_seeds]
        for index, (start, _) in enumerate(clean.segments()):
            limit = 0.3 if index == 0 else 0.5
            theta = clean.trajectory.theta[np.searchsorted(clean.trajectory.time_s, start)]
            label = "brake onset" if index == 0 else f"jump at t = {start:.3f} s"
            rows.append(
                f"| {name} | {label} | {theta:g} | {clean.settling_time_s(index, 0.05):.3f} "
                f"| {100 * clean.max_error_after(index, limit):.2f} % "
                f"| {max(run.settling_time_s(index, 0.10) for run in noisy):.3f} "
                f"| {100 * max(run.max_error_after(index, limit) for run in noisy):.2f} % |")
    return rows


def _brake_gain_rows(factors=(0.95, 1.05), speeds_m_s=(30.0, 20.0, 10.0, 5.0)) -> list[str]:
    header = " | ".join(f"err at v = {s:g} m/s" for s in speeds_m_s)
    rows = [f"| road | K_b in observer | {header} | v_hat err at v = 5 m/s |",
            "|---|---|" + "---|" * (len(speeds_m_s) + 1)]
    for name in ROADS[:4]:
        for factor in factors:
            vehicle = VehicleParameters()
            wrong = replace(vehicle, brake_gain_nm_per_bar=vehicle.brake_gain_nm_per_bar * factor)
            run = offline_run(name, observer_vehicle=wrong)
            speed = run.trajectory.vehicle_speed_m_s
            signed = (run.estimate.theta_hat - run.trajectory.theta) / run.trajectory.theta
            cells = []
            for s in speeds_m_s:
                k = int(np.argmax(speed <= s))
                flag = "valid" if run.estimate.valid[k] else "not valid"
                cells.append(f"{100 * signed[k]:+.1f} % ({flag})")
            k5 = int(np.argmax(speed <= 5.0))
            speed_error = run.estimate.vehicle_speed_hat_m_s[k5] - speed[k5]
            rows.append(f"| {name} | {factor:g} K_b | " + " | ".join(cells)
                        + f" | {speed_error:+.2f} m/s |")
    return rows


def _report_case_rows() -> list[str]:
    rows = ["| report case (dry, gamma = 1e5, theta_max = 0.5, 25 us sub-steps) | 5 % settle (s) "
            "| max err after 0.3 s | samples at a bound after 0.3 s |", "|---|---|---|---|"]
    for label, params in (("with alpha(.)", REPORT_CASE),
                          ("without alpha(.)", replace(REPORT_CASE, alpha_scale=0.0))):
        run = offline_run("dry", params)
        late = run.trajectory.time_s > 0.3
        theta_hat = run.estimate.theta_hat[late]
        at_bound = np.sum((theta_hat <= params.theta_min) | (theta_hat >= params.theta_max))
        rows.append(f"| {label} | {run.settling_time_s(0, 0.05):.3f} "
                    f"| {100 * run.max_error_after(0, 0.3):.2f} % | {at_bound} |")
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3],
                        help="noise seeds (default 1 2 3)")
    parser.add_argument("--noise", type=float, default=0.05, help="omega noise std, rad/s")
    args = parser.parse_args(argv)
    for rows in (_settling_rows(args.seeds, args.noise), _brake_gain_rows(), _report_case_rows()):
        print("\n".join(rows) + "\n", flush=True)


if __name__ == "__main__":
    main()
