"""What the controller node decides, without ROS: pairing by stamp, waiting, fallbacks, counts.

The node answers every ``wheel_state`` stamped t_k with exactly one ``brake_command`` stamped t_k
(docs/design.md §6).  The command needs the ``slip_reference`` of the same stamp and, where the
graph has a speed estimator (``PairingSettings.speed_estimate_expected``), the
``speed_estimate`` of the same stamp; in the graph both come after the wheel_state (plant ->
estimator -> speed_estimate, then mapping -> slip_reference -> controller; delivery order across
topics is not guaranteed), so:

* lockstep (default): a wheel_state whose inputs have not all arrived waits, at most
  ``reference_wait_s`` of wall time; when its reference (and its speed estimate, where expected)
  are here it is answered with them; when the wait runs out it is answered with what it has:
  without its reference, with the latest earlier reference, if that is at most
  ``reference_max_age_s`` older (sim time, by stamps), else with no reference (the guard then
  tracks its conservative fallback slip); without its speed estimate, with none (see below).  A
  reference or an estimate that arrives first is kept (bounded buffer) and used when its
  wheel_state comes.  Each topic arrives in stamp order, so a reference (an estimate) for t_k
  also settles every wheel_state still waiting for the reference (the estimate) of an earlier
  stamp;
* not lockstep: every wheel_state is answered at once with its own reference if it is already
  there, else the latest earlier one (same age limit), else none; and with its own speed
  estimate if that is already there (in the graph it comes after the wheel_state, so a car
  without a speed sensor needs lockstep).

In a healthy lockstep graph every input arrives, so the wall-time wait never decides anything
and a run is repeatable bit for bit.  Where the estimate is not expected (a stack with only
wheel_state and slip_reference) nothing waits for it, and the commands are those of the stage
before speed estimates existed.

Vehicle speed (``speed_source``; counted per sample as SPEED_MEASURED / SPEED_ESTIMATED /
SPEED_NONE): "auto" takes the measured ``wheel_state.vehicle_speed`` when it is finite, else the
speed estimate of the same stamp when its ``vehicle_speed`` is finite and it is ``valid``;
"measured" only the former, "estimated" only the latter.  An estimate is used only for the
wheel_state of its own stamp, never for a later one.  With neither, the speed handed to the
guard is NaN, so the sample is answered as a rejected sample (the last command held, an
increase made 0; slip_control.SlipController).  The slip ratio is computed with the chosen
speed.

Wheel speed: with ``extrapolate_held_wheel_speed`` the slip uses omega from
:class:`~abs_controller.held_wheel_speed.HeldWheelSpeed`: while the wheel_state's omega repeats
the previous value (a toothed wheel between its edges; with a noisy sensor, while it stays
within ``held_wheel_speed_noise_sigmas`` of its noise, for at most 1.5 tooth intervals of the
``encoder_teeth``) and the wheel was slowing down, omega extrapolated along its slope over at
least ``held_wheel_speed_slope_window_s``, for at most ``held_wheel_speed_extrapolation_max_s``;
otherwise omega as received.  The number of such samples is ``extrapolated_wheel_speeds`` in the
diagnostics.  The law's identification is given the slip of omega as received
(``measured_slip_ratio``): the extrapolation is the control side's guess, not data.

Reference on a noisy toothed wheel: while the held wheel speed sees noise, the law identifies
the brake (the DAFC; the baselines keep the reference as given) and the pressure is measured,
lambda_d is lowered where needed to 1 - omega_min*R/v, never below the guard's
``fallback_slip_ratio``, with omega_min =
:func:`~abs_controller.held_wheel_speed.resolvable_wheel_speed_rad_s` of the brake's
deceleration K_b*P/I and ``noisy_wheel_speed_loss_per_tooth_max``: the slowest wheel the sensor
reads in time to catch a lock (docs/design.md §5).  Such samples are counted as
``sensor_limited_references``.

Speed probe: when the estimate of the stamp carries a finite ``slip_scale`` in (0, 1], the law
tracks slip_scale * lambda_d (a reference given and in [0, 1]; the guard's fallback slip is not
scaled); a scale below 1 counts as a probe sample.  Any other slip_scale is ignored (counted).

Stamps: a wheel_state (or reference, or estimate) with the same stamp as the previous one on its
topic is a duplicate and is dropped.  A wheel_state stamp going backwards (a looped replay)
answers whatever still waits, forgets the references and estimates stamped after it, and lets
the controller see a negative time step, which resets its law (slip_control.SlipController); a
reference (estimate) stamp going backwards forgets the buffered references (estimates).  An
estimate whose wheel_state was answered already is late and dropped.  The time step of the law
is the difference of consecutive wheel_state stamps, so any period works.

Every kind of event is counted always and reported once as a notice (for the node's log).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

from abs_controller.held_wheel_speed import (ENCODER_TEETH, EXTRAPOLATION_MAX_S, HeldWheelSpeed,
                                             NOISE_SIGMAS, SLOPE_WINDOW_S,
                                             SPEED_LOSS_PER_TOOTH_MAX,
                                             resolvable_wheel_speed_rad_s)
from abs_controller.slip_control import SlipController
from abs_graph.kinematics import slip_ratio
from abs_graph.notices import NoticeCounter
from abs_graph.timebase import NS_PER_S

# How a command's reference was chosen (keys of BrakeCommandStage.counts).
PAIRED = "reference_paired"
LATEST = "reference_latest"
FALLBACK = "reference_fallback"

# Where a command's vehicle speed came from (keys of BrakeCommandStage.counts).
SPEED_MEASURED = "speed_measured"
SPEED_ESTIMATED = "speed_estimated"
SPEED_NONE = "speed_none"

#: Values of ``speed_source``; the first is the default.
SPEED_SOURCES = ("auto", "measured", "estimated")

#: Samples whose reference was scaled by a slip_scale below 1 (key of BrakeCommandStage.counts).
PROBE_SAMPLES = "probe_samples"
#: Samples whose reference was lowered for a noisy toothed wheel (key of BrakeCommandStage.counts).
SENSOR_LIMITED_REFERENCES = "sensor_limited_references"


@dataclass(frozen=True)
class PairingSettings:
    """How wheel states are paired with slip references (and speed estimates).

    Attributes:
        lockstep: wait for the reference of the same stamp (True) or use what is there (False).
        reference_wait_s: lockstep: wall time a wheel_state waits for its reference (and its
            speed estimate), s.  1 s is far above the few milliseconds a healthy graph needs
            and below the plant's 1.5 s command timeout, so a dead mapping node slows the loop
            down but never stops it.
        reference_max_age_s: a reference older than this (by stamps) than the wheel_state is not
            used; the fallback slip is tracked instead, s.  20 ms is 20 samples of the pinned
            graph: about 0.7 m of road at 33 m/s.
        buffer_size: wheel states that may wait, and references and speed estimates that may be
            kept, each.
        speed_estimate_expected: lockstep: a wheel_state waits for the speed_estimate of its
            stamp too (the graph has an estimator publishing one per sample).  False (a stack
            with only wheel_state and slip_reference): nothing waits for one.
    """

    lockstep: bool = True
    reference_wait_s: float = 1.0
    reference_max_age_s: float = 0.02
    buffer_size: int = 64
    speed_estimate_expected: bool = False

    def __post_init__(self):
        if not (math.isfinite(self.reference_wait_s) and self.reference_wait_s >= 0.0):
            raise ValueError(f"reference_wait_s must be >= 0, got {self.reference_wait_s}")
        if not (math.isfinite(self.reference_max_age_s) and self.reference_max_age_s >= 0.0):
            raise ValueError(f"reference_max_age_s must be >= 0, got {self.reference_max_age_s}")
        if self.buffer_size < 1:
            raise ValueError(f"buffer_size must be >= 1, got {self.buffer_size}")


@dataclass(frozen=True)
class SpeedEstimateSample:
    """What the controller takes from one speed_estimate message.

    Attributes:
        vehicle_speed_m_s: estimated vehicle speed v_hat, m/s (NaN: no estimate).
        slip_scale: 1 normally; in (0, 1) during a speed probe (the law tracks
            slip_scale * lambda_d); dimensionless.
        valid: whether v_hat may be used for the slip ratio.
    """

    vehicle_speed_m_s: float
    slip_scale: float = 1.0
    valid: bool = True

    @property
    def usable_speed(self) -> bool:
        """Whether the estimate gives a speed: valid, with a finite v_hat."""
        return bool(self.valid) and math.isfinite(self.vehicle_speed_m_s)


@dataclass(frozen=True)
class BrakeCommandOutput:
    """One brake_command to publish.

    Attributes:
        stamp_ns: the stamp of the wheel_state it answers, integer ns.
        pressure_rate_bar_s: the command u, bar/s (finite, within the actuator limits).
        reference_source: PAIRED, LATEST or FALLBACK.
        status: the guard's verdict on the sample (slip_control.STATUS_*).
        speed_source: SPEED_MEASURED, SPEED_ESTIMATED or SPEED_NONE.
    """

    stamp_ns: int
    pressure_rate_bar_s: float
    reference_source: str
    status: str
    speed_source: str


@dataclass
class _Waiting:
    omega_rad_s: float
    brake_pressure_bar: float
    vehicle_speed_m_s: float
    deadline_s: float
    # A later stamp arrived on that topic: this sample's own will not come.
    reference_lost: bool = False
    estimate_lost: bool = False


class _StampedInput:
    """The buffered samples of one input topic by stamp (bounded, in stamp order), with the
    duplicate and backwards-stamp rules of the module docstring.

    Args:
        topic: its name in notices.
        kinds: (duplicate, stamp reset) notice kinds.
        buffer_size: samples kept at most (the oldest are dropped).
    """

    def __init__(self, topic: str, kinds: tuple[str, str], buffer_size: int):
        self.topic = topic
        self.duplicate_kind, self.reset_kind = kinds
        self.buffer_size = buffer_size
        self.samples: OrderedDict[int, object] = OrderedDict()
        self.last_stamp: int | None = None
        #: The stamps went back since the last wheel_state: the buffer holds the new timeline.
        self.reset_since_wheel_state = False

    def accept(self, stamp_ns: int, notice) -> bool:
        """Apply the stamp rules to a new sample: False for a duplicate (dropped); a stamp going
        back forgets the buffer.  ``notice(kind, text)`` is told of either.
        """
        if self.last_stamp is not None and stamp_ns <= self.last_stamp:
            if stamp_ns == self.last_stamp:
                notice(self.duplicate_kind, f"duplicate {self.topic} stamp {stamp_ns} ns dropped")
                return False
            notice(self.reset_kind, f"{self.topic} stamp went back to {stamp_ns} ns (looped "
                   f"replay?): buffered {self.topic} samples dropped")
            self.samples.clear()
            self.reset_since_wheel_state = True
        self.last_stamp = stamp_ns
        return True

    def store(self, stamp_ns: int, sample) -> None:
        self.samples[stamp_ns] = sample
        while len(self.samples) > self.buffer_size:
            self.samples.popitem(last=False)

    def on_wheel_state_reset(self) -> None:
        """The wheel_state stamps went back: the buffered samples belong to the old timeline.
        (If this topic's stamps went back since the last wheel_state, the replay's samples are
        already arriving, and the buffer holds only those.)
        """
        if not self.reset_since_wheel_state:
            self.samples.clear()
            self.last_stamp = None


class BrakeCommandStage:
    """Pairs wheel states with slip references (and speed estimates) by stamp and steps the
    slip controller.

    Args:
        controller: the guarded slip controller (any law).
        wheel_radius_m: R, m, to compute lambda = (v - R*omega)/v.
        settings: pairing settings.
        speed_source: one of SPEED_SOURCES (the module docstring says what each takes).
        extrapolate_held_wheel_speed: extrapolate a held omega (the module docstring).
        held_wheel_speed_slope_window_s: least time between the two updates of omega whose
            slope is extrapolated, s.
        held_wheel_speed_noise_sigmas: a sample within this many noise standard deviations of
            the held value is held.
        held_wheel_speed_extrapolation_max_s: longest extrapolation from an update, s.
        encoder_teeth: teeth of the wheel-speed sensor's toothed wheel (0: not known).
        noisy_wheel_speed_loss_per_tooth_max: the reference limit on a noisy toothed wheel (the
            module docstring), in units of the wheel speed (>= 0; 0: off).

    ``on_wheel_state``, ``on_slip_reference``, ``on_speed_estimate`` and ``on_wait_timer``
    return the commands now due, oldest first; ``next_deadline_s`` says when ``on_wait_timer``
    has work.  ``now_s`` is any monotonic wall clock in seconds (only the lockstep wait uses
    it).
    """

    def __init__(self, controller: SlipController, wheel_radius_m: float,
                 settings: PairingSettings | None = None, speed_source: str = SPEED_SOURCES[0],
                 extrapolate_held_wheel_speed: bool = True,
                 held_wheel_speed_slope_window_s: float = SLOPE_WINDOW_S,
                 held_wheel_speed_noise_sigmas: float = NOISE_SIGMAS,
                 held_wheel_speed_extrapolation_max_s: float = EXTRAPOLATION_MAX_S,
                 encoder_teeth: int = ENCODER_TEETH,
                 noisy_wheel_speed_loss_per_tooth_max: float = SPEED_LOSS_PER_TOOTH_MAX):
        if not (math.isfinite(wheel_radius_m) and wheel_radius_m > 0.0):
            raise ValueError(f"wheel_radius_m must be > 0, got {wheel_radius_m}")
        if speed_source not in SPEED_SOURCES:
            raise ValueError(f"speed_source must be one of {', '.join(SPEED_SOURCES)}, got "
                             f"{speed_source!r}")
        if not (math.isfinite(noisy_wheel_speed_loss_per_tooth_max)
                and noisy_wheel_speed_loss_per_tooth_max >= 0.0):
            raise ValueError(f"noisy_wheel_speed_loss_per_tooth_max must be >= 0, got "
                             f"{noisy_wheel_speed_loss_per_tooth_max}")
        self.controller = controller
        self.wheel_radius_m = wheel_radius_m
        self.noisy_wheel_speed_loss_per_tooth_max = noisy_wheel_speed_loss_per_tooth_max
        self.settings = settings or PairingSettings()
        self.speed_source = speed_source
        #: Every event counted by kind (also the reference and speed sources), each kind
        #: noticed once.
        self.notices = NoticeCounter()
        self.commands = 0
        self._waiting: OrderedDict[int, _Waiting] = OrderedDict()
        self._references = _StampedInput("slip_reference", ("duplicate_slip_reference",
                                                            "reference_stamp_reset"),
                                         self.settings.buffer_size)
        self._estimates = _StampedInput("speed_estimate", ("duplicate_speed_estimate",
                                                           "speed_estimate_stamp_reset"),
                                        self.settings.buffer_size)
        self._last_wheel_stamp: int | None = None
        self._last_answered_stamp: int | None = None
        self._held_wheel_speed = (HeldWheelSpeed(held_wheel_speed_slope_window_s,
                                                 held_wheel_speed_noise_sigmas,
                                                 held_wheel_speed_extrapolation_max_s,
                                                 encoder_teeth)
                                  if extrapolate_held_wheel_speed else None)

    # --- notices -------------------------------------------------------------------------------
    @property
    def counts(self):
        """Occurrences by kind (a ``collections.Counter``): notices, reference and speed
        sources, probe samples.
        """
        return self.notices.counts

    def _notice(self, kind: str, text: str) -> None:
        self.notices.notice(kind, text)

    def take_notices(self) -> list[str]:
        """Notices of kinds seen for the first time since the last call."""
        return self.notices.take()

    # --- inputs --------------------------------------------------------------------------------
    def on_wheel_state(self, stamp_ns: int, omega_rad_s: float, brake_pressure_bar: float,
                       vehicle_speed_m_s: float, now_s: float) -> list[BrakeCommandOutput]:
        """A wheel_state: omega rad/s, brake pressure bar, measured vehicle speed m/s (NaN: no
        speed sensor).
        """
        outputs: list[BrakeCommandOutput] = []
        if self._last_wheel_stamp is not None and stamp_ns <= self._last_wheel_stamp:
            if stamp_ns == self._last_wheel_stamp:
                self._notice("duplicate_wheel_state",
                             f"duplicate wheel_state stamp {stamp_ns} ns dropped")
                return outputs
            self._notice("stamp_reset", f"wheel_state stamp went back to {stamp_ns} ns (looped "
                         "replay?): pending samples answered, later references dropped, law "
                         "reset")
            outputs += self._answer_waiting_before(None)
            if self._held_wheel_speed is not None:
                self._held_wheel_speed.reset()
            self._references.on_wheel_state_reset()
            self._estimates.on_wheel_state_reset()
        self._references.reset_since_wheel_state = False
        self._estimates.reset_since_wheel_state = False
        self._last_wheel_stamp = stamp_ns
        self._waiting[stamp_ns] = _Waiting(omega_rad_s, brake_pressure_bar, vehicle_speed_m_s,
                                           now_s + self.settings.reference_wait_s)
        if len(self._waiting) > self.settings.buffer_size:
            self._notice("wait_overflow", "more wheel states waiting than buffer_size: the "
                         "oldest answered without waiting longer")
            outputs += self._answer_head()
        outputs += self._answer_ready(now_s)
        return outputs

    def on_slip_reference(self, stamp_ns: int, slip_reference: float,
                          now_s: float) -> list[BrakeCommandOutput]:
        """A slip_reference: lambda_d (dimensionless)."""
        if not self._references.accept(stamp_ns, self._notice):
            return []
        if self._last_answered_stamp is not None and stamp_ns <= self._last_answered_stamp \
                and stamp_ns not in self._waiting:
            # Its wheel_state was answered already (the wait ran out); keep it as the latest.
            self._notice("late_reference", f"slip_reference {stamp_ns} ns arrived after its "
                         "wheel_state was answered")
        self._references.store(stamp_ns, slip_reference)
        # References arrive in stamp order: wheel states before this stamp lost theirs.
        for waiting_stamp, waiting in self._waiting.items():
            if waiting_stamp >= stamp_ns:
                break
            waiting.reference_lost = True
        return self._answer_ready(now_s)

    def on_speed_estimate(self, stamp_ns: int, estimate: SpeedEstimateSample,
                          now_s: float) -> list[BrakeCommandOutput]:
        """A speed_estimate (used only by the wheel_state of the same stamp)."""
        if not self._estimates.accept(stamp_ns, self._notice):
            return []
        if self._last_answered_stamp is not None and stamp_ns <= self._last_answered_stamp \
                and stamp_ns not in self._waiting and not self._estimates.reset_since_wheel_state:
            # Its wheel_state was answered already; a later one never uses it.
            self._notice("late_speed_estimate", f"speed_estimate {stamp_ns} ns arrived after "
                         "its wheel_state was answered: dropped")
            return []
        self._estimates.store(stamp_ns, estimate)
        # Estimates arrive in stamp order: wheel states before this stamp lost theirs.
        for waiting_stamp, waiting in self._waiting.items():
            if waiting_stamp >= stamp_ns:
                break
            waiting.estimate_lost = True
        return self._answer_ready(now_s)

    def on_wait_timer(self, now_s: float) -> list[BrakeCommandOutput]:
        """Answer the wheel states whose wait for their inputs has run out (every input does
        this too; the timer is for the time between inputs).
        """
        return self._answer_ready(now_s)

    def next_deadline_s(self) -> float | None:
        """Wall time at which the oldest waiting wheel_state gives up waiting, or None."""
        return next(iter(self._waiting.values())).deadline_s if self._waiting else None

    @property
    def last_answered_stamp_ns(self) -> int | None:
        """Stamp of the last wheel_state answered, integer ns (None before the first)."""
        return self._last_answered_stamp

    @property
    def waiting(self) -> int:
        """Wheel states waiting for their inputs."""
        return len(self._waiting)

    # --- internals -----------------------------------------------------------------------------
    def _settled(self, stamp_ns: int, waiting: _Waiting) -> bool:
        """Whether nothing more is to come for this wheel state: its reference is here or
        lost, and so is its speed estimate where one is expected.
        """
        if not (stamp_ns in self._references.samples or waiting.reference_lost):
            return False
        return not self.settings.speed_estimate_expected or waiting.estimate_lost \
            or stamp_ns in self._estimates.samples

    def _answer_ready(self, now_s: float) -> list[BrakeCommandOutput]:
        """Answer, in order, the waiting wheel states whose inputs are settled, that need not
        wait (not lockstep) or whose wait has run out.
        """
        outputs = []
        while self._waiting:
            head, waiting = next(iter(self._waiting.items()))
            if self._settled(head, waiting) or not self.settings.lockstep \
                    or waiting.deadline_s <= now_s:
                outputs += self._answer_head()
            else:
                break
        return outputs

    def _answer_waiting_before(self, stamp_ns: int | None) -> list[BrakeCommandOutput]:
        """Answer every waiting wheel state stamped before ``stamp_ns`` (all if None)."""
        outputs = []
        while self._waiting and (stamp_ns is None or next(iter(self._waiting)) < stamp_ns):
            outputs += self._answer_head()
        return outputs

    def _answer_head(self) -> list[BrakeCommandOutput]:
        stamp_ns, sample = self._waiting.popitem(last=False)
        reference, source = self._reference_for(stamp_ns)
        self.counts[source] += 1
        estimate = self._estimate_for(stamp_ns)
        vehicle_speed_m_s, speed_source = self._vehicle_speed(sample.vehicle_speed_m_s, estimate)
        self.counts[speed_source] += 1
        if speed_source == SPEED_NONE:
            self._notice("no_vehicle_speed", f"no usable vehicle speed for the wheel_state "
                         f"{stamp_ns} ns (speed_source {self.speed_source}): command held")
        reference = self._probe_scaled(stamp_ns, reference, estimate)
        # A division, not timebase.interval_s (its ``* 1e-9`` can differ in the last bit).
        dt_s = 0.0 if self._last_answered_stamp is None else \
            (stamp_ns - self._last_answered_stamp) / NS_PER_S
        self._last_answered_stamp = stamp_ns
        # NaN where slip is undefined (standstill, bad input, no speed): the guard rejects that
        # sample.
        omega_rad_s = sample.omega_rad_s if self._held_wheel_speed is None else \
            self._held_wheel_speed.update(stamp_ns / NS_PER_S, sample.omega_rad_s)
        slip = slip_ratio(vehicle_speed_m_s, omega_rad_s, self.wheel_radius_m)
        reference = self._sensor_limited(reference, vehicle_speed_m_s, sample.brake_pressure_bar)
        command = self.controller.step(
            slip, reference, vehicle_speed_m_s, dt_s, sample.brake_pressure_bar,
            measured_slip_ratio=slip_ratio(vehicle_speed_m_s, sample.omega_rad_s,
                                           self.wheel_radius_m))
        self.commands += 1
        return [BrakeCommandOutput(stamp_ns, command, source,
                                   self.controller.diagnostics.last_status, speed_source)]

    def _sensor_limited(self, reference: float | None, vehicle_speed_m_s: float,
                        brake_pressure_bar: float) -> float | None:
        """``reference`` lowered to what a noisy toothed wheel reads in time (module
        docstring); unchanged where that does not apply.
        """
        held = self._held_wheel_speed
        law = self.controller.law
        if reference is None or held is None or not hasattr(law, "brake_deceleration_rad_s2") \
                or held.tooth_angle_rad == 0.0 or held.noise_std_rad_s() == 0.0 \
                or not (math.isfinite(brake_pressure_bar) and vehicle_speed_m_s > 0.0):
            return reference
        slowest_rad_s = resolvable_wheel_speed_rad_s(
            held.tooth_angle_rad, law.brake_deceleration_rad_s2(brake_pressure_bar),
            self.noisy_wheel_speed_loss_per_tooth_max)
        floor = self.controller.settings.fallback_slip_ratio
        limit = max(floor, 1.0 - slowest_rad_s * self.wheel_radius_m / vehicle_speed_m_s)
        if reference <= limit:
            return reference
        self.counts[SENSOR_LIMITED_REFERENCES] += 1
        return limit

    def _reference_for(self, stamp_ns: int) -> tuple[float | None, str]:
        """The reference of this stamp, else the latest earlier one young enough, else None;
        references older than the one chosen can never be used again and are dropped.
        """
        references = self._references.samples
        if stamp_ns in references:
            reference, source = references[stamp_ns], PAIRED
        else:
            earlier = [s for s in references if s < stamp_ns]
            max_age_ns = round(self.settings.reference_max_age_s * NS_PER_S)
            if earlier and stamp_ns - earlier[-1] <= max_age_ns:
                reference, source = references[earlier[-1]], LATEST
            else:
                if not earlier:
                    self._notice("reference_missing", f"no slip_reference for the wheel_state "
                                 f"{stamp_ns} ns: fallback slip")
                else:
                    self._notice("reference_stale", f"latest slip_reference is "
                                 f"{(stamp_ns - earlier[-1]) / NS_PER_S:.3f} s older than the "
                                 f"wheel_state {stamp_ns} ns: fallback slip")
                reference, source = None, FALLBACK
        # Keep the latest reference before this stamp (the next sample's LATEST) and all from
        # it on.  The buffer is in stamp order (a stamp going back empties it), so that means
        # dropping all but one of the older ones from its front; in lockstep there is one older
        # reference and nothing to drop.
        older = 0
        for reference_stamp in references:
            if reference_stamp >= stamp_ns:
                break
            older += 1
        for _ in range(older - 1):
            references.popitem(last=False)
        return reference, source

    def _estimate_for(self, stamp_ns: int) -> SpeedEstimateSample | None:
        """The speed estimate of exactly this stamp, or None; it and the older ones are
        dropped (no later wheel_state may use them).
        """
        estimates = self._estimates.samples
        estimate = estimates.get(stamp_ns)
        while estimates and next(iter(estimates)) <= stamp_ns:
            estimates.popitem(last=False)
        if estimate is None and self.settings.speed_estimate_expected:
            self._notice("speed_estimate_missing", f"no speed_estimate for the wheel_state "
                         f"{stamp_ns} ns")
        return estimate

    def _vehicle_speed(self, measured_m_s: float,
                       estimate: SpeedEstimateSample | None) -> tuple[float, str]:
        """(speed handed to the guard in m/s, SPEED_*) by ``speed_source``; NaN with
        SPEED_NONE.
        """
        if self.speed_source != "estimated" and math.isfinite(measured_m_s):
            return measured_m_s, SPEED_MEASURED
        if self.speed_source != "measured" and estimate is not None and estimate.usable_speed:
            return estimate.vehicle_speed_m_s, SPEED_ESTIMATED
        return math.nan, SPEED_NONE

    def _probe_scaled(self, stamp_ns: int, reference: float | None,
                      estimate: SpeedEstimateSample | None) -> float | None:
        """slip_scale * reference during a speed probe (see the module docstring), else the
        reference unchanged.
        """
        if estimate is None or estimate.slip_scale == 1.0:
            return reference
        scale = estimate.slip_scale
        if not (math.isfinite(scale) and 0.0 < scale <= 1.0):
            self._notice("invalid_slip_scale", f"speed_estimate {stamp_ns} ns has slip_scale "
                         f"{scale} (must be finite, in (0, 1]): ignored")
            return reference
        if reference is None or not 0.0 <= reference <= 1.0:  # NaN fails the comparison too
            return reference  # the guard's fallback slip, unscaled
        self.counts[PROBE_SAMPLES] += 1
        return scale * reference

    # --- diagnostics ---------------------------------------------------------------------------
    def diagnostic_values(self) -> dict[str, float | int | str | bool]:
        """Cumulative counters and the controller's state, for /diagnostics."""
        diag = self.controller.diagnostics
        law = self.controller.law
        return {
            "commands": self.commands,
            "waiting_wheel_states": self.waiting,
            PAIRED: self.counts[PAIRED],
            LATEST: self.counts[LATEST],
            FALLBACK: self.counts[FALLBACK],
            "reference_missing": self.counts["reference_missing"],
            "reference_stale": self.counts["reference_stale"],
            "late_references": self.counts["late_reference"],
            "invalid_references": diag.invalid_references,
            "duplicate_wheel_states": self.counts["duplicate_wheel_state"],
            "duplicate_slip_references": self.counts["duplicate_slip_reference"],
            "stamp_resets": self.counts["stamp_reset"],
            "speed_source": self.speed_source,
            SPEED_MEASURED: self.counts[SPEED_MEASURED],
            SPEED_ESTIMATED: self.counts[SPEED_ESTIMATED],
            SPEED_NONE: self.counts[SPEED_NONE],
            "speed_estimate_missing": self.counts["speed_estimate_missing"],
            "late_speed_estimates": self.counts["late_speed_estimate"],
            "duplicate_speed_estimates": self.counts["duplicate_speed_estimate"],
            PROBE_SAMPLES: self.counts[PROBE_SAMPLES],
            "invalid_slip_scales": self.counts["invalid_slip_scale"],
            SENSOR_LIMITED_REFERENCES: self.counts[SENSOR_LIMITED_REFERENCES],
            "extrapolated_wheel_speeds": (0 if self._held_wheel_speed is None else
                                          self._held_wheel_speed.extrapolated_samples),
            "rejected_samples": diag.rejected_samples,
            "low_speed_samples": diag.low_speed_samples,
            "time_resets": diag.time_resets,
            "time_gaps": diag.time_gaps,
            "saturated_samples": diag.saturated_samples,
            "saturated": diag.saturated,
            "adaptation_norm": diag.adaptation_norm,
            "adaptation_bound": float(getattr(law, "adaptation_bound", 0.0)),
            "last_status": diag.last_status,
            "last_command_bar_s": diag.last_command_bar_s,
            # What a self-tuning law identified (the DAFC: abs_controller.identification).
            **(law.identification_values() if hasattr(law, "identification_values") else {}),
        }
