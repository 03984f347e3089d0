"""The report's Figs. 1, 2 and 4 as PNG: mu-lambda families and the optimal-slip surface.

    python3 -m abs_mapping.figures --out DIR

- Fig. 1: steady-state mu-lambda curves at fixed wheel speed omega (theta = 1), distributed
  model (solid) with the lumped one (dashed); each curve is drawn while v = R*omega/(1 - lambda)
  stays within the domain's top speed, and the dot marks where it crosses the peak locus, i.e.
  lambda*(theta, omega).
- Fig. 2: mu-lambda curves for several theta at fixed vehicle speed (33.33 m/s and 5 m/s),
  distributed (solid) and lumped (dashed), dots at the interior peaks lambda*(theta, v).
- Fig. 4: the surface lambda*(theta, omega) of the lumped model (what the net is trained on),
  the shipped net's surface beside it, and the net's error, over the domain (theta log-scaled).

matplotlib (Agg backend) is needed only here; the node and the training never import it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # (after matplotlib.use: the backend must be chosen first)
import numpy as np

from abs_mapping.mapping_net import SlipMap, WeightsFileError, shipped_weights_path
from abs_mapping.surface import (STEADY_STATE_MU, SurfaceDomain, mu_at_wheel_speed,
                                 optimal_slip_at_wheel_speed, peak_locus_samples, peak_on_locus)
from abs_plant.quarter_car import VehicleParameters

FIGURE_NAMES = ("fig1_mu_slip_fixed_omega.png", "fig2_mu_slip_several_theta.png",
                "fig4_optimal_slip_surface.png")
MODEL_STYLES = {"distributed": "-", "lumped": "--"}


def fixed_wheel_speed_figure(params: VehicleParameters, domain: SurfaceDomain, theta: float = 1.0,
                             omegas_rad_s=(20.0, 40.0, 60.0, 80.0, 100.0, 120.0, 130.0)):
    """Fig. 1: mu(lambda) at fixed omega for one theta, both models, locus points marked."""
    figure, axes = plt.subplots(figsize=(8, 5.5))
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, len(omegas_rad_s)))
    for omega, colour in zip(omegas_rad_s, colours):
        # The curve stops where v = R*omega/(1 - lambda) reaches the domain's top speed.
        slip_end = 1.0 - params.wheel_radius_m * omega / domain.speed_max_m_s
        slips = np.linspace(0.0, slip_end, 400)
        for model, style in MODEL_STYLES.items():
            mu, _ = mu_at_wheel_speed(slips, omega, theta, params, model)
            label = f"ω = {omega:g} rad/s" if model == "distributed" else None
            axes.plot(slips, mu, style, color=colour, lw=1.8 if model == "distributed" else 1.0,
                      label=label)
            peak_slip, _, _ = optimal_slip_at_wheel_speed(theta, omega, params, domain, model)
            peak_mu, _ = mu_at_wheel_speed(peak_slip, omega, theta, params, model)
            distributed = model == "distributed"
            axes.plot(peak_slip, peak_mu, "o" if distributed else "s", color=colour,
                      ms=6 if distributed else 4, mfc=colour if distributed else "none")
    axes.set_xlabel("slip ratio λ")
    axes.set_ylabel("steady-state friction coefficient μ")
    axes.set_title(f"Fig. 1: μ–λ at fixed wheel speed, θ = {theta:g} "
                   f"(solid: distributed, dashed: lumped; dots: λ*(θ, ω) on the peak locus; "
                   f"v ≤ {domain.speed_max_m_s:g} m/s)", fontsize=9)
    axes.set_xlim(0.0, 1.0)
    axes.set_ylim(bottom=0.0)
    axes.grid(alpha=0.3)
    axes.legend(fontsize=8, loc="lower right")
    return figure


def several_theta_figure(params: VehicleParameters, thetas=(0.425, 1.0, 1.667, 4.0, 8.0, 12.0),
                         speeds_m_s=(33.33, 5.0)):
    """Fig. 2: mu(lambda) at fixed vehicle speed for several theta, both models, peaks marked."""
    figure, panels = plt.subplots(1, len(speeds_m_s), figsize=(12, 5), sharey=True)
    slips = np.linspace(0.0, 1.0, 1001)
    colours = plt.cm.plasma(np.linspace(0.0, 0.85, len(thetas)))
    for axes, speed in zip(np.atleast_1d(panels), speeds_m_s):
        for theta, colour in zip(thetas, colours):
            for model, style in MODEL_STYLES.items():
                mu = STEADY_STATE_MU[model](slips, speed, theta, params.tire)
                label = f"θ = {theta:g}" if model == "distributed" else None
                axes.plot(slips, mu, style, color=colour,
                          lw=1.8 if model == "distributed" else 1.0, label=label)
                peak_slip, peak_mu, _ = peak_on_locus(theta, speed, params, model)
                axes.plot(peak_slip, peak_mu, "o" if model == "distributed" else "s", color=colour,
                          ms=6 if model == "distributed" else 4,
                          mfc=colour if model == "distributed" else "none")
        axes.set_title(f"v = {speed:g} m/s", fontsize=10)
        axes.set_xlabel("slip ratio λ")
        axes.set_xlim(0.0, 1.0)
        axes.grid(alpha=0.3)
    np.atleast_1d(panels)[0].set_ylabel("steady-state friction coefficient μ")
    np.atleast_1d(panels)[0].legend(fontsize=8)
    figure.suptitle("Fig. 2: μ–λ for several roads θ at fixed vehicle speed "
                    "(solid: distributed, dashed: lumped; markers: interior peaks λ*)", fontsize=10)
    return figure


def surface_figure(params: VehicleParameters, slip_map: SlipMap, theta_count: int = 60,
                   speed_count: int = 70):
    """Fig. 4: lambda*(theta, omega) (lumped) beside the net's surface, and the net's error."""
    samples = peak_locus_samples(params, slip_map.domain, theta_count, speed_count)
    shape = (theta_count, speed_count)
    log_theta = np.log10(samples.theta).reshape(shape)
    omega = samples.omega_rad_s.reshape(shape)
    exact = samples.slip_ratio.reshape(shape)
    learnt = slip_map.reference_slip_ratios(samples.theta, samples.omega_rad_s).reshape(shape)
    # The docs/design.md §3 table points (theta, v) placed at their locus wheel speeds, for
    # checking.
    table_thetas, table_speeds = np.meshgrid([0.425, 1.0, 1.667, 4.0, 8.0], [33.33, 15.0, 5.0])
    table_slip, _, table_omega = peak_on_locus(table_thetas, table_speeds, params)
    figure = plt.figure(figsize=(19, 6.5))
    figure.subplots_adjust(wspace=0.32)
    tick_thetas = np.array([0.3, 0.5, 1.0, 2.0, 4.0, 8.0, 12.0])
    for index, (surface, title) in enumerate([(exact, "λ*(θ, ω) on the peak locus (lumped model)"),
                                              (learnt, "net λ_d = M(θ, ω), 2-16-16-1 tanh")]):
        axes = figure.add_subplot(1, 3, index + 1, projection="3d")
        axes.plot_surface(log_theta, omega, surface, cmap="viridis", vmin=0.0, vmax=1.0,
                          rstride=1, cstride=1, linewidth=0, antialiased=True, alpha=0.9)
        axes.scatter(np.log10(table_thetas), table_omega, table_slip, color="red", s=14,
                     depthshade=False, label="docs/design.md §3 table (v = 33.33, 15, 5 m/s)")
        axes.set_xticks(np.log10(tick_thetas), [f"{t:g}" for t in tick_thetas])
        axes.set_xlabel("road θ")
        axes.set_ylabel("wheel speed ω (rad/s)")
        axes.set_zlabel("slip λ")
        axes.set_zlim(0.0, 1.0)
        axes.view_init(elev=25, azim=-60)
        axes.set_title(title, fontsize=10)
        axes.legend(fontsize=8, loc="upper right")
    axes = figure.add_subplot(1, 3, 3)
    error = learnt - exact
    limit = max(np.max(np.abs(error)), 1e-6)
    mesh = axes.pcolormesh(log_theta, omega, error, cmap="RdBu_r", vmin=-limit, vmax=limit,
                           shading="gouraud")
    figure.colorbar(mesh, ax=axes, label="λ_net − λ*")
    axes.set_xticks(np.log10(tick_thetas), [f"{t:g}" for t in tick_thetas])
    axes.set_xlabel("road θ")
    axes.set_ylabel("wheel speed ω (rad/s)")
    rms = np.sqrt(np.mean(error ** 2))
    axes.set_title(f"net error on the locus: RMS {rms:.1e}, max |e| {np.max(np.abs(error)):.1e}",
                   fontsize=10)
    domain = slip_map.domain
    figure.suptitle(f"Fig. 4: optimal-slip surface over θ ∈ [{domain.theta_min:g}, "
                    f"{domain.theta_max:g}], v ∈ [{domain.speed_min_m_s:g}, "
                    f"{domain.speed_max_m_s:g}] m/s on the locus (ω outside it is clamped)",
                    fontsize=11)
    return figure


def write_figures(out_dir, params: VehicleParameters | None = None,
                  weights_path=None) -> list[Path]:
    """Write the three PNGs into ``out_dir`` (created if needed); returns their paths."""
    params = params or VehicleParameters()
    slip_map = SlipMap.load(weights_path or shipped_weights_path(), params)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = [fixed_wheel_speed_figure(params, slip_map.domain), several_theta_figure(params),
               surface_figure(params, slip_map)]
    paths = []
    for figure, name in zip(figures, FIGURE_NAMES):
        path = out_dir / name
        figure.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(figure)
        paths.append(path)
    return paths


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python3 -m abs_mapping.figures",
                                     description="Write the report's Figs. 1, 2 and 4 as PNG.")
    parser.add_argument("--out", required=True, help="folder to write the PNGs into")
    parser.add_argument("--weights", default=None,
                        help="weights file of the net (default: the shipped one)")
    args = parser.parse_args(argv)
    try:
        paths = write_figures(args.out, weights_path=args.weights)
    except WeightsFileError as error:
        print(f"figures: {error}", file=sys.stderr)
        return 1
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
