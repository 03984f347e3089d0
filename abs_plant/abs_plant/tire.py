"""LuGre tyre/road friction with a road parameter theta (docs/design.md §2 and §3).

Sign convention of Canudas-de-Wit: relative velocity ``v_r = R*omega - v`` is negative while
braking, and so is the friction force ``F``.  The friction coefficient reported everywhere is
``mu = -F / F_z`` (positive while braking).

This module has no ROS dependency; the plant, the road estimator and the mapping net use it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class LuGreParameters:
    """Normalised lumped LuGre parameters (the pinned defaults of docs/design.md §2).

    Attributes:
        sigma0_per_m: rubber longitudinal lumped stiffness sigma0, 1/m.
        sigma1_s_per_m: rubber longitudinal lumped damping sigma1, s/m.
        sigma2_s_per_m: viscous relative damping sigma2, s/m.
        mu_coulomb: normalised Coulomb friction mu_c (dimensionless).
        mu_static: normalised static friction mu_s (dimensionless).
        stribeck_speed_m_s: Stribeck relative velocity v_s, m/s (exponent 1, eq. 6).
        kappa_per_m: load-distribution constant kappa of the lumped model, 1/m.
        patch_length_m: contact patch length L, m (used by the distributed model only).
    """

    sigma0_per_m: float = 181.54
    sigma1_s_per_m: float = 1.0
    sigma2_s_per_m: float = 0.0018
    mu_coulomb: float = 0.6
    mu_static: float = 1.55
    stribeck_speed_m_s: float = 12.5
    kappa_per_m: float = 5.76
    patch_length_m: float = 0.25

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


#: Compiles the scalar kernels of the tyre model and of the loops that call them 20 times per
#: control step (the plant's and the observer's sub-steps): numba, on first call, cached on disk
#: (NUMBA_CACHE_DIR, set by scripts/env.sh).  No fastmath: IEEE operations in the written order,
#: so a compiled expression gives the bits CPython gives for it.
compiled = njit(cache=True)


@compiled
def stribeck_level(relative_velocity_m_s: float, mu_coulomb: float, mu_static: float,
                   stribeck_speed_m_s: float) -> float:
    """g(v_r) = mu_c + (mu_s - mu_c) * exp(-|v_r| / v_s) for one v_r in m/s (a compiled kernel;
    :func:`stribeck` takes a LuGreParameters and arrays).
    """
    return mu_coulomb + (mu_static - mu_coulomb) * math.exp(
        -abs(relative_velocity_m_s) / stribeck_speed_m_s)


def stribeck(relative_velocity_m_s, tire: LuGreParameters):
    """g(v_r) = mu_c + (mu_s - mu_c) * exp(-|v_r| / v_s); works on floats and numpy arrays."""
    if isinstance(relative_velocity_m_s, float):
        return stribeck_level(relative_velocity_m_s, tire.mu_coulomb, tire.mu_static,
                              tire.stribeck_speed_m_s)
    v_r = np.asarray(relative_velocity_m_s, dtype=float)
    return tire.mu_coulomb + (tire.mu_static - tire.mu_coulomb) * np.exp(
        -np.abs(v_r) / tire.stribeck_speed_m_s
    )


@compiled
def bristle_decay_rate(relative_velocity_m_s: float, omega_rad_s: float, theta: float,
                       wheel_radius_m: float, sigma0_per_m: float, kappa_per_m: float,
                       level: float) -> float:
    """Rate a (1/s) of the bristle equation z_dot = v_r - a*z (docs/design.md §2), a compiled
    kernel.

    a = theta*sigma0*|v_r|/g(v_r) + kappa*R*|omega|, with ``level`` = g(v_r) (the
    observer needs it for its regressor too).  For fixed v_r and omega the bristle equation is
    linear in z with this rate, which is what makes the exact exponential update of
    :func:`bristle_step` possible.
    """
    return (theta * sigma0_per_m * abs(relative_velocity_m_s) / level
            + kappa_per_m * wheel_radius_m * abs(omega_rad_s))


@compiled
def bristle_step(z_m: float, relative_velocity_m_s: float, decay_rate_per_s: float,
                 dt_s: float) -> tuple[float, float]:
    """Exact update of z_dot = v_r - a*z over dt with v_r and a held constant (compiled kernel).

    Returns ``(z_new_m, z_integral_m_s)`` where ``z_integral_m_s`` is the integral of z over the
    step, so that the mean force over the step can be formed without resolving the stiff bristle
    time constant (1/a is ~15 us on ice with a locked wheel).
    """
    a = decay_rate_per_s
    if a * dt_s < 1e-9:
        # Practically no decay: z grows linearly (exact to first order in a*dt).
        z_new = z_m + relative_velocity_m_s * dt_s
        return z_new, 0.5 * (z_m + z_new) * dt_s
    z_ss = relative_velocity_m_s / a
    decay = math.exp(-a * dt_s)
    z_new = z_ss + (z_m - z_ss) * decay
    z_integral = z_ss * dt_s + (z_m - z_ss) * (1.0 - decay) / a
    return z_new, z_integral


def steady_state_mu_lumped(slip_ratio, vehicle_speed_m_s, theta, tire: LuGreParameters):
    """Steady-state friction coefficient mu(lambda, v) of the lumped model (z_dot = 0).

    mu = sigma0*lambda / (theta*sigma0*lambda/g(lambda*v) + kappa*(1-lambda)) + sigma2*lambda*v

    Args:
        slip_ratio: lambda in [0, 1] (scalar or array).
        vehicle_speed_m_s: v > 0, m/s (scalar or array, broadcast with slip_ratio).
        theta: road parameter (> 0; larger is more slippery).

    Returns:
        mu, dimensionless, same shape as the broadcast inputs (0 at lambda = 0).
    """
    lam = np.asarray(slip_ratio, dtype=float)
    v = np.asarray(vehicle_speed_m_s, dtype=float)
    g = stribeck(lam * v, tire)
    with np.errstate(invalid="ignore", divide="ignore"):
        bristle = tire.sigma0_per_m * lam / (
            theta * tire.sigma0_per_m * lam / g + tire.kappa_per_m * (1.0 - lam))
    bristle = np.where(lam > 0.0, bristle, 0.0)
    return bristle + tire.sigma2_s_per_m * lam * v


def steady_state_mu_distributed(slip_ratio, vehicle_speed_m_s, theta, tire: LuGreParameters):
    """Steady-state mu(lambda, v) of the distributed LuGre model, uniform load over the patch.

    With g_theta = g(lambda*v)/theta and zeta = g_theta*(1-lambda)/(sigma0*L*lambda):
    mu = g_theta*[1 + zeta*(exp(-1/zeta) - 1)] + sigma2*lambda*v   (docs/design.md §3).
    At lambda = 1 (locked wheel, zeta = 0) this is g_theta + sigma2*v.
    """
    lam = np.asarray(slip_ratio, dtype=float)
    v = np.asarray(vehicle_speed_m_s, dtype=float)
    g_theta = stribeck(lam * v, tire) / theta
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        zeta = g_theta * (1.0 - lam) / (tire.sigma0_per_m * tire.patch_length_m * lam)
        shape = 1.0 + zeta * np.expm1(-1.0 / zeta)
    shape = np.where(lam >= 1.0, 1.0, shape)
    shape = np.where(lam > 0.0, shape, 0.0)
    return g_theta * shape + tire.sigma2_s_per_m * lam * v


# Slip grid for bracketing the peak: dense at small slip, where the peaks of slippery roads are.
_PEAK_BRACKET_GRID = np.unique(np.concatenate([np.linspace(1e-3, 0.2, 200),
                                               np.linspace(0.2, 1.0, 161)]))


def optimal_slip(theta, vehicle_speed_m_s, tire: LuGreParameters, model: str = "lumped",
                 tolerance: float = 1e-7):
    """Interior (first) peak of the steady-state mu(lambda, v) at fixed vehicle speed.

    The viscous term makes mu bimodal on slippery roads at speed (the locked end can be slightly
    higher than the interior peak, docs/design.md §3); an ABS aims for the first peak, so this
    brackets the first local maximum on a grid and refines it with a bounded golden-section
    search.  Where mu rises all the way to lambda = 1 (dry road below ~3 m/s) the peak is the
    edge lambda = 1.

    Args:
        theta: road parameter(s), scalar or array.
        vehicle_speed_m_s: v > 0, m/s, scalar or array (broadcast with theta).
        model: "lumped" (the plant's) or "distributed" (the report's figures).
        tolerance: absolute tolerance on lambda*.

    Returns:
        (slip_ratio, mu) arrays of the broadcast shape: lambda* and mu* = mu(lambda*, v).
    """
    mu_of = {"lumped": steady_state_mu_lumped,
             "distributed": steady_state_mu_distributed}[model]
    theta_b, v_b = np.broadcast_arrays(np.asarray(theta, float),
                                       np.asarray(vehicle_speed_m_s, float))
    th = theta_b.reshape(-1, 1)
    v = v_b.reshape(-1, 1)
    grid = _PEAK_BRACKET_GRID
    mu_grid = mu_of(grid[None, :], v, th, tire)
    rising = mu_grid[:, 1:] > mu_grid[:, :-1]
    # First index i where mu stops rising: mu[i] >= mu[i+1] with mu[i] > mu[i-1].
    falls = ~rising
    first_fall = np.where(falls.any(axis=1), falls.argmax(axis=1), grid.size - 1)
    lo = grid[np.maximum(first_fall - 1, 0)]
    hi = grid[np.minimum(first_fall + 1, grid.size - 1)]
    th1, v1 = th[:, 0], v[:, 0]
    # Vectorised golden-section search on [lo, hi] (mu is unimodal inside the bracket).
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo.copy(), hi.copy()
    c = b - ratio * (b - a)
    d = a + ratio * (b - a)
    fc = mu_of(c, v1, th1, tire)
    fd = mu_of(d, v1, th1, tire)
    while np.max(b - a) > tolerance:
        left = fc > fd  # the maximum lies in [a, d]
        a, b = np.where(left, a, c), np.where(left, d, b)
        kept = np.where(left, c, d)
        kept_mu = np.where(left, fc, fd)
        fresh = np.where(left, b - ratio * (b - a), a + ratio * (b - a))
        fresh_mu = mu_of(fresh, v1, th1, tire)
        c, fc = np.where(left, fresh, kept), np.where(left, fresh_mu, kept_mu)
        d, fd = np.where(left, kept, fresh), np.where(left, kept_mu, fresh_mu)
    slip = 0.5 * (a + b)
    at_edge = first_fall >= grid.size - 1
    slip = np.where(at_edge, 1.0, slip)
    mu = mu_of(slip, v1, th1, tire)
    return slip.reshape(theta_b.shape), mu.reshape(theta_b.shape)
