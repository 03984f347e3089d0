"""What the controller node decides, without ROS: pairing by stamp, waiting, fallbacks, counts.

The node answers every ``wheel_state`` stamped t_k with exactly one ``brake_command`` stamped t_k
(docs/design.md §6).  The command needs the ``slip_reference`` of the same stamp; in the
graph it comes after the wheel_state (plant -> estimator -> mapping -> controller), so:

* lockstep (default): a wheel_state whose reference has not arrived waits, at most
  ``reference_wait_s`` of wall time; when its reference arrives it is answered with it; when the
  wait runs out it is answered with the latest earlier reference, if that is at most
  ``reference_max_age_s`` older (sim time, by stamps), else with no reference (the guard then
  tracks its conservative fallback slip).  A reference that arrives first is kept (bounded
  buffer) and used when its wheel_state comes.  Each topic arrives in stamp order, so a
  reference for t_k also settles every wheel_state still waiting for an earlier stamp;
* not lockstep: every wheel_state is answered at once with its own reference if it is already
  there, else the latest earlier one (same age limit), else none.

In a healthy lockstep graph every reference arrives, so the wall-time wait never decides
anything and a run is repeatable bit for bit.

Stamps: a wheel_state (or reference) with the same stamp as the previous one on its topic is a
duplicate and is dropped.  A wheel_state stamp going backwards (a looped replay) answers
whatever still waits, forgets the references stamped after it, and lets the controller see a
negative time step, which resets its law (slip_control.SlipController); a reference stamp
going backwards forgets the buffered references.  The time step of the law is the difference of
consecutive wheel_state stamps, so any period works.

Every kind of event is counted always and reported once as a notice (for the node's log).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

from abs_controller.slip_control import SlipController
from abs_graph.kinematics import slip_ratio
from abs_graph.notices import NoticeCounter
from abs_graph.timebase import NS_PER_S

# How a command's reference was chosen (keys of BrakeCommandStage.counts).
PAIRED = "reference_paired"
LATEST = "reference_latest"
FALLBACK = "reference_fallback"


@dataclass(frozen=True)
class PairingSettings:
    """How wheel states are paired with slip references.

    Attributes:
        lockstep: wait for the reference of the same stamp (True) or use what is there (False).
        reference_wait_s: lockstep: wall time a wheel_state waits for its reference, s.  1 s is
            far above the few milliseconds a healthy graph needs and below the plant's 1.5 s
            command timeout, so a dead mapping node slows the loop down but never stops it.
        reference_max_age_s: a reference older than this (by stamps) than the wheel_state is not
            used; the fallback slip is tracked instead, s.  20 ms is 20 samples of the pinned
            graph: about 0.7 m of road at 33 m/s.
        buffer_size: wheel states that may wait, and references that may be kept, each.
    """

    lockstep: bool = True
    reference_wait_s: float = 1.0
    reference_max_age_s: float = 0.02
    buffer_size: int = 64

    def __post_init__(self):
        if not (math.isfinite(self.reference_wait_s) and self.reference_wait_s >= 0.0):
            raise ValueError(f"reference_wait_s must be >= 0, got {self.reference_wait_s}")
        if not (math.isfinite(self.reference_max_age_s) and self.reference_max_age_s >= 0.0):
            raise ValueError(f"reference_max_age_s must be >= 0, got {self.reference_max_age_s}")
        if self.buffer_size < 1:
            raise ValueError(f"buffer_size must be >= 1, got {self.buffer_size}")


@dataclass(frozen=True)
class BrakeCommandOutput:
    """One brake_command to publish.

    Attributes:
        stamp_ns: the stamp of the wheel_state it answers, integer ns.
        pressure_rate_bar_s: the command u, bar/s (finite, within the actuator limits).
        reference_source: PAIRED, LATEST or FALLBACK.
        status: the guard's verdict on the sample (slip_control.STATUS_*).
    """

    stamp_ns: int
    pressure_rate_bar_s: float
    reference_source: str
    status: str


@dataclass
class _Waiting:
    omega_rad_s: float
    brake_pressure_bar: float
    vehicle_speed_m_s: float
    deadline_s: float


class BrakeCommandStage:
    """Pairs wheel states with slip references by stamp and steps the slip controller.

    Args:
        controller: the guarded slip controller (any law).
        wheel_radius_m: R, m, to compute lambda = (v - R*omega)/v.
        settings: pairing settings.

    ``on_wheel_state``, ``on_slip_reference`` and ``on_wait_timer`` return the commands now
    due, oldest first; ``next_deadline_s`` says when ``on_wait_timer`` has work.  ``now_s`` is
    any monotonic wall clock in seconds (only the lockstep wait uses it).
    """

    def __init__(self, controller: SlipController, wheel_radius_m: float,
                 settings: PairingSettings | None = None):
        if not (math.isfinite(wheel_radius_m) and wheel_radius_m > 0.0):
            raise ValueError(f"wheel_radius_m must be > 0, got {wheel_radius_m}")
        self.controller = controller
        self.wheel_radius_m = wheel_radius_m
        self.settings = settings or PairingSettings()
        #: Every event counted by kind (also the reference sources), each kind noticed once.
        self.notices = NoticeCounter()
        self.commands = 0
        self._waiting: OrderedDict[int, _Waiting] = OrderedDict()
        self._references: OrderedDict[int, float] = OrderedDict()
        self._last_wheel_stamp: int | None = None
        self._last_reference_stamp: int | None = None
        self._last_answered_stamp: int | None = None
        self._reference_reset_since_wheel_state = False

    # --- notices -------------------------------------------------------------------------------
    @property
    def counts(self):
        """Occurrences by kind (a ``collections.Counter``): notices and reference sources."""
        return self.notices.counts

    def _notice(self, kind: str, text: str) -> None:
        self.notices.notice(kind, text)

    def take_notices(self) -> list[str]:
        """Notices of kinds seen for the first time since the last call."""
        return self.notices.take()

    # --- inputs --------------------------------------------------------------------------------
    def on_wheel_state(self, stamp_ns: int, omega_rad_s: float, brake_pressure_bar: float,
                       vehicle_speed_m_s: float, now_s: float) -> list[BrakeCommandOutput]:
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
            if not self._reference_reset_since_wheel_state:
                # The buffered references belong to the old timeline.  (If the reference stamps
                # went back since the last wheel_state, the replay's references are already
                # arriving, and the buffer holds only those.)
                self._references.clear()
                self._last_reference_stamp = None
        self._reference_reset_since_wheel_state = False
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
        outputs: list[BrakeCommandOutput] = []
        if self._last_reference_stamp is not None and stamp_ns <= self._last_reference_stamp:
            if stamp_ns == self._last_reference_stamp:
                self._notice("duplicate_slip_reference",
                             f"duplicate slip_reference stamp {stamp_ns} ns dropped")
                return outputs
            self._notice("reference_stamp_reset", f"slip_reference stamp went back to "
                         f"{stamp_ns} ns (looped replay?): buffered references dropped")
            self._references.clear()
            self._reference_reset_since_wheel_state = True
        self._last_reference_stamp = stamp_ns
        if self._last_answered_stamp is not None and stamp_ns <= self._last_answered_stamp \
                and stamp_ns not in self._waiting:
            # Its wheel_state was answered already (the wait ran out); keep it as the latest.
            self._notice("late_reference", f"slip_reference {stamp_ns} ns arrived after its "
                         "wheel_state was answered")
        self._references[stamp_ns] = slip_reference
        while len(self._references) > self.settings.buffer_size:
            self._references.popitem(last=False)
        # References arrive in stamp order: wheel states before this stamp lost theirs.
        outputs += self._answer_waiting_before(stamp_ns)
        outputs += self._answer_ready(now_s)
        return outputs

    def on_wait_timer(self, now_s: float) -> list[BrakeCommandOutput]:
        """Answer the wheel states whose wait for a reference has run out (every input does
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
        """Wheel states waiting for their reference."""
        return len(self._waiting)

    # --- internals -----------------------------------------------------------------------------
    def _answer_ready(self, now_s: float) -> list[BrakeCommandOutput]:
        """Answer, in order, the waiting wheel states whose reference is here, that need not
        wait (not lockstep) or whose wait has run out.
        """
        outputs = []
        while self._waiting:
            head, waiting = next(iter(self._waiting.items()))
            if head in self._references or not self.settings.lockstep \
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
        # A division, not timebase.interval_s (its ``* 1e-9`` can differ in the last bit).
        dt_s = 0.0 if self._last_answered_stamp is None else \
            (stamp_ns - self._last_answered_stamp) / NS_PER_S
        self._last_answered_stamp = stamp_ns
        # NaN where slip is undefined (standstill, bad input): the guard rejects that sample.
        slip = slip_ratio(sample.vehicle_speed_m_s, sample.omega_rad_s, self.wheel_radius_m)
        command = self.controller.step(slip, reference, sample.vehicle_speed_m_s, dt_s,
                                       sample.brake_pressure_bar)
        self.commands += 1
        return [BrakeCommandOutput(stamp_ns, command, source,
                                   self.controller.diagnostics.last_status)]

    def _reference_for(self, stamp_ns: int) -> tuple[float | None, str]:
        """The reference of this stamp, else the latest earlier one young enough, else None;
        references older than the one chosen can never be used again and are dropped.
        """
        if stamp_ns in self._references:
            reference, source = self._references[stamp_ns], PAIRED
        else:
            earlier = [s for s in self._references if s < stamp_ns]
            max_age_ns = round(self.settings.reference_max_age_s * NS_PER_S)
            if earlier and stamp_ns - earlier[-1] <= max_age_ns:
                reference, source = self._references[earlier[-1]], LATEST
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
        # it on.  The buffer is in stamp order (on_slip_reference drops any stamp going back),
        # so that means dropping all but one of the older ones from its front; in lockstep
        # there is one older reference and nothing to drop.
        older = 0
        for reference_stamp in self._references:
            if reference_stamp >= stamp_ns:
                break
            older += 1
        for _ in range(older - 1):
            self._references.popitem(last=False)
        return reference, source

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
        }
