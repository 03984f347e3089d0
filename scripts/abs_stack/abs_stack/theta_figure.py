"""Plot the road estimate theta_hat against the true theta for a run (PNG).

    plot_theta SCENARIO [--noise STD --seed N] [--report-case] [--t-max S] [--out FILE.png]

(``ros2_ws/install/abs_stack/lib/abs_stack/plot_theta``, on the PATH of no shell: run it as
``python -m abs_stack.theta_figure`` after ``. scripts/env.sh``.)

SCENARIO is a shipped name (dry, wet, snow, ice, dry_to_ice, ice_to_dry) or a scenario file.
The run is offline: the pinned plant with the slip held at lambda* by the full-state oracle and
the theta observer fed the measured omega and brake pressure (abs_estimator.accuracy).
``--report-case`` uses the report's own observer settings (gamma = 1e5, theta_max = 0.5).

:func:`plot_theta` takes plain arrays, so a run summary can draw the same figure from a bag.
matplotlib (Agg) is needed only here.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 (after matplotlib.use: the backend comes first)
import numpy as np  # noqa: E402

#: Accuracy bands drawn on the error panel (the issue's targets, clean and noisy).
ERROR_BANDS = (0.05, 0.10)


def plot_theta(path, time_s, theta, theta_hat, valid=None, title: str = "",
               t_max_s: float | None = None):
    """Write a PNG of theta_hat and theta against time, and of the relative error.

    Args:
        path: output file (.png).
        time_s: sample times, s, shape (n,).
        theta: true road parameter per sample, shape (n,) (from plant_state in a bag).
        theta_hat: estimate per sample, shape (n,) (road_estimate.theta_hat).
        valid: optional booleans, shape (n,) (road_estimate.valid): shaded where False.
        title: figure title.
        t_max_s: optional end of the time axis, s.

    Returns:
        the output path.
    """
    time_s, theta, theta_hat = (np.asarray(a, float) for a in (time_s, theta, theta_hat))
    figure, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(9, 6.5),
                                         gridspec_kw={"height_ratios": [3, 2]})
    top.plot(time_s, theta, color="black", linewidth=2.0, label=r"$\theta$ (true)")
    top.plot(time_s, theta_hat, color="tab:red", linewidth=1.2, label=r"$\hat\theta$")
    top.set_yscale("log")
    top.set_ylabel(r"road parameter $\theta$")
    error = 100.0 * (theta_hat - theta) / theta
    bottom.plot(time_s, error, color="tab:red", linewidth=1.0)
    for band in ERROR_BANDS:
        for sign in (-1.0, 1.0):
            bottom.axhline(sign * 100.0 * band, color="grey", linewidth=0.8,
                           linestyle="--" if band == ERROR_BANDS[0] else ":")
    bottom.set_ylim(-25.0, 25.0)
    bottom.set_ylabel(r"$(\hat\theta - \theta)/\theta$ (%)")
    bottom.set_xlabel("time (s)")
    if valid is not None:
        invalid = ~np.asarray(valid, bool)
        for axis in (top, bottom):
            axis.fill_between(time_s, 0, 1, where=invalid, transform=axis.get_xaxis_transform(),
                              color="tab:blue", alpha=0.12, linewidth=0,
                              label="valid = false" if axis is top else None)
    top.legend(loc="best")
    for axis in (top, bottom):
        axis.grid(True, which="both", alpha=0.3)
    if t_max_s is not None:
        bottom.set_xlim(time_s[0], t_max_s)
    top.set_title(title)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


def main(argv=None) -> int:
    from abs_estimator.accuracy import REPORT_CASE, offline_run, with_omega_noise
    from abs_plant.road import ScenarioError, load_scenario

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", help="shipped scenario name or scenario .yaml path")
    parser.add_argument("--noise", type=float, default=0.0, help="omega noise std, rad/s")
    parser.add_argument("--seed", type=int, default=1, help="noise seed")
    parser.add_argument("--report-case", action="store_true",
                        help="the report's observer settings (gamma = 1e5, theta_max = 0.5)")
    parser.add_argument("--t-max", type=float, default=None, help="end of the time axis, s")
    parser.add_argument("--out", default=None, help="output PNG (default theta_<scenario>.png)")
    args = parser.parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as error:
        print(f"plot_theta: {error}", file=sys.stderr)
        return 2
    if args.noise > 0.0:
        scenario = with_omega_noise(scenario, args.noise, args.seed)
    run = offline_run(scenario, REPORT_CASE if args.report_case else None)
    out = Path(args.out or f"theta_{scenario.name}.png")
    label = "report case" if args.report_case else "normalised observer"
    noise = f", omega noise {args.noise:g} rad/s" if args.noise > 0.0 else ""
    plot_theta(out, run.trajectory.time_s, run.trajectory.theta, run.estimate.theta_hat,
               run.estimate.valid, title=f"{scenario.name}: {label}{noise}", t_max_s=args.t_max)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
