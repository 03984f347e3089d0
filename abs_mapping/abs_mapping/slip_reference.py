"""What the mapping node decides, without ROS: pairing by stamp, fallback, clamping and clipping.

The mapping node answers every ``road_estimate`` (theta_hat, valid) stamped t_k with exactly one
``slip_reference`` stamped t_k, computed from the wheel speed omega of the ``wheel_state`` with the
same stamp (docs/design.md §6).  In the lockstep the wheel_state of a stamp arrives before its
road_estimate (the estimator answers it), but either order is handled by two small bounded
buffers keyed by the integer-nanosecond stamp:

- a road_estimate whose wheel_state has arrived is answered at once;
- one whose wheel_state has not arrived yet waits; it is answered when that wheel_state comes,
  or with the fallback slip as soon as a later wheel_state shows that its own is missing (each
  topic arrives in order), or when it is pushed out of the full buffer;
- a stamp equal to the previous one on the same topic is a duplicate and is dropped; a stamp
  going backwards (a looped replay) resets the state -- the estimates still waiting are answered
  with the fallback first, so no input goes unanswered.

What is published for a paired estimate:

- theta_hat or omega NaN/inf -> the fallback slip (counted);
- ``valid`` false -> the estimate is not trusted yet.  While theta_hat has only been falling
  since the estimate last stopped being valid (within ``RISE_TOLERANCE``), the larger of the
  fallback and M(theta_hat, omega) (counted as ``estimate_descending``); once it has risen, the
  fallback slip until the estimate is valid (counted as ``estimate_not_valid``).  Why this is
  safe: lambda*(theta, v) falls strictly with theta at every speed (checked on the pinned tyre
  for theta in [0.3, 12], v in [3.5, 45] m/s), and the estimator starts at theta_max, so an
  estimate still converging from above gives a reference at or below the road's own lambda*:
  the wheel stays on the stable side of the peak while the estimate is not trusted.  A rising
  estimate is the one case where it could be below the true theta (an estimator that started
  low, or a road that turned more slippery while the estimate was frozen), so that one gets the
  fallback.  ``conservative_reference`` false publishes the fallback whenever not valid;
- otherwise the net's lambda_d = M(theta_hat, omega) with both inputs clamped into the training
  domain (counted), then clipped to [slip_ratio_min, slip_ratio_max] (counted).

Every kind of event is reported once as a notice (for the node's log) and counted always.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

from abs_graph.notices import NoticeCounter
from abs_mapping.mapping_net import SlipMap, shipped_weights_path
from abs_plant.quarter_car import VehicleParameters

# Why a reference took its value (also the keys of SlipReferenceStage.counts).
MAPPED = "mapped"
ESTIMATE_DESCENDING = "estimate_descending"
ESTIMATE_NOT_VALID = "estimate_not_valid"
NON_FINITE_INPUT = "non_finite_input"
WHEEL_STATE_MISSING = "wheel_state_missing"
#: Every kind SlipReferenceStage.counts holds: the reasons above and the events it notices.
COUNTED_KINDS = (MAPPED, ESTIMATE_DESCENDING, ESTIMATE_NOT_VALID, NON_FINITE_INPUT,
                 WHEEL_STATE_MISSING, "duplicate_wheel_state", "duplicate_road_estimate",
                 "stamp_reset", "theta_clamped", "omega_clamped", "output_clipped")

#: Relative rise of a not-yet-valid theta_hat above its lowest value of the phase that still
#: counts as falling: the adaptation's sample-to-sample wobble while it converges (0.05 rad/s of
#: omega noise moves theta_hat by well under 1 % per sample), not a trend.
RISE_TOLERANCE = 0.02


@dataclass(frozen=True)
class ReferenceSettings:
    """Fallback and output range of the slip reference.

    Attributes:
        fallback_slip_ratio: published while the estimate is not valid or an input is bad.
            0.06 lies below lambda* of every road theta in [0.3, 12] at every speed up to the
            33.33 m/s start of a stop (the lowest, theta = 12 at 33.33 m/s, is 0.062; ice 0.070),
            so the wheel stays on the stable side of the mu-lambda curve whatever the road: on
            ice, where a locked wheel needs ~10 s to spin up again, that matters most, and it
            keeps >= 99.8 % of the peak friction there (98 % on snow, 90 % wet, 60 % dry).
        slip_ratio_min, slip_ratio_max: clip range of the published reference.  The lowest
            lambda* of the domain is 0.054 (theta = 12 at 45 m/s); 0.9 keeps the reference off
            the locked edge where the dry road's peak moves below ~3.3 m/s (an ABS never aims
            for a locked wheel, docs/design.md §3), and it bounds the static gain of the loop
            lambda -> omega -> lambda_d at fixed v by 0.83 (it tends to 1 where lambda* -> 1).
        buffer_size: stamps each pairing buffer holds (the lockstep needs 1).
        conservative_reference: while the estimate is not valid, publish the larger of the
            fallback and M(theta_hat, omega) as long as theta_hat is falling (see the module
            docstring); False: the fallback whenever the estimate is not valid.
    """

    fallback_slip_ratio: float = 0.06
    slip_ratio_min: float = 0.03
    slip_ratio_max: float = 0.9
    buffer_size: int = 32
    conservative_reference: bool = True

    def __post_init__(self):
        if not 0.0 <= self.slip_ratio_min < self.slip_ratio_max <= 1.0:
            raise ValueError("need 0 <= slip_ratio_min < slip_ratio_max <= 1, got "
                             f"{self.slip_ratio_min}, {self.slip_ratio_max}")
        if not self.slip_ratio_min <= self.fallback_slip_ratio <= self.slip_ratio_max:
            raise ValueError(f"fallback_slip_ratio {self.fallback_slip_ratio} is outside the clip "
                             f"range [{self.slip_ratio_min}, {self.slip_ratio_max}]")
        if self.buffer_size < 1:
            raise ValueError(f"buffer_size must be >= 1, got {self.buffer_size}")


@dataclass(frozen=True)
class SlipReferenceOutput:
    """One reference to publish: its stamp (int ns), slip ratio and why it has that value."""

    stamp_ns: int
    slip_ratio: float
    reason: str


class SlipReferenceStage:
    """Pairs road estimates with wheel states by stamp and turns each pair into a reference.

    Args:
        slip_map: the loaded mapping net.
        settings: fallback and clip range.

    ``on_wheel_state`` and ``on_road_estimate`` return the references now due, oldest first.
    ``counts`` counts every event; ``take_notices()`` returns each kind's first occurrence once.
    """

    def __init__(self, slip_map: SlipMap, settings: ReferenceSettings):
        self.slip_map = slip_map
        self.settings = settings
        #: Every event counted by kind (also the reasons of the references), each kind noticed once.
        self.notices = NoticeCounter()
        self._reset_state()

    def _reset_state(self):
        self._wheel_omegas = OrderedDict()      # stamp_ns -> omega_rad_s, oldest first
        self._waiting_estimates = OrderedDict()  # stamp_ns -> (theta_hat, valid)
        self._last_wheel_stamp = None
        self._last_estimate_stamp = None
        # Lowest theta_hat of the current not-valid phase (None while valid), and whether
        # theta_hat has risen above it in this phase.
        self._phase_lowest_theta = None
        self._phase_rose = False

    # --- notices -------------------------------------------------------------------------------
    @property
    def counts(self):
        """Occurrences by kind (a ``collections.Counter``): notices and reference reasons."""
        return self.notices.counts

    def _notice(self, kind: str, text: str):
        self.notices.notice(kind, text)

    def take_notices(self) -> list[str]:
        """Notices of kinds seen for the first time since the last call."""
        return self.notices.take()

    # --- inputs --------------------------------------------------------------------------------
    def on_wheel_state(self, stamp_ns: int, omega_rad_s: float) -> list[SlipReferenceOutput]:
        outputs = []
        if self._last_wheel_stamp is not None and stamp_ns <= self._last_wheel_stamp:
            if stamp_ns == self._last_wheel_stamp:
                self._notice("duplicate_wheel_state",
                             f"duplicate wheel_state stamp {stamp_ns} ns dropped")
                return outputs
            outputs += self._reset("wheel_state", stamp_ns)
        self._last_wheel_stamp = stamp_ns
        self._wheel_omegas[stamp_ns] = omega_rad_s
        while len(self._wheel_omegas) > self.settings.buffer_size:
            self._wheel_omegas.popitem(last=False)
        # Waiting estimates up to this stamp are due now: their wheel_state is this one, or it
        # is missing (wheel states arrive in stamp order).
        while self._waiting_estimates and next(iter(self._waiting_estimates)) <= stamp_ns:
            estimate_stamp, (theta, valid) = self._waiting_estimates.popitem(last=False)
            outputs.append(self._answer(estimate_stamp, theta, valid))
        return outputs

    def on_road_estimate(self, stamp_ns: int, theta_hat: float,
                         valid: bool) -> list[SlipReferenceOutput]:
        outputs = []
        if self._last_estimate_stamp is not None and stamp_ns <= self._last_estimate_stamp:
            if stamp_ns == self._last_estimate_stamp:
                self._notice("duplicate_road_estimate",
                             f"duplicate road_estimate stamp {stamp_ns} ns dropped")
                return outputs
            outputs += self._reset("road_estimate", stamp_ns)
        self._last_estimate_stamp = stamp_ns
        if (stamp_ns in self._wheel_omegas
                or (self._last_wheel_stamp is not None and stamp_ns < self._last_wheel_stamp)):
            outputs.append(self._answer(stamp_ns, theta_hat, valid))
            return outputs
        self._waiting_estimates[stamp_ns] = (theta_hat, valid)
        while len(self._waiting_estimates) > self.settings.buffer_size:
            oldest_stamp, (theta, valid_old) = self._waiting_estimates.popitem(last=False)
            outputs.append(self._answer(oldest_stamp, theta, valid_old))
        return outputs

    # --- internals -----------------------------------------------------------------------------
    def _reset(self, topic: str, stamp_ns: int) -> list[SlipReferenceOutput]:
        self._notice("stamp_reset", f"{topic} stamp went back to {stamp_ns} ns (looped replay?): "
                                    "state reset")
        waiting = list(self._waiting_estimates.items())
        self._reset_state()
        return [self._fallback(stamp, WHEEL_STATE_MISSING) for stamp, _ in waiting]

    def _fallback(self, stamp_ns: int, reason: str) -> SlipReferenceOutput:
        if reason == WHEEL_STATE_MISSING:
            self._notice(reason, f"no wheel_state with stamp {stamp_ns} ns to pair the "
                                 "road_estimate with: fallback slip published")
        return SlipReferenceOutput(stamp_ns, self.settings.fallback_slip_ratio, reason)

    def _answer(self, stamp_ns: int, theta_hat: float, valid: bool) -> SlipReferenceOutput:
        # Estimates are answered in stamp order, so wheel states up to this one can no longer
        # pair with anything: drop them (this one is used now).
        omega = self._wheel_omegas.get(stamp_ns)
        while self._wheel_omegas and next(iter(self._wheel_omegas)) <= stamp_ns:
            self._wheel_omegas.popitem(last=False)
        if omega is None:
            return self._fallback(stamp_ns, WHEEL_STATE_MISSING)
        if not (math.isfinite(theta_hat) and math.isfinite(omega)):
            self._notice(NON_FINITE_INPUT, f"non-finite input theta_hat={theta_hat}, omega={omega} "
                                           f"at {stamp_ns} ns: fallback slip published")
            return SlipReferenceOutput(stamp_ns, self.settings.fallback_slip_ratio,
                                       NON_FINITE_INPUT)
        if valid:
            self._phase_lowest_theta, self._phase_rose = None, False
        elif not self._estimate_descending(theta_hat):
            self.counts[ESTIMATE_NOT_VALID] += 1
            return SlipReferenceOutput(stamp_ns, self.settings.fallback_slip_ratio,
                                       ESTIMATE_NOT_VALID)
        mapped = self.slip_map.evaluate(theta_hat, omega)
        if mapped.theta_clamped:
            domain = self.slip_map.domain
            self._notice("theta_clamped", f"theta_hat={theta_hat:g} outside the training domain "
                                          f"[{domain.theta_min:g}, {domain.theta_max:g}]: clamped")
        if mapped.omega_clamped:
            self._notice("omega_clamped", f"omega={omega:g} rad/s off the optimal-slip locus at "
                                          f"theta_hat={theta_hat:g}: clamped to its edge (normal "
                                          "when rolling freely and below the domain's lowest "
                                          "speed)")
        slip = mapped.slip_ratio
        low, high = self.settings.slip_ratio_min, self.settings.slip_ratio_max
        if not low <= slip <= high:
            self._notice("output_clipped",
                         f"slip reference {slip:.4f} clipped to [{low:g}, {high:g}]")
            slip = min(max(slip, low), high)
        if not valid:
            self.counts[ESTIMATE_DESCENDING] += 1
            return SlipReferenceOutput(stamp_ns, max(slip, self.settings.fallback_slip_ratio),
                                       ESTIMATE_DESCENDING)
        self.counts[MAPPED] += 1
        return SlipReferenceOutput(stamp_ns, slip, MAPPED)

    def _estimate_descending(self, theta_hat: float) -> bool:
        """Track a not-valid phase; True while theta_hat has not risen in it (see the module
        docstring: then the mapped reference is at or below the road's lambda*).
        """
        if not self.settings.conservative_reference:
            return False
        lowest = self._phase_lowest_theta
        if lowest is None or theta_hat < lowest:
            self._phase_lowest_theta = theta_hat
        elif theta_hat > lowest * (1.0 + RISE_TOLERANCE):
            self._phase_rose = True
        return not self._phase_rose


def build_reference_stage(values: dict) -> SlipReferenceStage:
    """The mapping node's core from its parameter values (names as in mapping_node; the plant
    parameters the surface depends on are optional and default to the pinned ones).  The node and
    the one-process loop of the benchmarks both build it here.

    Raises:
        ValueError: inconsistent settings (e.g. the fallback outside the clip range).
        WeightsFileError: a missing, corrupt or mismatched weights file.
    """
    settings = ReferenceSettings(fallback_slip_ratio=values["fallback_slip_ratio"],
                                 slip_ratio_min=values["slip_ratio_min"],
                                 slip_ratio_max=values["slip_ratio_max"],
                                 buffer_size=values["pairing_buffer_size"],
                                 conservative_reference=values["conservative_reference"])
    # The weights file is checked against the surface parameters among these (its hash).
    params = VehicleParameters().with_values_from(values)
    slip_map = SlipMap.load(values["weights_file"] or shipped_weights_path(), params)
    return SlipReferenceStage(slip_map, settings)
