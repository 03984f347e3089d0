"""Observer-based direct adaptive fuzzy-neural slip controller (DAFC), docs/design.md §5.

The slip obeys lambda_ddot = f + b(v)*u + d with b(v) = R*K_b/(I*v) > 0 and u = dP/dt.  With
the tracking error e = lambda_d - lambda and e = [e, e_dot], the ideal law (report eq. 19)

    u* = (1/b) * (-f + y_m_ddot + K_c^T e_hat)

would give e_ddot = -K_c^T e_hat.  f is unknown and only e is measured, so (eqs. 20-23):

* error observer  e_hat_dot = A e_hat - B K_c^T e_hat + K_o (e1 - e_hat1) + B w,
  A = [[0, 1], [0, 0]], B = [0, 1]^T, C = [1, 0]^T; K_c = [k2, k1] makes A - B K_c^T Hurwitz
  (s^2 + k1 s + k2), K_o = [ko1, ko2] makes A - K_o C^T Hurwitz (s^2 + ko1 s + ko2).
  w = b*(u_wanted - u_effective) is the known part of the closed-loop error the model would
  otherwise miss while the actuator saturates (an extension of the report: without it the
  observer's model "e_ddot = -K_c^T e_hat" is wrong exactly when the brake is at a limit);
* fuzzy part  u_f = (1/b) * theta_c^T phi(e_hat): Gaussian membership functions of e_hat1 and
  e_hat2, product inference, centre-average defuzzification (eq. 21).  theta_c is a slip
  acceleration (1/s^2) per rule, so the 1/b(v) = I*v/(R*K_b) scaling is the only vehicle
  dependence; theta_c starts at K_c^T e sampled at the rule centres;
* supervisory part  u_sv = (1/b) * rho * sat(e_tilde1/alpha), e_tilde = e - e_hat (eq. 22);
* adaptive law  theta_c_dot = kappa * e_tilde1 * phi(e_hat) (eq. 23), with e_tilde1 bounded to
  the boundary layer [-alpha, alpha] (identical to eq. 23 inside the layer, where the steady
  observer error lives; outside it -- the brake-onset transient, where e_tilde1 reaches a
  hundred times alpha and is not an approximation error of a function of e_hat -- the step is
  capped, which is what lets kappa be large enough to learn within one stop), projected onto
  the ball
  ||theta_c|| <= M: when ||theta_c|| >= M and e_tilde1 * theta_c^T phi > 0 (the plain law would
  grow the norm; the report prints both conditions with "<"), the radial component is removed;
  after each discrete step the estimate is put back on the ball if the step left it (the exact
  discrete projection), so ||theta_c|| <= M holds at every sample, not only in the limit;
* u = u_f + u_sv, clipped to the actuator limits; while saturated the adaptation is frozen
  (the error then says nothing about the approximation).

Discretisation uses the actual time step dt between samples: the observer is linear with
constant matrices, so it is propagated exactly over dt (zero-order hold on e1 and w, matrix
exponential cached per dt); the adaptation is a forward-Euler step.  The innovation
e_tilde1 = e1(t_k) - e_hat1(t_k) compares the new measurement with the observer's prediction.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.linalg import expm

from abs_controller.identification import (IdentificationSettings, SCHEDULE_SAFE,
                                           SCHEDULE_STARTING_POINT, Schedule, VehicleBounds,
                                           VehicleIdentifier)
from abs_controller.slip_control import ActuatorLimits, VehicleConstants, limit_pressure_rate


@dataclass(frozen=True)
class DafcGains:
    """Gains of the DAFC; the defaults are the package defaults (docs/design.md §5).

    Everything is in slip-acceleration units (1/s^2 for a wanted lambda_ddot), so the same gains
    serve any vehicle once its R, K_b and I set b(v).

    Attributes:
        slip_error_gain_per_s2: k2 of K_c = [k2, k1] (weight of e_hat1).
        slip_rate_error_gain_per_s: k1 (weight of e_hat2).
        observer_gain_1_per_s: ko1 of K_o = [ko1, ko2].
        observer_gain_2_per_s2: ko2.
        slip_error_centres: centres of the membership functions of e_hat1 (slip), sorted.
        slip_rate_error_centres: centres of the membership functions of e_hat2, 1/s, sorted.
        membership_width_ratio: the Gaussian of a centre has a standard deviation of this ratio
            times the mean distance to its neighbours.
        adaptation_rate_per_s3: kappa, 1/s^3 per unit e_tilde1 (the innovation is bounded to
            +-boundary_layer before it is used).
        adaptation_bound_ratio: M = this ratio times the initial ||theta_c||.
        supervisory_gain_per_s2: rho, 1/s^2.
        boundary_layer: alpha, slip.
    """

    slip_error_gain_per_s2: float = 3600.0
    slip_rate_error_gain_per_s: float = 120.0
    observer_gain_1_per_s: float = 360.0
    observer_gain_2_per_s2: float = 32400.0
    slip_error_centres: tuple[float, ...] = (-0.1, -0.075, -0.05, -0.025, 0.0, 0.025, 0.05,
                                             0.075, 0.1)
    slip_rate_error_centres: tuple[float, ...] = (-2.0, -1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5,
                                                  2.0)
    membership_width_ratio: float = 0.7
    adaptation_rate_per_s3: float = 1.0e7
    adaptation_bound_ratio: float = 1.5
    supervisory_gain_per_s2: float = 5.0
    boundary_layer: float = 1.0e-4

    def __post_init__(self):
        positive = ("slip_error_gain_per_s2", "slip_rate_error_gain_per_s", "observer_gain_1_per_s",
                    "observer_gain_2_per_s2", "membership_width_ratio", "boundary_layer")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        for name in ("adaptation_rate_per_s3", "supervisory_gain_per_s2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if not self.adaptation_bound_ratio >= 1.0:
            raise ValueError("adaptation_bound_ratio must be >= 1 (the bound must contain the "
                             f"initial consequents), got {self.adaptation_bound_ratio}")
        for name in ("slip_error_centres", "slip_rate_error_centres"):
            centres = np.asarray(getattr(self, name), float)
            if centres.size < 2 or not np.all(np.isfinite(centres)) \
                    or not np.all(np.diff(centres) > 0.0):
                raise ValueError(f"{name} needs >= 2 finite, strictly increasing centres")


#: The per-sample kernels of the law (memberships, basis, adaptation step) are compiled: numba,
#: on first call, cached on disk (NUMBA_CACHE_DIR, set by scripts/env.sh).  On arrays of 9 and
#: 81 elements numpy's per-call overhead, not the arithmetic, was what the law cost.
compiled = njit(cache=True)


@compiled
def gaussian_memberships(value: float, centres: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """Membership grades exp(-((value - c)/w)^2 / 2) of one input, shape (len(centres),).

    Outside the outermost centres the grades are evaluated at that centre, so the fuzzy output
    stays at its edge value however large the error (and never underflows to 0/0).
    """
    clipped = min(max(value, centres[0]), centres[-1])
    grades = np.empty(centres.size)
    for i in range(centres.size):
        z = (clipped - centres[i]) / widths[i]
        grades[i] = math.exp(-0.5 * (z * z))
    return grades


@compiled
def normalised_basis(slip_error: float, slip_rate_error: float, slip_error_centres,
                     slip_error_widths, slip_rate_error_centres, slip_rate_error_widths):
    """phi = mu(e_hat1) nu(e_hat2)^T / (sum mu * sum nu), flattened row-major (see FuzzyBasis)."""
    mu = gaussian_memberships(slip_error, slip_error_centres, slip_error_widths)
    nu = gaussian_memberships(slip_rate_error, slip_rate_error_centres, slip_rate_error_widths)
    mu /= mu.sum()
    nu /= nu.sum()
    phi = np.empty(mu.size * nu.size)
    for i in range(mu.size):
        for j in range(nu.size):
            phi[i * nu.size + j] = mu[i] * nu[j]
    return phi


def membership_widths(centres: np.ndarray, width_ratio: float) -> np.ndarray:
    """Standard deviation of each centre's Gaussian: width_ratio * mean neighbour distance."""
    gaps = np.diff(centres)
    left = np.concatenate(([gaps[0]], gaps))
    right = np.concatenate((gaps, [gaps[-1]]))
    return width_ratio * 0.5 * (left + right)


class FuzzyBasis:
    """Normalised fuzzy basis phi(e_hat) over a grid of rules (eq. 21).

    Rule (i, j) has the premise "e_hat1 is A_i and e_hat2 is B_j"; product inference and
    centre-average defuzzification give phi_ij = mu_i(e_hat1)*nu_j(e_hat2) / sum of all products,
    which factorises into the two normalised memberships.  Rules are flattened row-major
    (index i*len(B) + j).
    """

    def __init__(self, slip_error_centres, slip_rate_error_centres, width_ratio: float):
        self.slip_error_centres = np.asarray(slip_error_centres, float)
        self.slip_rate_error_centres = np.asarray(slip_rate_error_centres, float)
        self._slip_error_widths = membership_widths(self.slip_error_centres, width_ratio)
        self._slip_rate_error_widths = membership_widths(self.slip_rate_error_centres, width_ratio)

    @property
    def rule_count(self) -> int:
        return self.slip_error_centres.size * self.slip_rate_error_centres.size

    def rule_centres(self) -> np.ndarray:
        """Centres of every rule, shape (rule_count, 2): columns e1 (slip), e2 (1/s)."""
        e1, e2 = np.meshgrid(self.slip_error_centres, self.slip_rate_error_centres, indexing="ij")
        return np.column_stack((e1.ravel(), e2.ravel()))

    def __call__(self, error_estimate: np.ndarray) -> np.ndarray:
        """phi(e_hat), shape (rule_count,), non-negative and summing to 1."""
        return normalised_basis(float(error_estimate[0]), float(error_estimate[1]),
                                self.slip_error_centres, self._slip_error_widths,
                                self.slip_rate_error_centres, self._slip_rate_error_widths)


def _norm(vector: np.ndarray) -> float:
    """Euclidean norm, as np.linalg.norm computes it (sqrt of x.dot(x)), without its checks."""
    return math.sqrt(vector.dot(vector))


@compiled
def project_onto_ball(theta: np.ndarray, theta_rate: np.ndarray, bound: float) -> np.ndarray:
    """Projection of eq. (23) with the corrected condition (docs/design.md §5).

    Returns theta_rate unchanged inside the ball ||theta|| < bound, and on its boundary whenever
    theta . theta_rate <= 0 (the rate does not grow the norm); otherwise the radial component,
    (theta . theta_rate)/||theta||^2 * theta, is removed.
    """
    norm_sq = 0.0
    for value in theta:
        norm_sq += value * value
    if norm_sq < bound * bound:
        return theta_rate
    radial = 0.0
    for i in range(theta.size):
        radial += theta[i] * theta_rate[i]
    if radial <= 0.0:
        return theta_rate
    return theta_rate - radial / norm_sq * theta


@compiled
def adaptation_step(consequents: np.ndarray, phi: np.ndarray, rate_per_phi: float,
                    dt_s: float, bound: float) -> None:
    """theta_c += dt * Proj(rate_per_phi * phi), then back on the ball ||theta_c|| <= bound
    (the exact discrete projection), in place.  rate_per_phi = kappa * bounded innovation, 1/s^3.
    """
    rate = project_onto_ball(consequents, rate_per_phi * phi, bound)
    norm_sq = 0.0
    for i in range(consequents.size):
        consequents[i] += dt_s * rate[i]
        norm_sq += consequents[i] * consequents[i]
    norm = math.sqrt(norm_sq)
    if norm > bound:
        consequents *= bound / norm


#: Onset: full pressure rate until the slip reaches this fraction of lambda_d (DESIGN §9: a
#: law that starts tracking earlier stops 1-2 % longer).
ONSET_SLIP_FRACTION = 0.6
#: The lag is inverted towards a first-order response of T_des = this * (delay + T_s) (DESIGN
#: §9's prototype used 1.5; on its grid's light wheels with 20 ms + 5 ms, 0.8 keeps the slip
#: within 0.004 RMS where 1.5 left 0.03).
LAG_TARGET_PER_DELAY = 0.8
#: The inversion never multiplies the difference wanted - applied by more than this.
MAX_LAG_INVERSION_GAIN = 10.0
#: Bandwidth rule: omega_n = min(nominal, this / (tau_eff + delay + 1.5*T_s)), rad (DESIGN §9's
#: prototype: 0.5; with the tighter lag inversion 0.4 keeps the light wheel on ice at low speed
#: out of a limit cycle).
BANDWIDTH_PER_DEAD_TIME = 0.4
#: Release: full pressure decrease while the slip is above lambda_d and the slip predicted one
#: dead time ahead is more than this above it (a mu drop: the brake's lag and delay leave no
#: time for the linear law).
RELEASE_SLIP_MARGIN = 0.2
#: After a release the wheel spins up with the caliper at or below this measured pressure, bar
#: (a 0.5 bar noise of the pressure sensor reads an empty caliper above 0 half the time).
EMPTY_CALIPER_BAR = 1.0


class DafcSlipLaw:
    """The self-tuning DAFC as a :class:`~abs_controller.slip_control.SlipLaw`.

    Below the report's structure (error observer, fuzzy consequents, supervisory term,
    projection) sits an identified inversion of the plant (abs_controller.identification): the
    slip acceleration a the DAFC asks for becomes the command

        u_w = (v/g_hat) * (a + p_hat * integral(a dt))      (1/b_hat and the pole compensator
                                                              (s + p_hat)/s)
        u   = u_a_hat + (tau_hat/T_des) * (u_w - u_a_hat)   (the lag inverted, trusted model)

    so that the DAFC sees the double integrator its observer assumes, with the bandwidth
    omega_n = min(omega_n0, BANDWIDTH_PER_DEAD_TIME/(tau_eff + delay + 1.5*T_s)) scheduling K_c,
    K_o and the linear part of the consequents (theta_c = K_c(omega_n)^T c_i + learned offsets).
    From brake onset the pressure rises at the full rate until the slip predicted one transport
    delay and one sample ahead reaches 0.6*lambda_d.  That override, and the full release at a
    mu drop, act on the law as a saturation does: the observer runs from the first sample (as
    the report's DAFC) and is told the difference, the adaptation and the compensator are
    frozen.  When either override ends the observer restarts from the measured error and its
    rate (lambda_d's rise less the slip's).

    Args:
        vehicle: R (used exactly) and the starting point K_b, I.
        limits: actuator limits.
        gains: DAFC gains (at the nominal bandwidth omega_n0 = sqrt(k2)).
        bounds: bounds on I, K_b and the brake (identification.VehicleBounds).
        identification: identification constants.
    """

    def __init__(self, vehicle: VehicleConstants | None = None,
                 limits: ActuatorLimits | None = None, gains: DafcGains | None = None,
                 bounds: VehicleBounds | None = None,
                 identification: IdentificationSettings | None = None):
        self.vehicle = v = vehicle or VehicleConstants()
        self.limits = limits or ActuatorLimits()
        self.bounds = bounds or VehicleBounds()
        self.identifier = VehicleIdentifier(v.wheel_radius_m, v.wheel_inertia_kg_m2,
                                            v.brake_gain_nm_per_bar, self.bounds,
                                            self.limits.pressure_max_bar, identification)
        self._scale = 1.0
        self._configure(gains or DafcGains())
        self.reset()

    def _configure(self, gains: DafcGains) -> None:
        """Everything derived from the gains and the bandwidth scale: the rule base, the
        observer, the bound M.
        """
        self.gains = g = gains
        self.basis = FuzzyBasis(g.slip_error_centres, g.slip_rate_error_centres,
                                g.membership_width_ratio)
        r = self._scale
        self.feedback_gain = np.array([g.slip_error_gain_per_s2 * r * r,
                                       g.slip_rate_error_gain_per_s * r])
        self.observer_gain = np.array([g.observer_gain_1_per_s * r,
                                       g.observer_gain_2_per_s2 * r * r])
        #: Consequents at the start: the linear law K_c^T e at each rule centre, 1/s^2.
        self.initial_consequents = self.basis.rule_centres() @ self.feedback_gain
        #: M, the bound of ||theta_c||, 1/s^2: the ratio times the linear law's norm at the
        #: nominal bandwidth (the schedule only lowers the bandwidth, so the bound always holds
        #: the linear law of the moment).
        nominal = np.array([g.slip_error_gain_per_s2, g.slip_rate_error_gain_per_s])
        self.adaptation_bound = g.adaptation_bound_ratio * float(
            np.linalg.norm(self.basis.rule_centres() @ nominal))
        a_matrix = np.array([[0.0, 1.0], [0.0, 0.0]])
        b_vector = np.array([0.0, 1.0])
        c_vector = np.array([1.0, 0.0])
        # Observer: e_hat_dot = F e_hat + K_o e1 + B w with F = A - B K_c^T - K_o C^T.
        self._observer_matrix = (a_matrix - np.outer(b_vector, self.feedback_gain)
                                 - np.outer(self.observer_gain, c_vector))
        self._observer_inputs = np.column_stack((self.observer_gain, b_vector))
        self._discretised: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def _rescale(self, scale: float) -> None:
        """A new bandwidth: the linear part of the consequents moves with K_c, the learned
        offsets stay (scaled into the new bound if they leave it).
        """
        offsets = self.consequents - self.initial_consequents
        self._scale = scale
        self._configure(self.gains)
        consequents = self.initial_consequents + offsets
        norm = _norm(consequents)
        if norm > self.adaptation_bound:
            consequents *= self.adaptation_bound / norm
        self.consequents = consequents

    def retune(self, gains: DafcGains) -> None:
        """New gains while braking (``ros2 param set``).  The error estimate carries over.  The
        learned consequents carry over when the rule base (centres, width ratio) is the same,
        scaled into the new bound M if they lie outside it; with another rule base they start
        again from the new gains' linear law (there is no map between two rule bases).
        """
        old = self.gains
        same_rules = ((gains.slip_error_centres, gains.slip_rate_error_centres,
                       gains.membership_width_ratio)
                      == (old.slip_error_centres, old.slip_rate_error_centres,
                          old.membership_width_ratio))
        consequents = self.consequents
        self._configure(gains)
        if same_rules:
            norm = _norm(consequents)
            if norm > self.adaptation_bound:
                consequents = consequents * (self.adaptation_bound / norm)
            self.consequents = consequents
        else:
            self.consequents = self.initial_consequents.copy()
            # The held basis vector belongs to the old rules: no adaptation step over the
            # interval under way; the next update computes the new one.
            self._last_phi = None
            self._adapt = False

    # --- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        self.identifier.reset()
        #: samples commanded on the safe fallback schedule since the reset.
        self.fallback_samples = 0
        #: the sample period T_s of the bandwidth rule, s (inf before the first step).
        self.period_s = math.inf
        if self._scale != 1.0:
            self._scale = 1.0
            self._configure(self.gains)
        self.consequents = self.initial_consequents.copy()
        self.restart()

    def restart(self) -> None:
        #: e_hat = [e_hat1, e_hat2] (slip, 1/s); None until the first sample initialises it.
        self.error_estimate: np.ndarray | None = None
        #: e_tilde1 = e1 - e_hat1 of the last update (slip).
        self.observer_error = 0.0
        self._last_error = 0.0
        self._last_correction = 0.0
        self._last_phi: np.ndarray | None = None
        self._adapt = False
        self._saturated = False
        #: integral of p_hat*a of the pole compensator, 1/s^2.
        self.pole_integral_per_s2 = 0.0
        self._pole_rate = 0.0
        self._last_command = 0.0
        #: the onset phase (full rate until the predicted lambda >= 0.6*lambda_d) is still on.
        self.onset = True
        #: the full release of a mu drop was on at the last sample.
        self._releasing = False
        #: (s since the restart, lambda_d) of the last samples: lambda_d's own rise.
        self._references: deque = deque()
        self._reference_clock_s = 0.0
        self.identifier.restart()

    @property
    def saturated(self) -> bool:
        return self._saturated

    @property
    def adaptation_norm(self) -> float:
        return _norm(self.consequents)

    def brake_deceleration_rad_s2(self, brake_pressure_bar: float) -> float:
        """K_b*P/I, rad/s^2: the wheel deceleration the brake torque at ``brake_pressure_bar``
        (bar) gives alone, from the identified gain constant R*K_b/I (within its bounds).
        """
        return self.identifier.gain_constant / self.identifier.radius_m * brake_pressure_bar

    def identification_values(self) -> dict[str, float | bool | str]:
        """What was identified, for /diagnostics (units in the names)."""
        ident = self.identifier
        schedule = ident.last_schedule
        lag, delay = ident.brake.lag_and_delay() if ident.brake.best is not None else (0.0, 0.0)
        return {
            "identified_gain_constant_m_per_bar_s2": ident.gain_constant,
            "schedule_gain_constant_m_per_bar_s2": (schedule.gain_constant if schedule
                                                    else ident.gain_constant),
            "identified_pole_per_s": schedule.pole_per_s if schedule else 0.0,
            "identified_brake_lag_s": lag,
            "identified_brake_delay_s": delay,
            "identification_trusted": bool(ident.gain_trusted and not ident.failed),
            "brake_model_trusted": bool(ident.brake_trusted),
            "identification_failed": bool(ident.failed),
            "control_schedule": schedule.source if schedule else SCHEDULE_STARTING_POINT,
            "bandwidth_rad_s": self._scale * math.sqrt(self.gains.slip_error_gain_per_s2),
            "identification_fallbacks": self.fallback_samples,
        }

    # --- one sample ----------------------------------------------------------------------------
    def _bandwidth_scale(self, schedule: Schedule, dt_s: float) -> float:
        """omega_n/omega_n0 of the schedule (DESIGN §9's rule).  The sample period T_s is the
        shortest step seen since the reset (a gap or one long step is not a slower loop).
        """
        if dt_s <= 0.0:
            return self._scale
        self.period_s = min(self.period_s, dt_s)
        period = self.period_s
        lag = (LAG_TARGET_PER_DELAY * (schedule.delay_s + period)) if schedule.invert_lag \
            else schedule.lag_s
        nominal = math.sqrt(self.gains.slip_error_gain_per_s2)
        omega_n = min(nominal, BANDWIDTH_PER_DEAD_TIME / (lag + schedule.delay_s + 1.5 * period))
        # In steps of 1 %: each new scale costs a matrix exponential (the observer's).
        return round(100.0 * omega_n / nominal) / 100.0

    def update(self, slip_error: float, vehicle_speed_m_s: float, dt_s: float,
               brake_pressure_bar: float, slip_ratio: float = math.nan,
               measured_slip_ratio: float = math.nan) -> float:
        """Pressure-rate command (bar/s) for e1 = slip_error at speed v after dt_s (s); the
        measured slip ratio (``measured_slip_ratio`` where ``slip_ratio`` is of an extrapolated
        wheel speed) and pressure feed the identification (NaN: not measured).
        """
        ident = self.identifier
        # What was measured: the identification and the mu-drop release go by it, not by the
        # command stage's extrapolation of a held wheel speed (a guess, which the linear law
        # may act on but which must not empty the caliper or teach the fit).
        measured = measured_slip_ratio if math.isfinite(measured_slip_ratio) else slip_ratio
        ident.observe(measured, vehicle_speed_m_s, brake_pressure_bar, self._last_command, dt_s)
        schedule = ident.schedule(slip_ratio, vehicle_speed_m_s)
        self.fallback_samples += int(schedule.source == SCHEDULE_SAFE)
        scale = self._bandwidth_scale(schedule, dt_s)
        if scale != self._scale:
            self._rescale(scale)
        slip_rate = ident.slip_rate_per_s()
        reference = slip_error + slip_ratio
        # The slip one dead time ahead (what the brake still has in its lag and delay keeps
        # moving it): judged for the release.
        predicted_slip = measured + slip_rate * (schedule.lag_s + schedule.delay_s)
        self._remember_reference(reference, dt_s)
        handover = False
        if self.onset:
            # The slip predicted over what the law cannot undo: the transport delay and one
            # sample.  Not over the lag as well (the law inverts it): with a slow brake that
            # hands over at a few per cent of slip, and the law, whose bandwidth that brake
            # sets, then takes long to reach lambda_d.
            predicted = slip_ratio + max(slip_rate, 0.0) * (schedule.delay_s + dt_s)
            if not (math.isfinite(slip_ratio) and predicted < ONSET_SLIP_FRACTION * reference):
                self.onset = False
                handover = math.isfinite(slip_ratio)
                # The onset's slope is a chord from zero slip, far steeper than the tyre's
                # slope at lambda_d: the pole is learned from the tracking data only.
                ident.slope.reset()
        # The release of a mu drop (DESIGN §9's guard) lasts while the slip predicted one dead
        # time ahead is far above lambda_d, and after it while the wheel spins up with the
        # caliper empty: the brake cannot act on the error then, so the observer follows the
        # measured error and its rate until the law asks for pressure again.  (The slip must
        # be above lambda_d itself: from below, a predicted excursion is a jump of the measured
        # omega -- a toothed wheel's edge, noise -- not a mu drop.)
        above = math.isfinite(slip_ratio) and slip_error < 0.0
        excursion = above and predicted_slip - reference > RELEASE_SLIP_MARGIN
        caliper_empty = (math.isfinite(brake_pressure_bar)
                         and brake_pressure_bar <= EMPTY_CALIPER_BAR)
        spin_up = self._releasing and above and caliper_empty and not excursion
        releasing = not self.onset and (excursion or spin_up)
        handover = handover or (self._releasing and not releasing) or (releasing and caliper_empty)
        self._releasing = releasing
        if handover:
            # Tracking restarts here (as after a gap: no interval to propagate over) from the
            # measured error and its rate, at the end of the onset and of a release: while the
            # override's error lay outside the rule grid the fuzzy output was saturated, not
            # the linear law K_c^T e_hat the observer's model assumes, and the brake's lag
            # kept the pressure from following the command, so the error-rate estimate has
            # drifted (after a mu drop it overstated the spin-up several times over, and the
            # law applied pressure at a slip far above lambda_d).  The rate is lambda_d's own
            # rise less the slip's (theta_hat is still converging at the onset, and
            # e_dot = -lambda_dot alone made the law ease off while lambda_d ran ahead);
            # the rise counts at most at the slip's rate: a step of lambda_d is no rate.
            reference_rate = min(max(self._reference_rate(), 0.0), max(slip_rate, 0.0))
            self.error_estimate = np.array([slip_error, reference_rate - slip_rate])
            dt_s = 0.0
        if self.error_estimate is None or dt_s <= 0.0:
            if self.error_estimate is None:
                # First sample: the observer starts at the measured error with no rate.
                self.error_estimate = np.array([slip_error, 0.0])
        else:
            self._advance(dt_s)
        e_hat = self.error_estimate
        self.observer_error = slip_error - float(e_hat[0])
        phi = self.basis(e_hat)
        g = self.gains
        fuzzy = float(self.consequents.dot(phi))
        supervisory = g.supervisory_gain_per_s2 * min(max(self.observer_error / g.boundary_layer,
                                                          -1.0), 1.0)
        slip_acceleration = fuzzy + supervisory
        per_slip_acceleration = vehicle_speed_m_s / schedule.gain_constant
        wanted = (slip_acceleration + self.pole_integral_per_s2) * per_slip_acceleration
        applied = ident.applied_rate() if schedule.invert_lag else None
        if applied is not None and dt_s > 0.0:
            lag_gain = min(schedule.lag_s / (LAG_TARGET_PER_DELAY * (schedule.delay_s + dt_s)),
                           MAX_LAG_INVERSION_GAIN)
            wanted = applied + lag_gain * (wanted - applied)
        else:
            lag_gain = 1.0
        # The onset's full rate and the release override the law's command; the law's own
        # command is kept for its observer (as under saturation: w feeds the difference, the
        # adaptation and the compensator are frozen).
        if spin_up and wanted > 0.0 and slip_error >= self.basis.slip_error_centres[0]:
            # The law asks for pressure from inside its rule grid: the release ends.  (Beyond
            # the grid's edge the fuzzy output holds its edge value whatever the error, and a
            # spin-up's rate alone would make it ask at a slip far above lambda_d.)
            self._releasing = releasing = False
        if self.onset:
            wanted_law, wanted = wanted, self.limits.pressure_rate_max_bar_s
        elif releasing:
            # Nothing left to release once the caliper reads empty: 0 then, not -U_max, which
            # would only wind the hydraulics' lag down and delay the next rise of pressure.
            nothing_left = math.isfinite(brake_pressure_bar) and brake_pressure_bar <= 0.0
            wanted_law, wanted = wanted, \
                0.0 if nothing_left else -self.limits.pressure_rate_max_bar_s
        else:
            wanted_law = wanted
        command, effective = limit_pressure_rate(wanted, self.limits, brake_pressure_bar)
        self._saturated = effective != wanted_law
        # Held over the next interval: the observer input, the compensator and the adaptation.
        self._last_error = slip_error
        self._last_correction = (wanted_law - effective) / (per_slip_acceleration * lag_gain)
        self._last_phi = phi
        self._adapt = not self._saturated
        # The compensator's zero is kept at or below the loop's bandwidth: above it, an
        # overestimated pole (the tyre's slope seen through its transient) only adds gain.
        pole = min(schedule.pole_per_s, self._scale * math.sqrt(g.slip_error_gain_per_s2))
        self._pole_rate = 0.0 if self._saturated else pole * slip_acceleration
        self._last_command = command
        return command

    def _remember_reference(self, reference: float, dt_s: float) -> None:
        """Keep lambda_d over the identifier's window (both rates span the same time)."""
        self._reference_clock_s += max(dt_s, 0.0)
        window = self._references
        window.append((self._reference_clock_s, reference))
        span_s = self.identifier.settings.balance_window_s
        while len(window) > 2 and self._reference_clock_s - window[1][0] >= span_s - 1e-12:
            window.popleft()

    def _reference_rate(self) -> float:
        """d(lambda_d)/dt over the window, 1/s (0 without two finite samples)."""
        window = self._references
        if len(window) < 2 or window[-1][0] <= window[0][0] \
                or not (math.isfinite(window[0][1]) and math.isfinite(window[-1][1])):
            return 0.0
        return (window[-1][1] - window[0][1]) / (window[-1][0] - window[0][0])

    def _advance(self, dt_s: float) -> None:
        """Propagate the observer, the compensator and the adaptation over dt_s."""
        transition, input_matrix = self._discretisation(dt_s)
        inputs = np.array([self._last_error, self._last_correction])
        g = self.gains
        self.pole_integral_per_s2 += dt_s * self._pole_rate
        if self._adapt and g.adaptation_rate_per_s3 > 0.0:
            innovation = min(max(self.observer_error, -g.boundary_layer), g.boundary_layer)
            adaptation_step(self.consequents, self._last_phi,
                            g.adaptation_rate_per_s3 * innovation, dt_s, self.adaptation_bound)
        # ndarray.dot: the same BLAS product as @ on these small arrays, at half the call cost.
        self.error_estimate = transition.dot(self.error_estimate) + input_matrix.dot(inputs)

    def _discretisation(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold discretisation of the observer over dt_s (cached per dt)."""
        cached = self._discretised.get(dt_s)
        if cached is None:
            n = self._observer_matrix.shape[0]
            block = np.zeros((n + 2, n + 2))
            block[:n, :n] = self._observer_matrix
            block[:n, n:] = self._observer_inputs
            exponential = expm(block * dt_s)
            # Contiguous copies: the per-sample products on strided views cost twice as much.
            cached = (np.ascontiguousarray(exponential[:n, :n]),
                      np.ascontiguousarray(exponential[:n, n:]))
            if len(self._discretised) > 64:
                self._discretised.clear()  # jittery clocks: keep the cache bounded
            self._discretised[dt_s] = cached
        return cached
