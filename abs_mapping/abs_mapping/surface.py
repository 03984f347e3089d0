"""Steady-state mu-lambda curves and the optimal-slip surface lambda*(theta, omega)
(docs/design.md §3).

The report (its Figs. 1, 2 and 4) takes the peak of each steady-state mu-lambda curve and maps the
road parameter theta and the wheel speed omega to a reference slip.  "The peak at fixed omega" is
ill-posed (with v = R*omega/(1 - lambda) the viscous term sigma2*lambda*v grows without bound as
lambda -> 1), so the surface is defined on the peak locus instead:

    lambda*(theta, v)  = interior peak over lambda of mu(lambda, v) at fixed vehicle speed v
                         (abs_plant.tire.optimal_slip),
    omega*(theta, v)   = (1 - lambda*(theta, v)) * v / R        (the wheel speed on the locus),
    lambda*(theta, omega) = lambda*(theta, v) with v solving omega*(theta, v) = omega.

For each theta, v -> omega*(theta, v) is non-decreasing (lambda* does not grow with v, so both
factors of (1 - lambda*)*v grow); :func:`peak_locus_samples` checks this on every grid it builds,
because the inversion relies on it.  Where lambda* = 1 (dry road at low speed) the locus sits at
omega = 0 for a range of v; lambda* is 1 on all of it, so the inversion is still a function.

The surface is defined on a box of roads and vehicle speeds (:class:`SurfaceDomain`); a wheel
speed above the locus at the top speed (e.g. the free-rolling omega0 = 133 rad/s at the start of
a stop) is clamped to the locus there, one below the locus at the bottom speed to the locus at
the bottom speed.

No ROS import: the training command, the figures, the tests and the node share this module.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from abs_plant.quarter_car import VehicleParameters
from abs_plant.tire import optimal_slip, steady_state_mu_distributed, steady_state_mu_lumped

#: Steady-state friction models by name: "lumped" is the plant's (the net is trained on it),
#: "distributed" is the report's (its Figs. 1 and 2).
STEADY_STATE_MU = {"lumped": steady_state_mu_lumped,
                   "distributed": steady_state_mu_distributed}


@dataclass(frozen=True)
class SurfaceDomain:
    """Box of road parameters and vehicle speeds the surface (and the net) is defined on.

    Attributes:
        theta_min, theta_max: road parameter range (dimensionless); the estimator's global
            bounds [0.3, 12] cover every shipped road (dry 0.425 ... ice 8).
        speed_min_m_s: lowest vehicle speed on the locus, m/s.  3 m/s: the ABS still brakes there
            (the run stops at 0.5 m/s), and below it the surface gets steep (on the dry road
            d lambda*/d omega = -0.065 s/rad at 3 m/s and lambda* -> 1 at 2.3 m/s).  Below it the
            reference is held at lambda*(theta, 3 m/s), which keeps >= 97.7 % of the peak
            friction down to 0.6 m/s on every road; the stop left below 3 m/s is <= 0.2 m on the
            dry road and ~2.5 m on ice.
        speed_max_m_s: highest vehicle speed on the locus, m/s (above the 33.33 m/s start, so
            the top edge of the locus at 45 m/s, 130-170 rad/s, lies above free rolling on most
            roads).
    """

    theta_min: float = 0.3
    theta_max: float = 12.0
    speed_min_m_s: float = 3.0
    speed_max_m_s: float = 45.0

    def __post_init__(self):
        if not 0.0 < self.theta_min < self.theta_max:
            raise ValueError(
                f"need 0 < theta_min < theta_max, got {self.theta_min}, {self.theta_max}")
        if not 0.0 < self.speed_min_m_s < self.speed_max_m_s:
            raise ValueError("need 0 < speed_min_m_s < speed_max_m_s, got "
                             f"{self.speed_min_m_s}, {self.speed_max_m_s}")

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def mu_at_wheel_speed(slip_ratio, omega_rad_s, theta, params: VehicleParameters,
                      model: str = "distributed"):
    """Steady-state mu along lambda at a fixed wheel speed (the report's Fig. 1).

    At fixed omega the vehicle speed is v = R*omega/(1 - lambda), so the curve ends at
    lambda < 1 (v, and with it sigma2*lambda*v, grows without bound as lambda -> 1).

    Args:
        slip_ratio: lambda in [0, 1) (array or scalar).
        omega_rad_s: wheel speed omega > 0, rad/s (broadcast with slip_ratio).
        theta: road parameter.
        model: "lumped" or "distributed".

    Returns:
        (mu, vehicle_speed_m_s): arrays of the broadcast shape.
    """
    lam = np.asarray(slip_ratio, dtype=float)
    if np.any(lam >= 1.0) or np.any(lam < 0.0):
        raise ValueError("slip_ratio must lie in [0, 1) at fixed wheel speed")
    speed = params.wheel_radius_m * np.asarray(omega_rad_s, dtype=float) / (1.0 - lam)
    return STEADY_STATE_MU[model](lam, speed, theta, params.tire), speed


def peak_on_locus(theta, vehicle_speed_m_s, params: VehicleParameters, model: str = "lumped"):
    """Point of the peak locus at (theta, v): lambda*, mu* and the wheel speed omega* there.

    Args:
        theta: road parameter(s), broadcast with vehicle_speed_m_s.
        vehicle_speed_m_s: v > 0, m/s.

    Returns:
        (slip_ratio, mu, omega_rad_s) arrays of the broadcast shape, with
        omega = (1 - lambda*)*v/R.
    """
    slip, mu = optimal_slip(theta, vehicle_speed_m_s, params.tire, model)
    omega = (1.0 - slip) * np.asarray(vehicle_speed_m_s, dtype=float) / params.wheel_radius_m
    return slip, mu, omega


def wheel_speed_range(theta, params: VehicleParameters, domain: SurfaceDomain,
                      model: str = "lumped"):
    """Wheel speeds of the locus at the bottom and top speed of the domain, rad/s.

    Returns:
        (omega_low, omega_high): arrays shaped like theta; lambda*(theta, omega) is defined for
        omega_low <= omega <= omega_high and clamped outside.
    """
    theta = np.asarray(theta, dtype=float)
    _, _, low = peak_on_locus(theta, domain.speed_min_m_s, params, model)
    _, _, high = peak_on_locus(theta, domain.speed_max_m_s, params, model)
    return low, high


def optimal_slip_at_wheel_speed(theta, omega_rad_s, params: VehicleParameters,
                                domain: SurfaceDomain, model: str = "lumped",
                                speed_tolerance_m_s: float = 1e-9):
    """lambda*(theta, omega) on the peak locus, with the wheel speed clamped to the domain.

    Inverts v -> omega*(theta, v) (non-decreasing) by a vectorised bisection on
    [speed_min, speed_max]; omega above the top of the locus maps to speed_max, omega below its
    bottom to speed_min.  theta outside [theta_min, theta_max] is clamped as well.

    Args:
        theta: road parameter(s), broadcast with omega_rad_s.
        omega_rad_s: wheel speed(s), rad/s.
        speed_tolerance_m_s: bisection tolerance on the locus speed, m/s.

    Returns:
        (slip_ratio, mu, vehicle_speed_m_s): lambda*, mu* and the locus speed v, arrays of the
        broadcast shape.  On the plateau omega = 0 where lambda* = 1 (dry road near the bottom
        speed) only lambda* is a function of omega; v and mu* are reported at the bottom speed.
    """
    theta_b, omega_b = np.broadcast_arrays(np.asarray(theta, float), np.asarray(omega_rad_s, float))
    th = np.clip(theta_b.ravel(), domain.theta_min, domain.theta_max)
    omega = omega_b.ravel()
    low = np.full(th.shape, domain.speed_min_m_s)
    high = np.full(th.shape, domain.speed_max_m_s)
    omega_low, omega_high = wheel_speed_range(th, params, domain, model)
    # Bisection keeps omega*(low) <= omega < omega*(high); points outside the range stay clamped.
    inside = (omega > omega_low) & (omega < omega_high)
    while np.any(inside & (high - low > speed_tolerance_m_s)):
        middle = 0.5 * (low + high)
        _, _, omega_middle = peak_on_locus(th, middle, params, model)
        below = omega_middle <= omega
        low = np.where(inside & below, middle, low)
        high = np.where(inside & ~below, middle, high)
    speed = np.where(omega >= omega_high, domain.speed_max_m_s,
                     np.where(omega <= omega_low, domain.speed_min_m_s, 0.5 * (low + high)))
    slip, mu, _ = peak_on_locus(th, speed, params, model)
    shape = theta_b.shape
    return slip.reshape(shape), mu.reshape(shape), speed.reshape(shape)


@dataclass(frozen=True)
class LocusSamples:
    """Points of the peak locus on a (theta, v) grid, flattened (all arrays shape (n,)).

    Attributes:
        theta: road parameter.
        vehicle_speed_m_s: locus speed v, m/s.
        omega_rad_s: wheel speed on the locus, (1 - lambda*)*v/R, rad/s.
        slip_ratio: lambda*(theta, v).
        mu: mu*(theta, v), the peak friction coefficient.
    """

    theta: np.ndarray
    vehicle_speed_m_s: np.ndarray
    omega_rad_s: np.ndarray
    slip_ratio: np.ndarray
    mu: np.ndarray


def peak_locus_samples(params: VehicleParameters, domain: SurfaceDomain, theta_count: int,
                       speed_count: int, model: str = "lumped") -> LocusSamples:
    """The locus on a grid log-spaced in theta and in v (the surface is steepest at low speed).

    Each sample is an exact (theta, omega) -> lambda* pair: walking v along the locus gives the
    wheel speeds, so no inversion is needed.  Used for the training set and, denser, for the
    accuracy tests.

    Raises:
        ValueError: if omega* decreases anywhere along v for some theta of the grid (then
            lambda*(theta, omega) would not be a function and the parametrisation by omega fails).
    """
    if theta_count < 2 or speed_count < 2:
        raise ValueError("need at least 2 theta and 2 speed samples")
    thetas = np.geomspace(domain.theta_min, domain.theta_max, theta_count)
    speeds = np.geomspace(domain.speed_min_m_s, domain.speed_max_m_s, speed_count)
    theta_grid, speed_grid = np.meshgrid(thetas, speeds, indexing="ij")
    slip, mu, omega = peak_on_locus(theta_grid, speed_grid, params, model)
    # Allow the peak finder's own tolerance (1e-7 in lambda -> ~2e-5 rad/s) on flat stretches.
    if np.any(np.diff(omega, axis=1) < -1e-4):
        bad = thetas[np.any(np.diff(omega, axis=1) < -1e-4, axis=1)]
        raise ValueError(f"wheel speed on the peak locus decreases with v for theta = {bad}")
    return LocusSamples(theta=theta_grid.ravel(), vehicle_speed_m_s=speed_grid.ravel(),
                        omega_rad_s=omega.ravel(), slip_ratio=slip.ravel(), mu=mu.ravel())
