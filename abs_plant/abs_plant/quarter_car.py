"""Quarter-vehicle braking plant with lumped LuGre friction (docs/design.md §2).

    m*v_dot     = F
    I*omega_dot = -R*F - K_b*P - delta_w*omega      (omega >= 0: the brake holds a stopped wheel)
    z_dot       = v_r - theta*sigma0*|v_r|/g(v_r)*z - kappa*R*|omega|*z,   v_r = R*omega - v
    F           = F_z*(sigma0*z + sigma1*z_dot + sigma2*v_r)
    P_dot       = u_a,  P clipped to [0, P_max]
    tau*u_a_dot = u_d - u_a,   u_d(t) = u(t - d*T_s),  u clipped to [-U_max, U_max]
    x_dot       = v

The brake actuator (abs_plant.road.BrakeModel): the clipped command u waits d whole samples in a
queue (PlantState.queued_pressure_rates_bar_s) and the applied rate u_a (PlantState.
applied_pressure_rate_bar_s) follows the delayed command u_d, held over the period, through the
first-order lag tau.  Discretisation: u_a is integrated exactly within each sub-step,
u_a(t) = u_d + (u_a0 - u_d)*exp(-t/tau), so the pressure gains the exact integral
u_d*h + (u_a0 - u_d)*tau*(1 - exp(-h/tau)) over a sub-step h (then the limits, as before), and
the sub-steps chain to the exact solution over the period.  u_a is the hydraulics' state: it is
not reset when P sits at a limit.  With tau = 0 and d = 0, u_a = u and every number is what it
was without the actuator (the kernel takes the old branch).

One control period is integrated in ``substeps`` equal sub-steps.  In each sub-step v_r and omega
are frozen, the bristle state gets its exact exponential update (stable however stiff it is), and
v and omega receive the exact impulse of the friction force over the sub-step (the integral of z
from the exponential solution, sigma1 times the change in z, sigma2 times v_r*dt).  Halving the
sub-step changes stopping distances by far less than 0.05 % (tests/test_plant_convergence.py).

No ROS import: the node, the one-process loop, the estimator and the mapping share this code.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from abs_plant.tire import (LuGreParameters, bristle_decay_rate, bristle_step, compiled,
                            stribeck_level)

GRAVITY_M_S2 = 9.8


@dataclass(frozen=True)
class VehicleParameters:
    """Pinned quarter-vehicle parameters of docs/design.md §2 (Table 1 of the report plus limits).

    Attributes:
        mass_kg: quarter-vehicle mass m, kg.
        wheel_radius_m: rolling radius R, m.
        wheel_inertia_kg_m2: wheel moment of inertia I, kg*m^2 (as printed: about ten times a
            real car wheel; kept because every benchmark uses it).
        normal_force_n: F_z = m*g with g = 9.8, N.
        brake_gain_nm_per_bar: K_b, brake torque per brake pressure, N*m/bar.
        wheel_viscous_damping_nms: delta_w, N*m*s (0: not given in the report).
        pressure_max_bar: P_max, bar.
        pressure_rate_max_bar_s: U_max, bar/s.
        tire: lumped LuGre parameters.
    """

    mass_kg: float = 275.0
    wheel_radius_m: float = 0.25
    wheel_inertia_kg_m2: float = 12.891
    normal_force_n: float = 2695.0
    brake_gain_nm_per_bar: float = 25.0
    wheel_viscous_damping_nms: float = 0.0
    pressure_max_bar: float = 200.0
    pressure_rate_max_bar_s: float = 2000.0
    tire: LuGreParameters = field(default_factory=LuGreParameters)

    def as_dict(self) -> dict:
        """Flat dict of every parameter (tyre parameters prefixed ``tire.``)."""
        flat = {k: v for k, v in asdict(self).items() if k != "tire"}
        flat.update({f"tire.{k}": v for k, v in self.tire.as_dict().items()})
        return flat

    def with_overrides(self, **overrides) -> "VehicleParameters":
        """Copy with some fields replaced; keys ``tire.<name>`` replace tyre fields."""
        tire_changes = {k[5:]: v for k, v in overrides.items() if k.startswith("tire.")}
        own = {k: v for k, v in overrides.items() if not k.startswith("tire.")}
        return replace(self, tire=replace(self.tire, **tire_changes), **own)

    def with_values_from(self, values: dict) -> "VehicleParameters":
        """Copy with the fields that ``values`` names (as_dict() names; other keys, e.g. a
        node's own parameters, are ignored) -- how every node reads its vehicle parameters.
        """
        return self.with_overrides(**{name: values[name] for name in self.as_dict()
                                      if name in values})


#: (name, description, range) of every vehicle parameter, for the nodes that declare them as
#: ROS parameters; names match VehicleParameters.as_dict(), so ``tire.*`` become nested YAML keys.
VEHICLE_PARAMETERS = [
    ("mass_kg", "quarter-vehicle mass m, kg", (1.0, 5000.0)),
    ("wheel_radius_m", "rolling radius R, m", (0.05, 2.0)),
    ("wheel_inertia_kg_m2", "wheel moment of inertia I, kg*m^2 (the report's 12.891 is about ten "
     "times a real wheel)", (0.01, 100.0)),
    ("normal_force_n", "normal force F_z on the wheel, N (= m*g with g = 9.8)", (1.0, 50000.0)),
    ("brake_gain_nm_per_bar", "brake gain K_b, N*m per bar", (0.1, 1000.0)),
    ("wheel_viscous_damping_nms", "wheel viscous damping delta_w, N*m*s", (0.0, 100.0)),
    ("pressure_max_bar", "actuator pressure limit P_max, bar", (1.0, 1000.0)),
    ("pressure_rate_max_bar_s", "actuator pressure-rate limit U_max, bar/s", (1.0, 1e5)),
    ("tire.sigma0_per_m", "LuGre lumped stiffness sigma0, 1/m", (1.0, 1e4)),
    ("tire.sigma1_s_per_m", "LuGre lumped damping sigma1, s/m", (0.0, 100.0)),
    ("tire.sigma2_s_per_m", "LuGre viscous damping sigma2, s/m", (0.0, 1.0)),
    ("tire.mu_coulomb", "normalised Coulomb friction mu_c", (0.01, 5.0)),
    ("tire.mu_static", "normalised static friction mu_s", (0.01, 5.0)),
    ("tire.stribeck_speed_m_s", "Stribeck relative velocity v_s, m/s", (0.01, 100.0)),
    ("tire.kappa_per_m", "lumped load-distribution constant kappa, 1/m", (0.0, 100.0)),
    ("tire.patch_length_m", "contact patch length L, m (distributed model only)", (0.01, 2.0)),
]


@dataclass
class PlantState:
    """State of the quarter vehicle.

    Attributes:
        vehicle_speed_m_s: v, m/s.
        omega_rad_s: wheel speed, rad/s (never negative).
        bristle_deflection_m: lumped bristle state z, m.
        brake_pressure_bar: P, bar.
        distance_m: travelled distance x, m.
        friction_force_n: mean friction force F over the last sub-step, N (negative while
            braking); 0 before the first step.
        applied_pressure_rate_bar_s: the brake's applied pressure rate u_a at this instant,
            bar/s (the lag's state; equals the last delayed command without a lag).
        queued_pressure_rates_bar_s: the clipped commands still in the transport delay, oldest
            first (the next one applied first); as many as the delay has samples.
    """

    vehicle_speed_m_s: float = 33.33
    omega_rad_s: float = 133.33
    bristle_deflection_m: float = 0.0
    brake_pressure_bar: float = 0.0
    distance_m: float = 0.0
    friction_force_n: float = 0.0
    applied_pressure_rate_bar_s: float = 0.0
    queued_pressure_rates_bar_s: tuple[float, ...] = ()


def free_rolling_state(vehicle_speed_m_s: float, params: VehicleParameters,
                       delay_samples: int = 0) -> PlantState:
    """Wheel rolling freely at speed v: omega = v/R, z = 0, P = 0 (the pinned initial state),
    the brake at rest with ``delay_samples`` zero commands in its transport delay.
    """
    return PlantState(vehicle_speed_m_s=vehicle_speed_m_s,
                      omega_rad_s=vehicle_speed_m_s / params.wheel_radius_m,
                      queued_pressure_rates_bar_s=(0.0,) * delay_samples)


def clip_pressure_rate(pressure_rate_bar_s: float, params: VehicleParameters) -> float:
    """Clip a commanded pressure rate u to [-U_max, U_max], bar/s."""
    limit = params.pressure_rate_max_bar_s
    return min(max(pressure_rate_bar_s, -limit), limit)


class QuarterCar:
    """Integrates the quarter vehicle one control period at a time.

    Args:
        params: vehicle and tyre parameters.
        substeps: sub-steps per control period (>= 1).
        brake_lag_s: time constant tau of the brake's first-order lag, s (0: none).  The
            transport delay is the length of the state's command queue (free_rolling_state).
    """

    def __init__(self, params: VehicleParameters, substeps: int = 10, brake_lag_s: float = 0.0):
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        if not brake_lag_s >= 0.0:
            raise ValueError(f"brake_lag_s must be >= 0, got {brake_lag_s}")
        self.params = params
        self.substeps = int(substeps)
        self.brake_lag_s = float(brake_lag_s)
        self._constants = plant_constants(params)
        # Load the compiled sub-steps now, for the argument types step() passes (a Scenario's
        # read-only road arrays): the first load in a process starts LLVM, about 0.5 s, which
        # in the first control period would stall a run on the clock.
        _integrate_period(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, _WARM_UP_ROAD,
                          _WARM_UP_ROAD, self._constants)

    def step(self, state: PlantState, pressure_rate_bar_s: float, scenario,
             period_s: float) -> PlantState:
        """Advance ``state`` by ``period_s`` with the command u; returns a new state.

        The command joins the end of the state's delay queue and the queue's oldest command is
        held over the period as the lag's input (u itself without a delay).

        Args:
            state: state at the start of the period.
            pressure_rate_bar_s: commanded dP/dt, bar/s (clipped to +-U_max; must be finite).
            scenario: the road theta(x), as an :class:`abs_plant.road.Scenario` (its
                ``road_starts_m`` and ``road_thetas``).
            period_s: control period, s.
        """
        if not math.isfinite(pressure_rate_bar_s):
            raise ValueError(f"pressure rate must be finite, got {pressure_rate_bar_s}")
        queue = state.queued_pressure_rates_bar_s + (
            clip_pressure_rate(pressure_rate_bar_s, self.params),)
        v, omega, z, pressure, x, force, applied = _integrate_period(
            state.vehicle_speed_m_s, state.omega_rad_s, state.bristle_deflection_m,
            state.brake_pressure_bar, state.distance_m, state.friction_force_n,
            state.applied_pressure_rate_bar_s, queue[0], self.brake_lag_s,
            period_s / self.substeps, self.substeps, scenario.road_starts_m,
            scenario.road_thetas, self._constants)
        return PlantState(vehicle_speed_m_s=v, omega_rad_s=omega, bristle_deflection_m=z,
                          brake_pressure_bar=pressure, distance_m=x, friction_force_n=force,
                          applied_pressure_rate_bar_s=applied,
                          queued_pressure_rates_bar_s=queue[1:])

    def friction_coefficient(self, state: PlantState) -> float:
        """mu = -F/F_z from the mean force of the last sub-step (0 before any step)."""
        return -state.friction_force_n / self.params.normal_force_n


#: A road as Scenario keeps it (a read-only float array) for QuarterCar's warm-up call.
_WARM_UP_ROAD = np.zeros(1)
_WARM_UP_ROAD.flags.writeable = False

#: The constants of :func:`_integrate_period`, by name (a namedtuple is a heterogeneous tuple
#: with attribute access in numba's nopython mode): the kernel reads every field by its name, so
#: the order of the fields lives here only.  Every field is a float (the kernel's one signature).
PlantConstants = namedtuple("PlantConstants", [
    "mass_kg", "wheel_radius_m", "wheel_inertia_kg_m2", "normal_force_n",
    "brake_gain_nm_per_bar", "wheel_viscous_damping_nms", "pressure_max_bar",
    "sigma0_per_m", "sigma1_s_per_m", "sigma2_s_per_m", "mu_coulomb", "mu_static",
    "stribeck_speed_m_s", "kappa_per_m"])


def plant_constants(params: VehicleParameters) -> PlantConstants:
    """The :class:`PlantConstants` of ``params``: each field is the vehicle's or its tyre's
    parameter of that name, as a float (QuarterCar builds them once).
    """
    return PlantConstants(**{
        name: float(getattr(params.tire if hasattr(params.tire, name) else params, name))
        for name in PlantConstants._fields})


@compiled
def _integrate_period(v, omega, z, pressure, x, force, applied, u, lag, h, substeps,
                      road_starts_m, road_thetas, constants):
    """QuarterCar.step's sub-steps (compiled): the state (v m/s, omega rad/s, z m, P bar,
    x m, F N, applied pressure rate u_a bar/s) after ``substeps`` sub-steps of h s, the brake's
    input held at the (delayed, clipped) rate u bar/s and its lag tau = ``lag`` s (0: u_a = u).

    road_starts_m, road_thetas: the road's breakpoints (sorted) and their theta; constants:
    QuarterCar._constants, a :class:`PlantConstants` (m, R, I, F_z, K_b, delta_w, P_max, then
    the LuGre parameters), read by name.
    """
    c = constants
    m, radius, inertia, fz = c.mass_kg, c.wheel_radius_m, c.wheel_inertia_kg_m2, c.normal_force_n
    kb, damping, p_max = c.brake_gain_nm_per_bar, c.wheel_viscous_damping_nms, c.pressure_max_bar
    sigma0, sigma1, sigma2 = c.sigma0_per_m, c.sigma1_s_per_m, c.sigma2_s_per_m
    mu_c, mu_s, v_s, kappa = c.mu_coulomb, c.mu_static, c.stribeck_speed_m_s, c.kappa_per_m
    uniform = road_starts_m.shape[0] == 1
    if lag > 0.0:
        decay = math.exp(-h / lag)          # u_a's exact decay over one sub-step
        lag_gain = lag * (1.0 - decay)      # integral of exp(-t/tau) over one sub-step
    else:
        applied = u
    for _ in range(substeps):
        if uniform:
            theta = road_thetas[0]
        else:  # Scenario.theta_at: the last segment starting at or before x (the first before 0)
            theta = road_thetas[max(np.searchsorted(road_starts_m, x, side="right") - 1, 0)]
        v_r = radius * omega - v
        level = stribeck_level(v_r, mu_c, mu_s, v_s)
        rate = bristle_decay_rate(v_r, omega, theta, radius, sigma0, kappa, level)
        z_new, z_integral = bristle_step(z, v_r, rate, h)
        impulse = fz * (sigma0 * z_integral + sigma1 * (z_new - z) + sigma2 * v_r * h)
        force = impulse / h
        # Pressure is linear in time within the sub-step (without a lag) unless it hits a limit;
        # with a lag it gains the exact integral of u_a(t) (the module docstring).
        if lag > 0.0:
            pressure_new = pressure + u * h + (applied - u) * lag_gain
            applied = u + (applied - u) * decay
        else:
            pressure_new = pressure + u * h
        if pressure_new < 0.0:
            pressure_new = 0.0
        if p_max < pressure_new:
            pressure_new = p_max
        brake_impulse = kb * 0.5 * (pressure + pressure_new) * h
        v_new = v + impulse / m
        if v_new < 0.0:
            v_new = 0.0
        omega_new = omega + (-radius * impulse - brake_impulse - damping * omega * h) / inertia
        # The brake is a friction torque: it stops the wheel but never turns it backwards,
        # and holds it locked while K_b*P exceeds the tyre torque.
        if omega_new < 0.0:
            omega_new = 0.0
        x += 0.5 * (v + v_new) * h
        v, omega, z, pressure = v_new, omega_new, z_new, pressure_new
    return v, omega, z, pressure, x, force, applied
