"""Nonlinear road-parameter observer (report eqs. (13)-(17), fixed as in docs/design.md §4).

The observer sees only the measured wheel speed omega and the brake pressure P (brake torque
K_b*P, torque input u_r = -K_b*P); it never reads the vehicle speed.  It runs a copy of the
quarter-car dynamics in the report's coordinates

    eta = R*m*v + I*omega          (N*m*s; the tyre force cancels in eta_dot = u_r)
    chi = I*omega + R*F_z*sigma1*z (N*m*s)
    z                              (bristle deflection, m)

    eta_dot = u_r + k1*e
    chi_dot = -(sigma0/sigma1)*(chi - I*omega) - R*F_z*sigma2*v_r + u_r + k2*e
    z_dot   = v_r - theta_hat*phi - psi + k3*e - alpha*(1 + theta_hat)*e
    e       = omega - omega_hat,  omega_hat = (chi - R*F_z*sigma1*z)/I
    phi     = sigma0*|v_r|*z/g(v_r),  psi = kappa*R*|omega|*z,  v_r = R*omega - v_hat,
    v_hat   = (eta - I*omega)/(R*m)

and adapts theta_hat with the gradient law theta_hat_dot = gamma*phi*e, projected onto
[theta_min, theta_max] (the sign follows from the Lyapunov function, docs/design.md §4).  With
``normalise_adaptation`` the gain is divided by the current excitation (the quasi-steady
sensitivity of omega_dot to theta, which changes ~10^4-fold between dry and ice), so the
adaptation loop has the same bandwidth on every road.

Discretisation: each sample interval is integrated in ``substeps`` sub-steps with omega and P
interpolated linearly between the two samples.  Inside a sub-step v_r and omega are frozen, the
stiff bristle equation (with the z-channel output injection, which is linear in z) gets the exact
exponential update of :func:`abs_plant.tire.bristle_step`, and the output error that drives the
adaptation is taken at the start of the sub-step.

No ROS import: the node, the offline tests and replays run this same code.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass, fields, replace

import numpy as np

from abs_plant.quarter_car import VehicleParameters
from abs_plant.tire import bristle_decay_rate, bristle_step, compiled, stribeck_level


@dataclass(frozen=True)
class ObserverParameters:
    """Tuning of the theta observer (defaults: docs/design.md §4).

    Attributes:
        period_s: nominal sample period T_s, s.
        substeps: sub-steps per nominal period (a longer interval gets proportionally more).
        theta_min, theta_max: projection bounds of theta_hat (dimensionless).
        theta_initial: theta_hat before any adaptation (dimensionless).  theta_max: the
            estimate then converges from the slippery side on every road, so until it is
            valid it under-states the grip (a slip reference from it is conservative).
        adaptation_gain: gamma.  Normalised law: the bandwidth^2 of the adaptation loop, 1/s^2.
            Plain law (``normalise_adaptation=False``, the report's): gamma of
            theta_hat_dot = gamma*phi*e, in 1/(m*rad).
        normalise_adaptation: divide the gain by the current excitation (see module docstring).
        sensitivity_floor_rad_s2: regularisation of the normalisation, rad/s^2 per unit theta.
        momentum_injection: k1, injection of e into eta_dot, N*m*s/rad (0: eta is integrated
            exactly from the known input; see docs/design.md §4 on why injecting there is harmful).
        wheel_speed_injection_per_s: bandwidth b of the output injection as it acts on
            omega_hat, 1/s.  It fixes k2 = I*(b - sigma0/sigma1): eq. (14) already injects
            I*sigma0/sigma1 (181.5 1/s) through chi, and k2 moves that to b (docs/design.md §4).
        bristle_injection: k3 <= 0, injection of e into z_dot, m/rad (<= 0: since omega_hat
            falls as z_hat grows, only that sign damps the output error).
        alpha_scale: 1/(2*(lambda_min(Q) - epsilon)) of the alpha(.) injection of eq. (15),
            s^2*m/rad; 0 switches the alpha term off.
        relative_speed_min_m_s: adaptation runs only while v_r_hat <= -this (braking slip), m/s.
        vehicle_speed_min_m_s: adaptation frozen while v_hat is below this (standstill), m/s.
        wheel_speed_min_rad_s: adaptation frozen while omega is below this (locked wheel: the
            brake holds it and omega carries no friction information), rad/s.
        valid_excited_time_s: excited time needed before the estimate is valid, s.
        stale_time_s: unexcited time after which the excited time is forgotten, s.
        residual_time_constant_s: time constant of the mean-square output residual, s.
        residual_max_rad_s: largest RMS output residual of a valid estimate, rad/s.
        max_bridge_s: longest interval between samples that is bridged by the model; longer
            gaps reinitialise the observer, s.
        omega_limit_rad_s: samples with |omega| above this are rejected as implausible, rad/s.
        pressure_limit_bar: samples with |P| above this are rejected as implausible, bar.
    """

    period_s: float = 1e-3
    substeps: int = 10
    theta_min: float = 0.3
    theta_max: float = 12.0
    theta_initial: float = 12.0
    adaptation_gain: float = 900.0
    normalise_adaptation: bool = True
    sensitivity_floor_rad_s2: float = 0.05
    momentum_injection: float = 0.0
    wheel_speed_injection_per_s: float = 50.0
    bristle_injection: float = 0.0
    alpha_scale: float = 0.0
    relative_speed_min_m_s: float = 0.4
    vehicle_speed_min_m_s: float = 1.0
    wheel_speed_min_rad_s: float = 1.0
    valid_excited_time_s: float = 0.2
    stale_time_s: float = 0.5
    residual_time_constant_s: float = 0.02
    residual_max_rad_s: float = 0.25
    max_bridge_s: float = 0.5
    omega_limit_rad_s: float = 1000.0
    pressure_limit_bar: float = 1000.0

    def __post_init__(self):
        checks = {
            "period_s": self.period_s > 0.0,
            "substeps": self.substeps >= 1,
            "theta_min": 0.0 < self.theta_min < self.theta_max,
            "theta_initial": self.theta_min <= self.theta_initial <= self.theta_max,
            "adaptation_gain": self.adaptation_gain >= 0.0,
            "wheel_speed_injection_per_s": self.wheel_speed_injection_per_s >= 0.0,
            "sensitivity_floor_rad_s2": self.sensitivity_floor_rad_s2 > 0.0,
            "alpha_scale": self.alpha_scale >= 0.0,
            "bristle_injection": self.bristle_injection <= 0.0,
            "residual_time_constant_s": self.residual_time_constant_s > 0.0,
            "max_bridge_s": self.max_bridge_s >= self.period_s,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"ObserverParameters.{name} out of range: {getattr(self, name)}")


@dataclass(frozen=True)
class ObserverState:
    """Internal state of the observer.

    Attributes:
        eta_n_m_s: eta_hat = R*m*v_hat + I*omega_hat, N*m*s.
        chi_n_m_s: chi_hat = I*omega_hat + R*F_z*sigma1*z_hat, N*m*s.
        bristle_deflection_m: z_hat, m.
        theta_hat: road parameter estimate (dimensionless).
    """

    eta_n_m_s: float
    chi_n_m_s: float
    bristle_deflection_m: float
    theta_hat: float


@dataclass(frozen=True)
class RoadEstimate:
    """What the observer reports after each sample.

    Attributes:
        theta_hat: road parameter estimate (dimensionless).
        vehicle_speed_hat_m_s: observer's vehicle speed, m/s.
        valid: enough excitation for long enough and a small output residual.
        accepted: False when this sample was rejected (the estimate is the held one).
        omega_hat_rad_s: observer's wheel speed at the sample, rad/s.
        relative_speed_hat_m_s: v_r_hat = R*omega - v_hat, m/s.
        residual_rms_rad_s: low-passed RMS of omega - omega_hat, rad/s.
        excited: adaptation ran during the last interval.
    """

    theta_hat: float
    vehicle_speed_hat_m_s: float
    valid: bool
    accepted: bool
    omega_hat_rad_s: float
    relative_speed_hat_m_s: float
    residual_rms_rad_s: float
    excited: bool


@dataclass
class ObserverCounters:
    """Why samples were not simply integrated (counts since construction, never reset)."""

    rejected_samples: int = 0
    bridged_gaps: int = 0
    gap_resets: int = 0
    resets: int = 0


class ThetaObserver:
    """Fixed-step discrete theta observer; call :meth:`step` once per sample.

    Args:
        vehicle: vehicle and tyre parameters the observer's model uses (m, R, I, F_z, K_b, LuGre).
        params: observer tuning.
    """

    def __init__(self, vehicle: VehicleParameters | None = None,
                 params: ObserverParameters | None = None):
        self.vehicle = vehicle or VehicleParameters()
        self.params = params or ObserverParameters()
        v = self.vehicle
        if v.wheel_viscous_damping_nms != 0.0:
            # eta_dot = u_r holds only without wheel damping (docs/design.md §4): refuse, do not
            # mislead.
            raise ValueError("the observer's coordinates assume wheel_viscous_damping_nms = 0")
        self._r_m = v.mass_kg * v.wheel_radius_m
        self._z_to_chi = v.wheel_radius_m * v.normal_force_n * v.tire.sigma1_s_per_m
        self._constants = self._interval_constants()
        # Load the compiled interval now (the first load in a process starts LLVM, about 0.5 s):
        # in the first sample it would stall the lockstep.  One sub-step of length 0 from rest.
        _propagate_interval(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1, False,
                            self._constants)
        self.counters = ObserverCounters()
        self._forget()

    def _interval_constants(self) -> IntervalConstants:
        """Everything _propagate_interval needs, by name.  The products are grouped as its
        formulas group them, so the results are bit-identical to evaluating them in place.
        """
        v, p = self.vehicle, self.params
        tire = v.tire
        radius, fz = v.wheel_radius_m, v.normal_force_n
        return IntervalConstants(
            radius=float(radius), inertia=float(v.wheel_inertia_kg_m2),
            z_to_chi=float(self._z_to_chi), r_m=float(self._r_m),
            neg_kb=float(-v.brake_gain_nm_per_bar),
            neg_radius_fz_sigma0=float(-radius * fz * tire.sigma0_per_m),
            radius_fz_sigma2=float(radius * fz * tire.sigma2_s_per_m),
            inertia_injection=float(v.wheel_inertia_kg_m2 * p.wheel_speed_injection_per_s),
            sensitivity_gain=float(radius * fz * tire.sigma0_per_m),
            floor_sq=float(p.sensitivity_floor_rad_s2 ** 2),
            sigma0=float(tire.sigma0_per_m), mu_c=float(tire.mu_coulomb),
            mu_s=float(tire.mu_static), v_s=float(tire.stribeck_speed_m_s),
            kappa=float(tire.kappa_per_m),
            theta_min=float(p.theta_min), theta_max=float(p.theta_max),
            gain=float(p.adaptation_gain), normalise=bool(p.normalise_adaptation),
            k1=float(p.momentum_injection), k3=float(p.bristle_injection),
            neg_v_r_min=float(-p.relative_speed_min_m_s),
            speed_min=float(p.vehicle_speed_min_m_s), omega_min=float(p.wheel_speed_min_rad_s),
            alpha_scale=float(p.alpha_scale),
            residual_time_constant_s=float(p.residual_time_constant_s))

    def retune(self, params: ObserverParameters) -> None:
        """New tuning while running (``ros2 param set`` on the estimator node): takes effect
        from the next sample; the state (estimates, excitation, residual) carries over.
        """
        self.params = params
        self._constants = self._interval_constants()

    # --- lifecycle -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything (counted); the next accepted sample initialises the state."""
        self.counters.resets += 1
        self._forget()

    def _forget(self) -> None:
        self.state: ObserverState | None = None
        self._last_output: RoadEstimate | None = None
        self._clear_history(0.0, 0.0)

    def _clear_history(self, omega_rad_s: float, pressure_bar: float) -> None:
        self._last_omega_rad_s = omega_rad_s
        self._last_pressure_bar = pressure_bar
        self._pending_dt_s = 0.0
        self._mean_square_residual = 0.0
        self._excited_time_s = 0.0
        self._unexcited_time_s = 0.0
        self._excited = False

    def _initialise(self, omega_rad_s: float, pressure_bar: float) -> None:
        """Free rolling: v = R*omega, z = 0 (the pinned initial state of every run)."""
        v = self.vehicle
        omega = max(omega_rad_s, 0.0)
        self.state = ObserverState(
            eta_n_m_s=(self._r_m * v.wheel_radius_m + v.wheel_inertia_kg_m2) * omega,
            chi_n_m_s=v.wheel_inertia_kg_m2 * omega,
            bristle_deflection_m=0.0,
            theta_hat=self.params.theta_initial)
        self._clear_history(omega_rad_s, pressure_bar)

    # --- public step -----------------------------------------------------------------------
    def step(self, omega_rad_s: float, brake_pressure_bar: float, dt_s: float) -> RoadEstimate:
        """Take the sample (omega, P) measured dt_s after the previous one.

        Args:
            omega_rad_s: measured wheel speed, rad/s.
            brake_pressure_bar: measured brake pressure, bar (negative readings count as 0).
            dt_s: time since the previous call, s (ignored for the first sample; the time of
                rejected samples is added to the next accepted one, so gaps are bridged).

        Returns:
            The estimate at this sample.  A rejected sample (non-finite or implausible omega or
            P, dt <= 0 or not finite) returns the held estimate with ``valid=False`` and
            ``accepted=False`` and leaves the state untouched.
        """
        omega, pressure, dt = float(omega_rad_s), float(brake_pressure_bar), float(dt_s)
        p = self.params
        time_ok = math.isfinite(dt) and dt > 0.0
        if not (abs(omega) <= p.omega_limit_rad_s and abs(pressure) <= p.pressure_limit_bar):
            # Also catches NaN and inf (every comparison with NaN fails).  The time still passed:
            # the next accepted sample bridges it.
            if time_ok:
                self._pending_dt_s += dt
            return self._reject()
        pressure = max(pressure, 0.0)
        if self.state is None:
            self._initialise(omega, pressure)
            return self._output(omega)
        if not time_ok:
            return self._reject()
        dt += self._pending_dt_s
        self._pending_dt_s = 0.0
        if dt > p.max_bridge_s:
            # Too long to bridge by the model: start over as after a reset.
            self.counters.gap_resets += 1
            self._initialise(omega, pressure)
            return self._output(omega)
        bridged = dt > 1.5 * p.period_s
        if bridged:
            # Inputs inside a gap are interpolated, not measured: propagate, do not learn.
            self.counters.bridged_gaps += 1
        substeps = max(p.substeps, int(math.ceil(dt / p.period_s * p.substeps - 1e-9)))
        self._propagate(omega, pressure, dt, substeps, adapt=not bridged)
        self._last_omega_rad_s, self._last_pressure_bar = omega, pressure
        return self._output(omega)

    # --- internals -------------------------------------------------------------------------
    def _reject(self) -> RoadEstimate:
        self.counters.rejected_samples += 1
        held = self._last_output
        if held is None:
            return RoadEstimate(theta_hat=self.params.theta_initial, vehicle_speed_hat_m_s=0.0,
                                valid=False, accepted=False, omega_hat_rad_s=0.0,
                                relative_speed_hat_m_s=0.0, residual_rms_rad_s=0.0,
                                excited=False)
        return replace(held, valid=False, accepted=False)

    def _speed_hat(self, eta: float, omega: float) -> float:
        return (eta - self.vehicle.wheel_inertia_kg_m2 * omega) / self._r_m

    def _omega_hat(self, chi: float, z: float) -> float:
        return (chi - self._z_to_chi * z) / self.vehicle.wheel_inertia_kg_m2

    def _propagate(self, omega_end: float, pressure_end: float, dt: float, substeps: int,
                   adapt: bool) -> None:
        s = self.state
        eta, chi, z, theta, self._mean_square_residual, excited = _propagate_interval(
            s.eta_n_m_s, s.chi_n_m_s, s.bristle_deflection_m, s.theta_hat,
            self._mean_square_residual, self._last_omega_rad_s, self._last_pressure_bar,
            omega_end, pressure_end, dt, substeps, adapt, self._constants)
        self.state = ObserverState(eta_n_m_s=eta, chi_n_m_s=chi, bristle_deflection_m=z,
                                   theta_hat=theta)
        self._excited = excited
        if excited:
            self._excited_time_s += dt
            self._unexcited_time_s = 0.0
        else:
            self._unexcited_time_s += dt
            if self._unexcited_time_s > self.params.stale_time_s:
                self._excited_time_s = 0.0

    def _output(self, omega: float) -> RoadEstimate:
        p, s = self.params, self.state
        speed = self._speed_hat(s.eta_n_m_s, omega)
        residual = math.sqrt(self._mean_square_residual)
        valid = (self._excited_time_s >= p.valid_excited_time_s
                 and residual <= p.residual_max_rad_s)
        out = RoadEstimate(theta_hat=s.theta_hat, vehicle_speed_hat_m_s=speed, valid=valid,
                           accepted=True,
                           omega_hat_rad_s=self._omega_hat(s.chi_n_m_s, s.bristle_deflection_m),
                           relative_speed_hat_m_s=self.vehicle.wheel_radius_m * omega - speed,
                           residual_rms_rad_s=residual, excited=self._excited)
        self._last_output = out
        return out


#: The constants of :func:`_propagate_interval`, by name (a namedtuple is a heterogeneous tuple
#: with attribute access in numba's nopython mode): the kernel reads every field by its name,
#: so the order of the fields lives here only.  Every field is a float but ``normalise`` (bool).
IntervalConstants = namedtuple("IntervalConstants", [
    "radius", "inertia", "z_to_chi", "r_m", "neg_kb", "neg_radius_fz_sigma0", "radius_fz_sigma2",
    "inertia_injection", "sensitivity_gain", "floor_sq",
    "sigma0", "mu_c", "mu_s", "v_s", "kappa",
    "theta_min", "theta_max", "gain", "normalise", "k1", "k3",
    "neg_v_r_min", "speed_min", "omega_min", "alpha_scale", "residual_time_constant_s"])


@compiled
def _propagate_interval(eta, chi, z, theta, mean_square, omega0, pressure0, omega_end,
                        pressure_end, dt, substeps, adapt, constants):
    """ThetaObserver's integration of one sample interval (compiled; see the module docstring).

    From the state (eta, chi N*m*s, z m, theta_hat) and the residual's mean square (rad^2/s^2)
    at the previous sample (omega0 rad/s, P0 bar) to the sample (omega_end, pressure_end)
    dt s later, in ``substeps`` sub-steps; theta_hat adapts only if ``adapt``.  constants:
    ThetaObserver._constants, an :class:`IntervalConstants` (read by name).  Returns (eta, chi,
    z, theta_hat, mean_square, excited: whether the adaptation ran in any sub-step).
    """
    c = constants
    radius, inertia, z_to_chi, r_m = c.radius, c.inertia, c.z_to_chi, c.r_m
    neg_kb, neg_radius_fz_sigma0, radius_fz_sigma2 = (c.neg_kb, c.neg_radius_fz_sigma0,
                                                      c.radius_fz_sigma2)
    inertia_injection, sensitivity_gain, floor_sq = (c.inertia_injection, c.sensitivity_gain,
                                                     c.floor_sq)
    sigma0, mu_c, mu_s, v_s, kappa = c.sigma0, c.mu_c, c.mu_s, c.v_s, c.kappa
    theta_min, theta_max, gain = c.theta_min, c.theta_max, c.gain
    normalise, k1, k3 = c.normalise, c.k1, c.k3
    neg_v_r_min, speed_min, omega_min = c.neg_v_r_min, c.speed_min, c.omega_min
    alpha_scale, residual_time_constant_s = c.alpha_scale, c.residual_time_constant_s
    alpha_on = alpha_scale != 0.0
    h = dt / substeps
    decay_tau = math.exp(-h / residual_time_constant_s)
    residual_weight = 1.0 - decay_tau
    omega_change, pressure_change = omega_end - omega0, pressure_end - pressure0
    excited_any = False
    w_end = 0.0
    for j in range(substeps):
        w_start, w_end = w_end, (j + 1) / substeps
        omega = omega0 + omega_change * w_start
        pressure_mean = pressure0 + pressure_change * 0.5 * (w_start + w_end)
        speed = (eta - inertia * omega) / r_m                 # v_hat
        v_r = radius * omega - speed
        error = omega - (chi - z_to_chi * z) / inertia      # taken at the start of the sub-step
        level = stribeck_level(v_r, mu_c, mu_s, v_s)
        phi = sigma0 * abs(v_r) * z / level
        rate = bristle_decay_rate(v_r, omega, theta, radius, sigma0, kappa, level)

        # Braking slip only: a braked wheel running ahead of the vehicle (v_r_hat > 0) means
        # the model has lost v (e.g. a wrong K_b); learning there only makes theta_hat worse.
        if adapt and v_r <= neg_v_r_min and speed >= speed_min and omega >= omega_min:
            excited_any = True
            # theta_hat_dot = gamma*phi*e over the sub-step, projected onto [theta_min, theta_max].
            if normalise:
                # Quasi-steady sensitivity of omega_dot to theta: z_ss = v_r/a, d z_ss/d theta
                # = -phi/a, and omega_dot depends on z through -R*F_z*sigma0/I.
                sensitivity = sensitivity_gain * phi / (rate * inertia)
                step = gain * sensitivity * error / (sensitivity ** 2 + floor_sq)
            else:
                step = gain * phi * error
            theta = theta + step * h
            if theta < theta_min:
                theta = theta_min
            elif theta > theta_max:
                theta = theta_max

        # z channel: k3*e - alpha*(1+theta)*e with e = omega - (chi - c*z)/I is linear in z,
        # so it joins the exact exponential update (stable for any injection gain).  alpha(y) =
        # (theta_max*rho_phi^2 + rho_psi^2)*alpha_scale, eqs. (15)-(16) fixed: rho_phi =
        # sigma0*|v_r|/mu_c bounds the z-Lipschitz constant of phi (g >= mu_c), rho_psi =
        # kappa*R*|omega| that of psi (eq. 16).
        if alpha_on:
            rho_phi = sigma0 * abs(v_r) / mu_c
            rho_psi = kappa * radius * abs(omega)
            injection = k3 - alpha_scale * (theta_max * rho_phi ** 2 + rho_psi ** 2) * (1.0 + theta)
        else:
            injection = k3
        if injection == 0.0:
            forcing, total_rate = v_r, rate   # no injection (the default): exactly the plant's
        else:
            total_rate = rate - injection * z_to_chi / inertia
            forcing = v_r + injection * (omega - chi / inertia)
        z_new, z_integral = bristle_step(z, forcing, total_rate, h)

        torque_input = neg_kb * pressure_mean
        eta_new = eta + (torque_input + k1 * error) * h
        # chi_dot = -(sigma0/sigma1)(chi - I*omega) - ... + k2*e is, with omega_hat's
        # definition, -R*F_z*sigma0*z + (I*sigma0/sigma1 + k2)*e = ... + I*b*e; written so,
        # the bristle integral keeps it exact in z.
        chi_new = chi + (neg_radius_fz_sigma0 * z_integral - radius_fz_sigma2 * v_r * h
                         + torque_input * h + inertia_injection * error * h)
        eta, chi, z = eta_new, chi_new, z_new

        # The wheel cannot turn backwards (the brake is a friction torque): as in the plant,
        # a predicted negative omega_hat is clipped, the clipped momentum going to the brake.
        omega_hat = (chi - z_to_chi * z) / inertia
        if omega_hat < 0.0:
            eta -= inertia * omega_hat
            chi -= inertia * omega_hat
        if (eta - inertia * omega) / r_m < 0.0:
            eta = inertia * omega
        mean_square = decay_tau * mean_square + residual_weight * error * error
    return eta, chi, z, theta, mean_square, excited_any


def observer_parameters(values: dict) -> ObserverParameters:
    """ObserverParameters from the estimator node's parameter values (its field names; others
    ignored, missing ones default).

    Raises:
        ValueError: a parameter or a combination of them is invalid (named in the message).
    """
    names = [f.name for f in fields(ObserverParameters)]
    try:
        return ObserverParameters(**{name: values[name] for name in names if name in values})
    except ValueError as error:  # cross-field checks (e.g. theta_min < theta_max)
        raise ValueError(f"estimator parameters: {error}") from error


def build_observer(values: dict) -> "ThetaObserver":
    """The estimator node's observer from its parameter values (ObserverParameters field names
    and VehicleParameters.as_dict() names; others ignored, missing ones default).  The node and
    the one-process loop of the benchmarks both build it here.

    Raises:
        ValueError: a parameter or a combination of them is invalid (named in the message).
    """
    return ThetaObserver(VehicleParameters().with_values_from(values), observer_parameters(values))


@dataclass(frozen=True)
class EstimateRecord:
    """Observer outputs over a sampled run, numpy arrays of the input length.

    Attributes:
        theta_hat, vehicle_speed_hat_m_s, omega_hat_rad_s, relative_speed_hat_m_s,
        residual_rms_rad_s: as in :class:`RoadEstimate`.
        valid, accepted, excited: booleans per sample.
    """

    theta_hat: np.ndarray
    vehicle_speed_hat_m_s: np.ndarray
    omega_hat_rad_s: np.ndarray
    relative_speed_hat_m_s: np.ndarray
    residual_rms_rad_s: np.ndarray
    valid: np.ndarray
    accepted: np.ndarray
    excited: np.ndarray


def estimate_run(observer: ThetaObserver, time_s, omega_rad_s,
                 brake_pressure_bar) -> EstimateRecord:
    """Feed a sampled run (arrays of equal length: sample times s, omega rad/s, P bar) through
    ``observer`` sample by sample, exactly as the node does, and collect its outputs.
    """
    time_s = np.asarray(time_s, float)
    outputs = []
    previous_time = None
    for time, omega, pressure in zip(time_s, omega_rad_s, brake_pressure_bar):
        dt = 0.0 if previous_time is None else time - previous_time
        outputs.append(observer.step(omega, pressure, dt))
        previous_time = time
    columns = {name: np.array([getattr(o, name) for o in outputs])
               for name in EstimateRecord.__dataclass_fields__}
    return EstimateRecord(**columns)
