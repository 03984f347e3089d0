"""Vehicle speed and road estimate from omega and a longitudinal accelerometer (issue 16).

No speed sensor, and a vehicle whose brake gain, wheel inertia and mass the ABS does not know:
an extended Kalman filter on

    x = [v, b_a, ln(theta), z]     (m/s, m/s^2, -, m)

    v_dot     = a_x - b_a                 the measured acceleration a_x drives v
    b_a, ln(theta): random walks           accelerometer bias and road parameter
    z_dot     = v_r - theta*sigma0*|v_r|/g(v_r)*z - kappa*R*|omega|*z,  v_r = R*omega - v

with the measured omega (a toothed wheel's reading brought to the sample time first,
:mod:`abs_estimator.toothed_wheel`).  Measurement: the accelerometer's reading over the period,

    a_x = (F_z/m)*(mean over the period of sigma0*z + sigma1*z_dot + sigma2*v_r) + b_a,

so the filter needs only R, F_z/m (= g = 9.8 m/s^2 for every load) and the tyre parameters:
never K_b, I or m alone (docs/field_conditions.md).

Observability.  At low slip the tyre curve's slope is sigma0/kappa on every road, so the
measured mu = -a_x*m/F_z gives the slip, hence v = R*omega/(1 - lambda) and the bias; at the
friction peak dmu/dlambda ~ 0 and neither is observable.  The filter therefore asks for short
*speed probes*: ``slip_scale`` < 1 for a short time (the controller tracks
``slip_scale * lambda_d``) whenever the speed's standard deviation grows past a fraction of v,
not more often than a minimum spacing, only above a speed floor and not in the last part of a
stop (a probe costs braking: on dry, where the whole stop takes ~1.4 s, 2 % of the distance).

Road changes.  A normalised innovation above a gate reopens ln(theta)'s covariance (the road
changed: the old theta is no information) and freezes the v and bias corrections for a while
(the innovation is the road's, not the speed's).  The gate is off while theta is still being
learnt and at low speed (where the wheel sensor's resolution makes large innovations).

Guards against the EKF's linearisation (each found necessary in the closed loop, see
scripts/bench_speed_fusion.py): when the low-passed squared normalised innovation says the
filter is inconsistent (after a large jump its covariance is overconfident), ln(theta) gets a
much larger random walk; an update that would push theta past a bound puts it on the bound and
corrects the others as if theta were known there; v and the bias see the innovation clipped
to a few standard deviations; ln(theta)'s variance never exceeds its prior.  The tyre-model
error (``model_error_std_m_s2``, 0.3 m/s^2) dominates the 0.05 m/s^2 accelerometer noise: with
a toothed wheel and the bristle damping term sigma1*z_dot following omega at once, a smaller
value made v_hat drift 4-8 % on ice.

Discretisation.  The measurement of sample k is the mean over the period (t_{k-1}, t_k], so
it is a function of the state at t_{k-1} and of the inputs over the period: each step first
corrects the state at t_{k-1} with it, then propagates the corrected state to t_k.  Inside the
period omega is interpolated linearly between its two samples and v follows a_x; the period is
cut in ``substeps`` sub-steps, in each of which v_r and omega are frozen at their mid values
and z gets the exact exponential update of :func:`abs_plant.tire.bristle_step` (as the plant's
``_integrate_period``).  The Jacobians are forward differences of that same compiled map.

No ROS import: the node, the tests and the benchmark run this same code.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass, fields, replace

import numpy as np

from abs_estimator.toothed_wheel import ToothedWheelSpeed
from abs_plant.quarter_car import VehicleParameters
from abs_plant.tire import bristle_decay_rate, bristle_step, compiled, stribeck_level


@dataclass(frozen=True)
class FusionSettings:
    """Tuning of :class:`SpeedFusion` (defaults: docs/field_conditions.md).

    Attributes:
        period_s: nominal sample period T_s, s.
        substeps: sub-steps of the tyre model per nominal period (a longer interval gets
            proportionally more).
        theta_min, theta_max: bounds of theta_hat (dimensionless).
        theta_initial: theta_hat at brake onset (dimensionless).  High (slippery) is the
            conservative side: the mapping's reference is then low.
        log_theta_initial_std: prior standard deviation of ln(theta) at onset (uninformative).
        speed_initial_std_m_s: prior standard deviation of v = R*omega at onset, m/s.
        bias_initial_std_m_s2: prior standard deviation of the accelerometer bias, m/s^2.
        bristle_initial_std_m: prior standard deviation of z = 0 at onset, m.
        bias_random_walk_m_s2_sqrt_s: random-walk density of the bias, m/s^2/sqrt(s).
        log_theta_random_walk_sqrt_s: random-walk density of ln(theta), 1/sqrt(s).
        bristle_random_walk_m_sqrt_s: random-walk density of z (tyre-model error), m/sqrt(s).
        model_error_std_m_s2: standard deviation of the tyre model's prediction of a_x, added
            to the accelerometer's own variance, m/s^2.
        gate_sigma: a normalised innovation above this is a road change (dimensionless).
        acquisition_log_theta_std: while std(ln theta) is above this, theta is being learnt
            (onset, road change) and the gate is off (there is nothing to reopen).
        speed_bias_innovation_max: the innovation v and the bias are corrected with is
            clipped to this many of its standard deviations (dimensionless).
        consistency_time_constant_s: time constant of the low-passed squared normalised
            innovation, s.
        consistency_max: above this low-passed squared normalised innovation the filter is
            inconsistent -- theta_hat is wrong by more than its covariance says (the linearisation
            after a large jump is overconfident): ln(theta) gets the random walk below and the
            gate is off.
        inconsistent_log_theta_random_walk_sqrt_s: random-walk density of ln(theta) while
            inconsistent, 1/sqrt(s).
        gate_freeze_s: v and bias corrections frozen for this long after a road change, s.
        gate_speed_min_m_s: no road-change gate while v_hat is below this (the wheel sensor's
            resolution makes large innovations there), m/s.
        probe_slip_scale: slip_scale during a speed probe (dimensionless, in (0, 1]).
        probe_duration_s: length of a speed probe, s.
        probe_spacing_s: least time from the start of a probe to the start of the next, s.
        probe_speed_min_m_s: no probe while v_hat is below this, m/s.
        probe_relative_speed_std: a probe starts when std(v) > this * v_hat (dimensionless).
        probe_remaining_stop_min_s: ... and the stop, at the present deceleration, is at least
            this far from its end (a probe costs braking; near the end of a stop its lesson
            would not be used: on dry the whole stop takes ~1.4 s), s.
        valid_log_theta_std: the estimate is valid while std(ln theta) is below this.
        valid_relative_speed_std: ... and std(v) is below this * v_hat (dimensionless).
        wheel_speed_min_rad_s: no correction while omega is below this (a locked wheel), rad/s.
        vehicle_speed_min_m_s: no correction while v_hat is below this, m/s: there the wheel
            sensor's resolution and the wheel's spin-up when the brake lets go (the tyre then
            pushes the car) make the tyre model's prediction unreliable, and a_x integrated
            alone stays within a few cm/s to the stop.
        free_rolling_acceleration_m_s2: below ``vehicle_speed_min_m_s``, an |a_x - b_a| under
            this means the tyre carries no force, so the wheel rolls freely and v = R*omega:
            v_hat is set to it.  Without, a car the brake has let go of at walking pace keeps
            the v_hat that a_x integrated with a slightly wrong bias gives, which drifts above
            R*omega; the controller then reads a slip the wheel does not have, keeps the brake
            off, and the car rolls on to the time limit.
        max_bridge_s: longest interval between accepted samples bridged by the model; longer
            gaps restart the filter from free rolling, s.
        omega_limit_rad_s: samples with |omega| above this are rejected, rad/s.
        acceleration_limit_m_s2: samples with |a_x| above this are rejected, m/s^2.
        encoder_teeth: teeth of the wheel-speed sensor's toothed wheel; its held reading is
            brought to the sample time (:mod:`abs_estimator.toothed_wheel`).  0: omega is
            measured at the sample (an ideal sensor) and taken as it is.
        encoder_slope_window_s: least time between the two readings whose slope brings a
            reading to the sample time, s.
        encoder_extrapolation_max_s: longest extrapolation of a reading, s.
    """

    period_s: float = 1e-3
    substeps: int = 2
    theta_min: float = 0.3
    theta_max: float = 12.0
    theta_initial: float = 12.0
    log_theta_initial_std: float = 1.5
    speed_initial_std_m_s: float = 0.01
    bias_initial_std_m_s2: float = 0.2
    bristle_initial_std_m: float = 1e-4
    bias_random_walk_m_s2_sqrt_s: float = 0.01
    log_theta_random_walk_sqrt_s: float = 0.2
    bristle_random_walk_m_sqrt_s: float = 1e-4
    model_error_std_m_s2: float = 0.3
    gate_sigma: float = 6.0
    acquisition_log_theta_std: float = 0.2
    speed_bias_innovation_max: float = 3.0
    consistency_time_constant_s: float = 0.02
    consistency_max: float = 9.0
    inconsistent_log_theta_random_walk_sqrt_s: float = 5.0
    gate_freeze_s: float = 0.1
    gate_speed_min_m_s: float = 3.0
    probe_slip_scale: float = 0.3
    probe_duration_s: float = 0.08
    probe_spacing_s: float = 0.4
    probe_speed_min_m_s: float = 5.0
    probe_relative_speed_std: float = 0.01
    probe_remaining_stop_min_s: float = 0.8
    valid_log_theta_std: float = 0.25
    valid_relative_speed_std: float = 0.03
    wheel_speed_min_rad_s: float = 1.0
    vehicle_speed_min_m_s: float = 2.0
    free_rolling_acceleration_m_s2: float = 0.5
    max_bridge_s: float = 0.5
    omega_limit_rad_s: float = 1000.0
    acceleration_limit_m_s2: float = 100.0
    encoder_teeth: int = 48
    encoder_slope_window_s: float = 0.005
    encoder_extrapolation_max_s: float = 0.02

    def __post_init__(self):
        checks = {
            "period_s": self.period_s > 0.0,
            "substeps": self.substeps >= 1,
            "theta_min": 0.0 < self.theta_min < self.theta_max,
            "theta_initial": self.theta_min <= self.theta_initial <= self.theta_max,
            "log_theta_initial_std": self.log_theta_initial_std > 0.0,
            "speed_initial_std_m_s": self.speed_initial_std_m_s > 0.0,
            "bias_initial_std_m_s2": self.bias_initial_std_m_s2 > 0.0,
            "bristle_initial_std_m": self.bristle_initial_std_m > 0.0,
            "bias_random_walk_m_s2_sqrt_s": self.bias_random_walk_m_s2_sqrt_s >= 0.0,
            "log_theta_random_walk_sqrt_s": self.log_theta_random_walk_sqrt_s >= 0.0,
            "bristle_random_walk_m_sqrt_s": self.bristle_random_walk_m_sqrt_s >= 0.0,
            "model_error_std_m_s2": self.model_error_std_m_s2 > 0.0,
            "gate_sigma": self.gate_sigma > 0.0,
            "gate_freeze_s": self.gate_freeze_s >= 0.0,
            "gate_speed_min_m_s": self.gate_speed_min_m_s >= 0.0,
            "acquisition_log_theta_std": self.acquisition_log_theta_std > 0.0,
            "speed_bias_innovation_max": self.speed_bias_innovation_max > 0.0,
            "consistency_time_constant_s": self.consistency_time_constant_s > 0.0,
            "consistency_max": self.consistency_max > 0.0,
            "inconsistent_log_theta_random_walk_sqrt_s":
                self.inconsistent_log_theta_random_walk_sqrt_s >= 0.0,
            "probe_slip_scale": 0.0 < self.probe_slip_scale <= 1.0,
            "probe_duration_s": self.probe_duration_s >= 0.0,
            "probe_spacing_s": self.probe_spacing_s >= self.probe_duration_s,
            "probe_speed_min_m_s": self.probe_speed_min_m_s >= 0.0,
            "probe_relative_speed_std": self.probe_relative_speed_std > 0.0,
            "probe_remaining_stop_min_s": self.probe_remaining_stop_min_s >= 0.0,
            "valid_log_theta_std": self.valid_log_theta_std > 0.0,
            "valid_relative_speed_std": self.valid_relative_speed_std > 0.0,
            "wheel_speed_min_rad_s": self.wheel_speed_min_rad_s >= 0.0,
            "vehicle_speed_min_m_s": self.vehicle_speed_min_m_s >= 0.0,
            "free_rolling_acceleration_m_s2": self.free_rolling_acceleration_m_s2 >= 0.0,
            "max_bridge_s": self.max_bridge_s >= self.period_s,
            "omega_limit_rad_s": self.omega_limit_rad_s > 0.0,
            "acceleration_limit_m_s2": self.acceleration_limit_m_s2 > 0.0,
            "encoder_teeth": (int(self.encoder_teeth) == self.encoder_teeth
                              and self.encoder_teeth >= 0),
            "encoder_slope_window_s": self.encoder_slope_window_s > 0.0,
            "encoder_extrapolation_max_s": self.encoder_extrapolation_max_s >= 0.0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"FusionSettings.{name} out of range: {getattr(self, name)}")


@dataclass(frozen=True)
class FusionEstimate:
    """What the fusion reports after each sample.

    Attributes:
        theta_hat: road parameter estimate (dimensionless, in [theta_min, theta_max]).
        vehicle_speed_hat_m_s: vehicle speed estimate, m/s.
        vehicle_speed_std_m_s: its standard deviation (the filter's), m/s.
        accelerometer_bias_m_s2: accelerometer bias estimate, m/s^2.
        slip_scale: factor for the slip reference at this sample (1, or the probe's while a
            speed probe runs); the controller tracks slip_scale * lambda_d.
        valid: the filter's own covariance says theta_hat and v_hat may be trusted.
        accepted: False when this sample was rejected (the estimate is the held one).
        log_theta_std: standard deviation of ln(theta_hat) (dimensionless).
        normalised_innovation: the accelerometer innovation over its standard deviation.
        road_change: the innovation gate fired at this sample.
    """

    theta_hat: float
    vehicle_speed_hat_m_s: float
    vehicle_speed_std_m_s: float
    accelerometer_bias_m_s2: float
    slip_scale: float
    valid: bool
    accepted: bool
    log_theta_std: float = 0.0
    normalised_innovation: float = 0.0
    road_change: bool = False


@dataclass
class FusionCounters:
    """Why samples were not simply fused (counts since construction, never reset)."""

    rejected_samples: int = 0
    bridged_gaps: int = 0
    gap_resets: int = 0
    resets: int = 0
    road_changes: int = 0
    probes: int = 0
    free_rolling_samples: int = 0


#: The constants of the compiled kernels, by name (see abs_plant.quarter_car.PlantConstants).
FusionConstants = namedtuple("FusionConstants", [
    "radius", "gravity", "sigma0", "sigma1", "sigma2", "mu_c", "mu_s", "v_s", "kappa",
    "log_theta_min", "log_theta_max", "q_bias", "q_log_theta", "q_log_theta_inconsistent",
    "q_bristle", "r_model", "gate_speed_min"])

_SPEED, _BIAS, _LOG_THETA, _BRISTLE = range(4)


class SpeedFusion:
    """The EKF of the module docstring; call :meth:`step` once per sample.

    Args:
        vehicle: what the ABS believes (only R, F_z/m and the tyre parameters are used).
        settings: tuning.
    """

    def __init__(self, vehicle: VehicleParameters | None = None,
                 settings: FusionSettings | None = None):
        self.vehicle = vehicle or VehicleParameters()
        self.settings = settings or FusionSettings()
        self._constants = self._kernel_constants()
        self.counters = FusionCounters()
        s = self.settings
        self._wheel_speed = (ToothedWheelSpeed(s.encoder_teeth, s.encoder_slope_window_s,
                                               s.encoder_extrapolation_max_s)
                             if s.encoder_teeth else None)
        # Load the compiled step now (the first load in a process starts LLVM): in the first
        # sample it would stall the lockstep.
        _fuse_interval(np.zeros(4), np.eye(4), 0.0, 0.0, 0.0, 0.0, 1e-3, 1, True, False, False,
                       6.0, 1.0, 0.5, 3.0, self._constants)
        self._forget()

    def _kernel_constants(self) -> FusionConstants:
        v, s = self.vehicle, self.settings
        tire = v.tire
        return FusionConstants(
            radius=float(v.wheel_radius_m), gravity=float(v.normal_force_n / v.mass_kg),
            sigma0=float(tire.sigma0_per_m), sigma1=float(tire.sigma1_s_per_m),
            sigma2=float(tire.sigma2_s_per_m), mu_c=float(tire.mu_coulomb),
            mu_s=float(tire.mu_static), v_s=float(tire.stribeck_speed_m_s),
            kappa=float(tire.kappa_per_m),
            log_theta_min=math.log(s.theta_min), log_theta_max=math.log(s.theta_max),
            q_bias=float(s.bias_random_walk_m_s2_sqrt_s ** 2),
            q_log_theta=float(s.log_theta_random_walk_sqrt_s ** 2),
            q_log_theta_inconsistent=float(s.inconsistent_log_theta_random_walk_sqrt_s ** 2),
            q_bristle=float(s.bristle_random_walk_m_sqrt_s ** 2),
            r_model=float(s.model_error_std_m_s2 ** 2),
            gate_speed_min=float(s.gate_speed_min_m_s))

    # --- lifecycle -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything (counted); the next accepted sample initialises the state."""
        self.counters.resets += 1
        self._forget()

    def _forget(self) -> None:
        self._state: np.ndarray | None = None
        self._covariance = np.zeros((4, 4))
        self._last_output: FusionEstimate | None = None
        self._clear_history(0.0)

    def _clear_history(self, omega_rad_s: float) -> None:
        self._last_omega_rad_s = omega_rad_s
        self._pending_dt_s = 0.0
        self._freeze_left_s = 0.0
        self._probe_left_s = 0.0
        self._since_probe_start_s = math.inf
        self._innovation = 0.0
        self._mean_square_innovation = 0.0
        self._road_change = False

    def _initialise(self, omega_rad_s: float) -> None:
        """Free rolling at brake onset: v = R*omega, b_a = 0, z = 0, theta uninformative."""
        s = self.settings
        if self._wheel_speed is not None:
            self._wheel_speed.reset()
            omega_rad_s = self._wheel_speed.update(0.0, omega_rad_s)
        omega = max(omega_rad_s, 0.0)
        self._state = np.array([self.vehicle.wheel_radius_m * omega, 0.0,
                                math.log(s.theta_initial), 0.0])
        self._covariance = np.diag([s.speed_initial_std_m_s ** 2, s.bias_initial_std_m_s2 ** 2,
                                    s.log_theta_initial_std ** 2, s.bristle_initial_std_m ** 2])
        self._clear_history(omega_rad_s)

    # --- public step -----------------------------------------------------------------------
    def step(self, omega_rad_s: float, acceleration_m_s2: float,
             acceleration_variance_m2_s4: float, dt_s: float) -> FusionEstimate:
        """Take the sample (omega, a_x) measured dt_s after the previous one.

        Args:
            omega_rad_s: measured wheel speed, rad/s (a toothed wheel's held reading with
                ``encoder_teeth`` > 0).
            acceleration_m_s2: longitudinal acceleration a_x over the period ending at this
                sample, m/s^2 (negative while braking; bias included).
            acceleration_variance_m2_s4: variance of a_x's noise per sample, m^2/s^4 (>= 0;
                negative means "no data", REP 145, and rejects the sample).
            dt_s: time since the previous call, s (ignored for the first sample; the time of
                rejected samples is added to the next accepted one, so gaps are bridged).

        Returns:
            The estimate at this sample.  A rejected sample (non-finite or implausible input,
            dt <= 0 or not finite) returns the held estimate with ``valid=False`` and
            ``accepted=False`` and leaves the state untouched.
        """
        omega, accel = float(omega_rad_s), float(acceleration_m_s2)
        variance, dt = float(acceleration_variance_m2_s4), float(dt_s)
        s = self.settings
        time_ok = math.isfinite(dt) and dt > 0.0
        if not (abs(omega) <= s.omega_limit_rad_s and abs(accel) <= s.acceleration_limit_m_s2
                and 0.0 <= variance < math.inf):
            # Also catches NaN and inf.  The time still passed: the next sample bridges it.
            if time_ok and self._state is not None:
                self._pending_dt_s += dt
            return self._reject()
        if self._state is None:
            self._initialise(omega)
            return self._output()
        if not time_ok:
            return self._reject()
        dt += self._pending_dt_s
        self._pending_dt_s = 0.0
        if dt > s.max_bridge_s:
            self.counters.gap_resets += 1
            self._initialise(omega)
            return self._output()
        if self._wheel_speed is not None:
            omega = self._wheel_speed.update(dt, omega)
        bridged = dt > 1.5 * s.period_s
        if bridged:
            # One reading for a long interval: propagate, do not learn from it.
            self.counters.bridged_gaps += 1
        # A locked wheel (the brake holds it) or a slow car tells nothing reliable about v: the
        # tyre force then depends on v only through the Stribeck slope, weak and of the sign
        # that lets an error in v_hat run away.  Integrate a_x there, learn nothing.
        learn = (not bridged and omega >= s.wheel_speed_min_rad_s
                 and self._state[_SPEED] >= s.vehicle_speed_min_m_s)
        substeps = max(s.substeps, int(math.ceil(dt / s.period_s * s.substeps - 1e-9)))
        freeze = self._freeze_left_s > 0.0
        self._freeze_left_s = max(self._freeze_left_s - dt, 0.0)
        inconsistent = self._mean_square_innovation > s.consistency_max
        tripped, self._innovation = _fuse_interval(
            self._state, self._covariance, self._last_omega_rad_s, omega, accel,
            variance, dt, substeps, learn, freeze, inconsistent, s.gate_sigma,
            s.log_theta_initial_std ** 2, s.acquisition_log_theta_std ** 2,
            s.speed_bias_innovation_max, self._constants)
        self._road_change = tripped
        if (not learn and not bridged and omega >= s.wheel_speed_min_rad_s
                and abs(accel - self._state[_BIAS]) < s.free_rolling_acceleration_m_s2):
            # No tyre force: no slip (see FusionSettings.free_rolling_acceleration_m_s2).
            self._state[_SPEED] = self.vehicle.wheel_radius_m * omega
            self.counters.free_rolling_samples += 1
        if learn:
            weight = 1.0 - math.exp(-dt / s.consistency_time_constant_s)
            self._mean_square_innovation += weight * (self._innovation ** 2
                                                      - self._mean_square_innovation)
        if tripped:
            self.counters.road_changes += 1
            self._freeze_left_s = s.gate_freeze_s
        self._last_omega_rad_s = omega
        self._schedule_probe(dt, accel)
        return self._output()

    # --- internals -------------------------------------------------------------------------
    def _schedule_probe(self, dt: float, accel: float) -> None:
        """A speed probe when std(v) is large, spaced, above the speed floor and with enough
        of the stop left to use what it teaches (v_hat over the deceleration a_x - b_a).
        """
        s = self.settings
        self._since_probe_start_s += dt
        self._probe_left_s = max(self._probe_left_s - dt, 0.0)
        speed = self._state[_SPEED]
        speed_std = math.sqrt(self._covariance[_SPEED, _SPEED])
        if (self._probe_left_s <= 0.0 and self._since_probe_start_s >= s.probe_spacing_s
                and speed > s.probe_speed_min_m_s
                and speed_std > s.probe_relative_speed_std * speed
                and speed > s.probe_remaining_stop_min_s * (self._state[_BIAS] - accel)):
            self.counters.probes += 1
            self._probe_left_s = s.probe_duration_s
            self._since_probe_start_s = 0.0

    def _reject(self) -> FusionEstimate:
        self.counters.rejected_samples += 1
        held = self._last_output
        if held is None:
            return FusionEstimate(theta_hat=self.settings.theta_initial,
                                  vehicle_speed_hat_m_s=0.0, vehicle_speed_std_m_s=math.inf,
                                  accelerometer_bias_m_s2=0.0, slip_scale=1.0, valid=False,
                                  accepted=False, log_theta_std=self.settings.
                                  log_theta_initial_std)
        return replace(held, valid=False, accepted=False, road_change=False)

    def _output(self) -> FusionEstimate:
        s, x, p = self.settings, self._state, self._covariance
        speed = float(x[_SPEED])
        speed_std = math.sqrt(p[_SPEED, _SPEED])
        log_theta_std = math.sqrt(p[_LOG_THETA, _LOG_THETA])
        valid = (log_theta_std < s.valid_log_theta_std
                 and speed_std < s.valid_relative_speed_std * max(speed, 1e-9))
        out = FusionEstimate(
            theta_hat=math.exp(x[_LOG_THETA]), vehicle_speed_hat_m_s=speed,
            vehicle_speed_std_m_s=speed_std, accelerometer_bias_m_s2=float(x[_BIAS]),
            slip_scale=s.probe_slip_scale if self._probe_left_s > 0.0 else 1.0, valid=valid,
            accepted=True, log_theta_std=log_theta_std,
            normalised_innovation=float(self._innovation), road_change=self._road_change)
        self._last_output = out
        return out


@compiled
def _period_map(speed, bias, log_theta, z, omega0, omega1, accel, dt, substeps, c):
    """The tyre over one period from (v, b_a, ln theta, z) at its start (compiled).

    omega goes linearly from omega0 to omega1 (rad/s), v from v to v + (a_x - b_a)*dt; in each
    of ``substeps`` sub-steps v_r and omega are frozen at their mid values and z is updated
    exactly.  Returns (z at the end m, mean of sigma0*z + sigma1*z_dot + sigma2*v_r over the
    period: the mean tyre force per unit load, dimensionless).
    """
    theta = math.exp(log_theta)
    h = dt / substeps
    speed_change = (accel - bias) * dt
    force_sum = 0.0
    for j in range(substeps):
        w = (j + 0.5) / substeps
        omega = omega0 + (omega1 - omega0) * w
        v = speed + speed_change * w
        if v < 0.0:
            v = 0.0
        v_r = c.radius * omega - v
        level = stribeck_level(v_r, c.mu_c, c.mu_s, c.v_s)
        rate = bristle_decay_rate(v_r, omega, theta, c.radius, c.sigma0, c.kappa, level)
        z_new, z_integral = bristle_step(z, v_r, rate, h)
        force_sum += c.sigma0 * z_integral + c.sigma1 * (z_new - z) + c.sigma2 * v_r * h
        z = z_new
    return z, force_sum / dt


@compiled
def _fuse_interval(x, p, omega0, omega1, accel, accel_variance, dt, substeps, learn,
                   freeze_speed_bias, inconsistent, gate_sigma, log_theta_prior_variance,
                   acquisition_variance, speed_bias_innovation_max, c):
    """One sample of SpeedFusion (compiled): x (4,) and p (4, 4) at the previous sample are
    corrected with this sample's a_x (if ``learn``) and propagated to this sample, in place.

    The gate: a normalised innovation above ``gate_sigma`` reopens ln(theta)'s variance to
    ``log_theta_prior_variance`` (its cross-covariances cleared) before the correction, and the
    v and b_a rows of the gain are zeroed then and while ``freeze_speed_bias``; the gate is off
    while ln(theta)'s variance is above ``acquisition_variance`` or the filter is
    ``inconsistent`` (ln(theta) then also gets the larger random walk).  v and b_a see the
    innovation clipped to ``speed_bias_innovation_max`` of its standard deviation.
    ln(theta)'s variance is capped at its prior.  Returns (gate fired, normalised innovation).
    """
    gravity = c.gravity
    r_meas = accel_variance + c.r_model
    # Forward-difference Jacobians of the period map in v, b_a, ln theta, z.
    steps = np.array([1e-4, 1e-4, 1e-5, 1e-8])
    z_end, force = _period_map(x[0], x[1], x[2], x[3], omega0, omega1, accel, dt, substeps, c)
    dz = np.zeros(4)
    dforce = np.zeros(4)
    for i in range(4):
        xs = x.copy()
        xs[i] += steps[i]
        z_i, force_i = _period_map(xs[0], xs[1], xs[2], xs[3], omega0, omega1, accel, dt,
                                   substeps, c)
        dz[i] = (z_i - z_end) / steps[i]
        dforce[i] = (force_i - force) / steps[i]
    tripped = False
    innovation_normalised = 0.0
    if learn:
        h_row = gravity * dforce
        h_row[1] += 1.0
        innovation = accel - (gravity * force + x[1])
        x_log_theta_prior = x[2]
        ph = p @ h_row
        s = h_row @ ph + r_meas
        innovation_normalised = innovation / math.sqrt(s)
        # While theta is being learnt (onset, road change: its variance is above
        # ``acquisition_variance``) the gate has nothing to reopen.
        acquiring = inconsistent or p[2, 2] > acquisition_variance
        if (not acquiring and x[0] > c.gate_speed_min
                and abs(innovation_normalised) > gate_sigma):
            # A road change: the old theta says nothing about the new road.
            tripped = True
            for i in range(4):
                p[2, i] = 0.0
                p[i, 2] = 0.0
            p[2, 2] = log_theta_prior_variance
            ph = p @ h_row
            s = h_row @ ph + r_meas
        gain = ph / s
        log_theta = x[2] + gain[2] * innovation
        on_bound = log_theta < c.log_theta_min or log_theta > c.log_theta_max
        if on_bound:
            # The update would leave theta's bounds: theta is put on the bound and the others
            # are corrected as if it were known there (else the clipped part of the innovation,
            # which theta would have explained, is lost, and nothing explains it).
            x[2] = c.log_theta_min if log_theta < c.log_theta_min else c.log_theta_max
            log_theta_variance = p[2, 2]
            for i in range(4):
                p[2, i] = 0.0
                p[i, 2] = 0.0
            innovation -= h_row[2] * (x[2] - x_log_theta_prior)
            ph = p @ h_row
            s = h_row @ ph + r_meas
            gain = ph / s
        if tripped or freeze_speed_bias:
            gain[0] = 0.0
            gain[1] = 0.0
        # v and b_a take at most a ``speed_bias_innovation_max`` sigma innovation: a single
        # sample that the model cannot explain (a road change inside the period) must not move
        # them far.
        limit = speed_bias_innovation_max * math.sqrt(s)
        bounded = min(max(innovation, -limit), limit)
        for i in range(4):
            x[i] += gain[i] * (bounded if i < 2 else innovation)
        # Joseph form: stays symmetric and positive with a gain that is not the optimal one.
        a = np.eye(4) - np.outer(gain, h_row)
        p[:, :] = a @ p @ a.T + r_meas * np.outer(gain, gain)
        if on_bound:
            p[2, 2] = log_theta_variance
        # The corrected state's own period (the Jacobians stay those of the prior).
        z_end, force = _period_map(x[0], x[1], x[2], x[3], omega0, omega1, accel, dt,
                                   substeps, c)
    # Propagation to this sample: v += (a_x - b_a)*dt, z by the tyre, b_a and ln theta held.
    f = np.eye(4)
    f[0, 1] = -dt
    f[3, :] = dz
    p[:, :] = f @ p @ f.T
    p[0, 0] += accel_variance * dt * dt
    p[1, 1] += c.q_bias * dt
    p[2, 2] += (c.q_log_theta_inconsistent if inconsistent else c.q_log_theta) * dt
    p[3, 3] += c.q_bristle * dt
    speed = x[0] + (accel - x[1]) * dt
    x[0] = speed if speed > 0.0 else 0.0
    x[3] = z_end
    # An uninformative prior is the most theta can be unknown: where it is not observable
    # (free rolling) its variance stops growing there.
    if p[2, 2] > log_theta_prior_variance:
        scale = math.sqrt(log_theta_prior_variance / p[2, 2])
        for i in range(4):
            p[2, i] *= scale
            p[i, 2] *= scale
    return tripped, innovation_normalised


#: (description, range) of every FusionSettings field, for the estimator node's parameter table.
_FIELD_TEXT = {
    "period_s": ("fusion: nominal sample period T_s, s", (1e-5, 1.0)),
    "substeps": ("fusion: tyre-model sub-steps per nominal period", (1, 100)),
    "theta_min": ("fusion: lower bound of theta_hat", (1e-3, 100.0)),
    "theta_max": ("fusion: upper bound of theta_hat", (1e-3, 100.0)),
    "theta_initial": ("fusion: theta_hat at brake onset (high = slippery: the conservative "
                      "side)", (1e-3, 100.0)),
    "log_theta_initial_std": ("fusion: prior std of ln(theta) at onset", (1e-3, 10.0)),
    "speed_initial_std_m_s": ("fusion: prior std of v = R*omega at onset, m/s", (1e-4, 10.0)),
    "bias_initial_std_m_s2": ("fusion: prior std of the accelerometer bias, m/s^2",
                              (1e-4, 10.0)),
    "bristle_initial_std_m": ("fusion: prior std of the bristle state z at onset, m",
                              (1e-9, 1.0)),
    "bias_random_walk_m_s2_sqrt_s": ("fusion: random-walk density of the accelerometer bias, "
                                     "m/s^2/sqrt(s)", (0.0, 10.0)),
    "log_theta_random_walk_sqrt_s": ("fusion: random-walk density of ln(theta), 1/sqrt(s)",
                                     (0.0, 100.0)),
    "bristle_random_walk_m_sqrt_s": ("fusion: random-walk density of z, m/sqrt(s)",
                                     (0.0, 1.0)),
    "model_error_std_m_s2": ("fusion: std of the tyre model's prediction of a_x (added to the "
                             "accelerometer's variance), m/s^2", (1e-4, 10.0)),
    "gate_sigma": ("fusion: normalised innovation above which the road changed", (0.1, 1e3)),
    "acquisition_log_theta_std": ("fusion: std(ln theta) above which theta is being learnt "
                                  "and the gate is off", (1e-4, 10.0)),
    "speed_bias_innovation_max": ("fusion: v and the bias see the innovation clipped to this "
                                  "many standard deviations", (0.1, 1e9)),
    "consistency_time_constant_s": ("fusion: time constant of the low-passed squared "
                                    "normalised innovation, s", (1e-4, 10.0)),
    "consistency_max": ("fusion: low-passed squared normalised innovation above which ln(theta) "
                        "gets the larger random walk", (1e-3, 1e9)),
    "inconsistent_log_theta_random_walk_sqrt_s": ("fusion: random-walk density of ln(theta) "
                                                  "while inconsistent, 1/sqrt(s)", (0.0, 1e3)),
    "gate_freeze_s": ("fusion: v and bias corrections frozen this long after a road change, s",
                      (0.0, 10.0)),
    "gate_speed_min_m_s": ("fusion: no road-change gate below this v_hat, m/s", (0.0, 100.0)),
    "probe_slip_scale": ("fusion: slip_scale during a speed probe", (1e-3, 1.0)),
    "probe_duration_s": ("fusion: length of a speed probe, s", (0.0, 10.0)),
    "probe_spacing_s": ("fusion: least time between the starts of two speed probes, s",
                        (0.0, 100.0)),
    "probe_speed_min_m_s": ("fusion: no speed probe below this v_hat, m/s", (0.0, 100.0)),
    "probe_relative_speed_std": ("fusion: a speed probe starts when std(v) > this * v_hat",
                                 (1e-6, 1.0)),
    "probe_remaining_stop_min_s": ("fusion: no speed probe when the stop, at the present "
                                   "deceleration, ends sooner than this, s", (0.0, 100.0)),
    "valid_log_theta_std": ("fusion: valid while std(ln theta) is below this", (1e-4, 10.0)),
    "valid_relative_speed_std": ("fusion: ... and std(v) below this * v_hat", (1e-6, 10.0)),
    "wheel_speed_min_rad_s": ("fusion: no correction below this omega (a locked wheel), "
                              "rad/s", (0.0, 1000.0)),
    "vehicle_speed_min_m_s": ("fusion: no correction below this v_hat (walking pace), m/s",
                              (0.0, 100.0)),
    "free_rolling_acceleration_m_s2": ("fusion: below vehicle_speed_min_m_s, |a_x - b_a| under "
                                       "this is a freely rolling wheel: v_hat = R*omega, m/s^2",
                                       (0.0, 100.0)),
    "max_bridge_s": ("fusion: longest gap bridged by the model (longer: restart), s",
                     (1e-5, 100.0)),
    "omega_limit_rad_s": ("fusion: |omega| above this is rejected, rad/s", (1.0, 1e5)),
    "acceleration_limit_m_s2": ("fusion: |a_x| above this is rejected, m/s^2", (1.0, 1e4)),
    "encoder_teeth": ("fusion: teeth of the wheel-speed sensor's toothed wheel, whose held "
                      "reading is brought to the sample time (0: omega is measured at the "
                      "sample)", (0, 10000)),
    "encoder_slope_window_s": ("fusion: least time between the two wheel-speed readings whose "
                               "slope brings a reading to the sample time, s", (1e-5, 1.0)),
    "encoder_extrapolation_max_s": ("fusion: longest extrapolation of a wheel-speed reading, s",
                                    (0.0, 1.0)),
}

#: The fusion's rows of the estimator node's parameter table, (name, default, description,
#: range): ``fusion.<FusionSettings field>``, so the observer's own names (theta_min, ...) do
#: not collide.
FUSION_PARAMETERS = tuple((f"fusion.{f.name}", getattr(FusionSettings(), f.name),
                           *_FIELD_TEXT[f.name]) for f in fields(FusionSettings))


def fusion_settings(values: dict) -> FusionSettings:
    """FusionSettings from the estimator node's parameter values (its field names, prefixed
    ``fusion.``; others ignored, missing ones default).

    Raises:
        ValueError: a parameter or a combination of them is invalid (named in the message).
    """
    names = [f.name for f in fields(FusionSettings)]
    try:
        return FusionSettings(**{name: values[f"fusion.{name}"] for name in names
                                 if f"fusion.{name}" in values})
    except ValueError as error:
        raise ValueError(f"estimator parameters: {error}") from error


def build_speed_fusion(values: dict) -> SpeedFusion:
    """The estimator's speed fusion from flat node-parameter values (``fusion.<field>`` of
    FusionSettings and VehicleParameters.as_dict() names; others ignored, missing ones
    default).

    Raises:
        ValueError: a parameter or a combination of them is invalid (named in the message).
    """
    return SpeedFusion(VehicleParameters().with_values_from(values), fusion_settings(values))
