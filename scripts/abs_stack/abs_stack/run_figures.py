"""Figures of a recorded run: the report's Figs. 5-8, brake pressure and friction (PNG).

    python -m abs_stack.run_figures BAG_DIR --out DIR [--scenario NAME] [--wheel-radius M]
                                    [--namespace NS]

prints the paths written; exit status 2 for a bag that cannot be read.

=====================  ==========================================================================
``fig5_theta.png``     theta_hat (road_estimate) and the true theta (plant_state), relative error;
                       shaded where the estimate is not valid (:func:`plot_theta.plot_theta`)
``fig6_speeds.png``    vehicle speed v and wheel speed R*omega (plant_state), observer's v_hat
                       (road_estimate) and the speed estimate (speed_estimate); below, each
                       estimate's error (v_hat - v)/v in % while v > 3 m/s
``fig7_slip.png``      slip ratio lambda (plant_state) and its reference lambda_d (slip_reference)
``fig8_control.png``   commanded pressure rate u (brake_command), held over each period
``brake_pressure.png`` brake pressure P, true (plant_state) and measured (wheel_state)
``friction.png``       friction coefficient mu against time, and against lambda
``accelerometer.png``  only for a bag with accelerometer data (imu): the measured a_x and the
                       true mean acceleration over each period, (v_k - v_{k-1})/T (plant_state)
=====================  ==========================================================================

A topic without messages leaves its curve out (its legend entry says "no data"); a figure with
no data at all says so in the middle of the axes.  Titles start with the scenario name (by
default the run directory's name: the bag's parent when the bag directory is called ``bag``, as
run_stack.sh writes it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NamedTuple

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 (after matplotlib.use: the backend comes first)
import numpy as np  # noqa: E402

from abs_plant.quarter_car import VehicleParameters  # noqa: E402
from abs_stack.bag_reader import BagError, read_run  # noqa: E402
from abs_stack.runs.data import RunData, paired_indices  # noqa: E402
from abs_stack.runs.stops import LOCK_CHECK_MIN_SPEED_M_S  # noqa: E402
from abs_stack.theta_figure import plot_theta  # noqa: E402

FIGURE_SIZE_IN = (9.0, 5.0)
DPI = 120


class Curve(NamedTuple):
    """One line of a time plot: values (shape (n,)) at time_s (s, shape (n,)) from ``topic``."""

    label: str
    topic: str
    time_s: np.ndarray
    values: np.ndarray
    style: dict


def _plot_curves(axis, curves: list[Curve], steps: bool = False):
    """Draw the curves on ``axis``; an empty one gets a 'no data' legend entry, and an axis
    with no data at all says so.
    """
    for curve in curves:
        label = curve.label if len(curve.values) else f"{curve.label}: no data ({curve.topic})"
        axis.plot(curve.time_s, curve.values, label=label,
                  drawstyle="steps-post" if steps else "default", **curve.style)
    if not any(len(curve.values) for curve in curves):
        _say_no_data(axis, sorted({curve.topic for curve in curves}))
    axis.legend(loc="best")
    axis.grid(True, alpha=0.3)


def _say_no_data(axis, topics: list[str]):
    axis.text(0.5, 0.5, f"no data\n(empty: {', '.join(topics)})", transform=axis.transAxes,
              ha="center", va="center", fontsize=16, color="grey")


def _save(figure, path: Path) -> Path:
    figure.tight_layout()
    figure.savefig(path, dpi=DPI)
    plt.close(figure)
    return path


def _time_figure(path: Path, title: str, ylabel: str, curves: list[Curve],
                 steps: bool = False, ylim=None) -> Path:
    figure, axis = plt.subplots(figsize=FIGURE_SIZE_IN)
    _plot_curves(axis, curves, steps)
    axis.set_xlabel("time (s)")
    axis.set_ylabel(ylabel)
    if ylim is not None:
        axis.set_ylim(*ylim)
    axis.set_title(title)
    return _save(figure, path)


def _theta_figure(path: Path, run: RunData, name: str) -> Path:
    truth, estimate = run.plant_state, run.road_estimate
    index_truth, index_estimate = paired_indices(truth.stamp_ns, estimate.stamp_ns)
    title = rf"{name}: road estimate $\hat\theta$ and true $\theta$"
    if index_truth.size:
        return Path(plot_theta(path, truth.time_s[index_truth], truth.theta[index_truth],
                               estimate.theta_hat[index_estimate], estimate.valid[index_estimate],
                               title=title))
    figure, axis = plt.subplots(figsize=FIGURE_SIZE_IN)
    empty = [run.topics.get(name, name) for name in ("plant_state", "road_estimate")
             if len(getattr(run, name)) == 0]
    if empty:
        _say_no_data(axis, sorted(empty))
    else:
        axis.text(0.5, 0.5, "no data\n(plant_state and road_estimate share no stamp)",
                  transform=axis.transAxes, ha="center", va="center", fontsize=16, color="grey")
    axis.set_xlabel("time (s)")
    axis.set_ylabel(r"road parameter $\theta$")
    axis.set_title(title)
    return _save(figure, path)


def _friction_figure(path: Path, run: RunData, name: str) -> Path:
    truth = run.plant_state
    figure, (over_time, over_slip) = plt.subplots(1, 2, figsize=(11.0, 4.8),
                                                  gridspec_kw={"width_ratios": [3, 2]})
    _plot_curves(over_time, [Curve(r"$\mu$", "plant_state", truth.time_s,
                                   truth.friction_coefficient, {"color": "tab:green"})])
    over_time.set_xlabel("time (s)")
    over_time.set_ylabel(r"friction coefficient $\mu = -F/F_z$ (-)")
    over_time.set_title(f"{name}: tyre friction")
    if len(truth):
        points = over_slip.scatter(truth.slip_ratio, truth.friction_coefficient, c=truth.time_s,
                                   s=4, cmap="viridis")
        figure.colorbar(points, ax=over_slip, label="time (s)")
    else:
        _say_no_data(over_slip, [run.topics.get("plant_state", "plant_state")])
    over_slip.set_xlim(-0.02, 1.02)
    over_slip.set_xlabel(r"slip ratio $\lambda$ (-)")
    over_slip.set_ylabel(r"$\mu$ (-)")
    over_slip.set_title(r"$\mu$ against $\lambda$")
    over_slip.grid(True, alpha=0.3)
    return _save(figure, path)


def _speed_error_percent(run: RunData, estimate_time_s: np.ndarray, estimate_stamps: np.ndarray,
                         estimate_m_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(time s, 100*(v_hat - v)/v) at the stamps an estimate shares with plant_state, while
    v > 3 m/s (where the issue's bounds judge it).
    """
    truth = run.plant_state
    index_truth, index_estimate = paired_indices(truth.stamp_ns, estimate_stamps)
    v = truth.vehicle_speed_m_s[index_truth]
    fast = v > LOCK_CHECK_MIN_SPEED_M_S
    return (estimate_time_s[index_estimate][fast],
            100.0 * (estimate_m_s[index_estimate][fast] - v[fast]) / v[fast])


def _speeds_figure(path: Path, run: RunData, name: str, wheel_radius_m: float) -> Path:
    truth, topic = run.plant_state, run.topics.get
    observer, speed = run.road_estimate, run.speed_estimate
    figure, (over_time, error) = plt.subplots(2, 1, figsize=(9.0, 7.0), sharex=True,
                                              gridspec_kw={"height_ratios": [3, 2]})
    observer_style = {"color": "tab:orange", "linestyle": "--", "linewidth": 1.0}
    estimate_style = {"color": "tab:green", "linestyle": "-.", "linewidth": 1.0}
    curves = [
        Curve("vehicle speed $v$", topic("plant_state", "plant_state"), truth.time_s,
              truth.vehicle_speed_m_s, {"color": "black", "linewidth": 2.0}),
        Curve(r"wheel speed $R\omega$", topic("plant_state", "plant_state"), truth.time_s,
              wheel_radius_m * truth.omega_rad_s, {"color": "tab:blue"}),
        Curve(r"observer's $\hat v$", topic("road_estimate", "road_estimate"),
              observer.time_s, observer.vehicle_speed_hat_m_s, observer_style)]
    errors = [Curve(r"observer's $\hat v$", topic("road_estimate", "road_estimate"),
                    *_speed_error_percent(run, observer.time_s, observer.stamp_ns,
                                          observer.vehicle_speed_hat_m_s), observer_style)]
    if len(speed):  # the speed estimate exists only in a graph that has it
        curves.append(Curve(r"speed estimate $\hat v$", topic("speed_estimate"), speed.time_s,
                            speed.vehicle_speed_m_s, estimate_style))
        errors.append(Curve(r"speed estimate $\hat v$", topic("speed_estimate"),
                            *_speed_error_percent(run, speed.time_s, speed.stamp_ns,
                                                  speed.vehicle_speed_m_s), estimate_style))
    _plot_curves(over_time, curves)
    over_time.set_ylabel("speed (m/s)")
    over_time.set_title(f"{name}: vehicle and wheel speed")
    if any(len(curve.values) for curve in errors):  # else the panel above says what is missing
        _plot_curves(error, [curve for curve in errors if len(curve.values)])
    error.axhline(0.0, color="grey", linewidth=0.8)
    error.set_xlabel("time (s)")
    error.set_ylabel(r"$(\hat v - v)/v$ while $v$ > 3 m/s (%)")
    return _save(figure, path)


def has_accelerometer(run: RunData) -> bool:
    """True when the run's imu carries accelerometer data (a finite a_x in some sample)."""
    return run.imu is not None and bool(np.any(np.isfinite(run.imu.acceleration_m_s2)))


def _accelerometer_figure(path: Path, run: RunData, name: str) -> Path:
    truth, imu = run.plant_state, run.imu
    mean_acceleration = np.zeros(len(truth))   # 0 at the first sample, as the sensor reads
    mean_acceleration[1:] = np.diff(truth.vehicle_speed_m_s) / np.diff(truth.time_s)
    return _time_figure(
        path, f"{name}: longitudinal accelerometer", r"acceleration $a_x$ (m/s$^2$)", [
            Curve(r"measured $a_x$ (imu)", run.topics.get("imu", "imu"), imu.time_s,
                  imu.acceleration_m_s2, {"color": "tab:red", "linewidth": 0.6, "alpha": 0.7}),
            Curve(r"true $(v_k - v_{k-1})/T$", run.topics.get("plant_state", "plant_state"),
                  truth.time_s, mean_acceleration, {"color": "black", "linewidth": 1.5}),
        ])


def run_name(bag_dir: Path) -> str:
    """Name of a run for titles: the bag directory's, or its parent's if it is called 'bag'."""
    bag_dir = Path(bag_dir).resolve()
    return bag_dir.parent.name if bag_dir.name == "bag" else bag_dir.name


def draw_run_figures(run: RunData, out_dir: str | Path,
                     wheel_radius_m: float = VehicleParameters().wheel_radius_m,
                     scenario_name: str | None = None) -> list[Path]:
    """Write the run's figures (module docstring) into ``out_dir`` (created if missing).

    Args:
        run: from :func:`abs_stack.bag_reader.read_run`.
        out_dir: output directory.
        wheel_radius_m: rolling radius R of the run's plant, m (for R*omega).
        scenario_name: start of every title (default: :func:`run_name` of the bag).

    Returns:
        the PNG paths, in the order of the module docstring (accelerometer.png only when
        :func:`has_accelerometer`).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    name = scenario_name or run_name(run.bag_dir)
    truth, measured = run.plant_state, run.wheel_state
    topic = run.topics.get
    paths = [_theta_figure(out_dir / "fig5_theta.png", run, name)]
    paths.append(_speeds_figure(out_dir / "fig6_speeds.png", run, name, wheel_radius_m))
    paths.append(_time_figure(
        out_dir / "fig7_slip.png", f"{name}: slip ratio and its reference",
        r"slip ratio $\lambda$ (-)", [
            Curve(r"slip ratio $\lambda$", topic("plant_state", "plant_state"), truth.time_s,
                  truth.slip_ratio, {"color": "tab:blue"}),
            Curve(r"reference $\lambda_d$", topic("slip_reference", "slip_reference"),
                  run.slip_reference.time_s, run.slip_reference.slip_ratio,
                  {"color": "tab:red", "linestyle": "--"}),
        ], ylim=(-0.02, 1.02)))
    paths.append(_time_figure(
        out_dir / "fig8_control.png", f"{name}: brake command", "pressure rate $u$ (bar/s)", [
            Curve(r"$u = \dot P$ commanded", topic("brake_command", "brake_command"),
                  run.brake_command.time_s, run.brake_command.pressure_rate_bar_s,
                  {"color": "tab:purple", "linewidth": 1.0}),
        ], steps=True))
    paths.append(_time_figure(
        out_dir / "brake_pressure.png", f"{name}: brake pressure", "brake pressure $P$ (bar)", [
            Curve("true", topic("plant_state", "plant_state"), truth.time_s,
                  truth.brake_pressure_bar, {"color": "black", "linewidth": 2.0}),
            Curve("measured", topic("wheel_state", "wheel_state"), measured.time_s,
                  measured.brake_pressure_bar, {"color": "tab:orange", "linestyle": "--"}),
        ]))
    paths.append(_friction_figure(out_dir / "friction.png", run, name))
    if has_accelerometer(run):
        paths.append(_accelerometer_figure(out_dir / "accelerometer.png", run, name))
    return paths


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Figures of a recorded ABS run (PNG).")
    parser.add_argument("bag", help="rosbag2 directory of the run")
    parser.add_argument("--out", required=True, help="output directory (created if missing)")
    parser.add_argument("--scenario", default=None, help="scenario name for the titles")
    parser.add_argument("--wheel-radius", type=float, default=VehicleParameters().wheel_radius_m,
                        help="rolling radius R of the run's plant, m")
    parser.add_argument("--namespace", default=None, help="namespace of the graph's topics")
    args = parser.parse_args(argv)
    try:
        run = read_run(args.bag, args.namespace)
    except BagError as error:
        print(f"run_figures: {error}", file=sys.stderr)
        return 2
    for path in draw_run_figures(run, args.out, args.wheel_radius, args.scenario):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
