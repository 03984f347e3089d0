"""Figures of a recorded run: the report's Figs. 5-8, brake pressure and friction (PNG).

    python -m abs_stack.run_figures BAG_DIR --out DIR [--scenario NAME] [--wheel-radius M]
                                    [--namespace NS]

prints the paths written; exit status 2 for a bag that cannot be read.

=====================  ==========================================================================
``fig5_theta.png``     theta_hat (road_estimate) and the true theta (plant_state), relative error;
                       shaded where the estimate is not valid (:func:`plot_theta.plot_theta`)
``fig6_speeds.png``    vehicle speed v and wheel speed R*omega (plant_state), observer's v_hat
``fig7_slip.png``      slip ratio lambda (plant_state) and its reference lambda_d (slip_reference)
``fig8_control.png``   commanded pressure rate u (brake_command), held over each period
``brake_pressure.png`` brake pressure P, true (plant_state) and measured (wheel_state)
``friction.png``       friction coefficient mu against time, and against lambda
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
        the PNG paths, in the order of the module docstring.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    name = scenario_name or run_name(run.bag_dir)
    truth, measured = run.plant_state, run.wheel_state
    topic = run.topics.get
    paths = [_theta_figure(out_dir / "fig5_theta.png", run, name)]
    paths.append(_time_figure(
        out_dir / "fig6_speeds.png", f"{name}: vehicle and wheel speed", "speed (m/s)", [
            Curve("vehicle speed $v$", topic("plant_state", "plant_state"), truth.time_s,
                  truth.vehicle_speed_m_s, {"color": "black", "linewidth": 2.0}),
            Curve(r"wheel speed $R\omega$", topic("plant_state", "plant_state"), truth.time_s,
                  wheel_radius_m * truth.omega_rad_s, {"color": "tab:blue"}),
            Curve(r"observer's $\hat v$", topic("road_estimate", "road_estimate"),
                  run.road_estimate.time_s, run.road_estimate.vehicle_speed_hat_m_s,
                  {"color": "tab:orange", "linestyle": "--", "linewidth": 1.0}),
        ]))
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
