"""What the estimator node decides, without ROS: pairing wheel_state with imu, choosing the
estimator per sample, and the stamps.

Every ``wheel_state`` stamped t_k gets exactly one answer with its stamp: a ``speed_estimate``
(v_hat, its std, the slip scale of a speed probe) and a ``road_estimate`` (theta_hat, v_hat,
valid), both from the same estimator core.

Which core answers (parameter ``estimator``):

* ``observer``: the report's theta observer (:class:`abs_estimator.observer.ThetaObserver`,
  omega and the brake pressure; it needs the vehicle's K_b, I and m);
* ``fusion``: the accelerometer fusion (:class:`abs_estimator.speed_fusion.SpeedFusion`, omega
  and the longitudinal acceleration; it needs only R, F_z/m and the tyre).  A sample without
  accelerometer data is answered with its held estimate (counted as ``no_accelerometer``);
* ``auto`` (default): the fusion on the samples that carry accelerometer data, the observer on
  the others -- so a car with an accelerometer gets the fusion and the report's scenarios
  (no accelerometer) keep the observer's numbers.  Each core keeps its own time base: a core
  not stepped for a while sees that gap as its next dt.

A sample "carries accelerometer data" when its imu has a finite acceleration and a variance
>= 0 (REP 145 marks "no data" with covariance[0] = -1).

Pairing (only when the graph has an imu publisher, ``imu_expected``): the plant publishes the
imu and the wheel_state of a stamp together, in no guaranteed order of arrival, so a wheel_state
waits for its imu -- at most ``imu_wait_s`` of wall time, then it is answered without (counted
as ``imu_missing``); an imu that comes first is kept (bounded buffer) until its wheel_state
comes; an imu stamped after a waiting wheel_state settles it (each topic arrives in order).  In a
healthy graph every imu arrives, so the wall-time wait never decides anything and a run is
repeatable bit for bit.  Without ``imu_expected`` every wheel_state is answered at once, with
the imu of its stamp if one is buffered.

Stamps: a stamp equal to the previous one on its topic is a duplicate and is dropped; a
wheel_state stamp going backwards (a looped replay) answers what waits, resets both cores and
forgets the buffered imu samples.  Every event is counted and noticed once.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

from abs_estimator.observer import build_observer
from abs_estimator.speed_fusion import build_speed_fusion
from abs_graph.notices import NoticeCounter
from abs_graph.timebase import interval_s

#: Values of the ``estimator`` parameter.
ESTIMATOR_CHOICES = ("auto", "observer", "fusion")
#: Which core answered a sample (keys of EstimationStage.counts).
OBSERVER, FUSION = "observer", "fusion"


@dataclass(frozen=True)
class StageSettings:
    """How the estimator node pairs and chooses.

    Attributes:
        estimator: one of :data:`ESTIMATOR_CHOICES`.
        imu_expected: the graph has an imu publisher: a wheel_state waits for its imu.
        imu_wait_s: longest wall time a wheel_state waits for its imu, s.  0.5 s is far above
            the milliseconds a healthy graph needs and below the plant's 1.5 s command timeout.
        buffer_size: wheel states that may wait, and imu samples that may be kept, each.
    """

    estimator: str = "auto"
    imu_expected: bool = False
    imu_wait_s: float = 0.5
    buffer_size: int = 64

    def __post_init__(self):
        if self.estimator not in ESTIMATOR_CHOICES:
            raise ValueError(f"estimator must be one of {', '.join(ESTIMATOR_CHOICES)}, got "
                             f"{self.estimator!r}")
        if not (math.isfinite(self.imu_wait_s) and self.imu_wait_s >= 0.0):
            raise ValueError(f"imu_wait_s must be >= 0, got {self.imu_wait_s}")
        if self.buffer_size < 1:
            raise ValueError(f"buffer_size must be >= 1, got {self.buffer_size}")


@dataclass(frozen=True)
class EstimationOutput:
    """The answer to one wheel_state: what road_estimate and speed_estimate carry.

    Attributes:
        stamp_ns: the wheel_state's stamp, integer ns.
        theta_hat: road parameter estimate.
        vehicle_speed_hat_m_s: vehicle speed estimate, m/s.
        valid: theta_hat may be trusted (road_estimate.valid).
        vehicle_speed_std_m_s: standard deviation of v_hat, m/s (NaN: the observer has none).
        slip_scale: 1, or below 1 while the fusion asks for a speed probe.
        source: OBSERVER or FUSION.
        accepted: False when the core rejected the sample (its held estimate is answered).
    """

    stamp_ns: int
    theta_hat: float
    vehicle_speed_hat_m_s: float
    valid: bool
    vehicle_speed_std_m_s: float
    slip_scale: float
    source: str
    accepted: bool

    @property
    def speed_valid(self) -> bool:
        """v_hat may be used for the slip ratio (speed_estimate.valid): the sample was accepted."""
        return self.accepted


@dataclass
class _Waiting:
    omega_rad_s: float
    brake_pressure_bar: float
    deadline_s: float


class EstimationStage:
    """Pairs wheel states with imu samples by stamp and steps the chosen estimator core.

    Args:
        observer: the theta observer (``step(omega, pressure, dt)``, ``reset()``).
        fusion: the accelerometer fusion (``step(omega, acceleration, variance, dt)``,
            ``reset()``), or None when ``settings.estimator`` is ``observer``.
        settings: the choice and the pairing.

    ``on_wheel_state``, ``on_imu`` and ``on_wait_timer`` return the answers now due, oldest
    first; ``next_deadline_s`` says when ``on_wait_timer`` has work; ``now_s`` is any monotonic
    wall clock in seconds (only the wait uses it).
    """

    def __init__(self, observer, fusion, settings: StageSettings):
        if fusion is None and settings.estimator != "observer":
            raise ValueError(f"estimator '{settings.estimator}' needs the fusion core")
        self.observer = observer
        self.fusion = fusion
        self.settings = settings
        #: Every event counted by kind (also which core answered), each kind noticed once.
        self.notices = NoticeCounter()
        self._waiting: OrderedDict[int, _Waiting] = OrderedDict()
        self._imu: OrderedDict[int, tuple[float, float]] = OrderedDict()
        self._last_wheel_stamp: int | None = None
        self._last_imu_stamp: int | None = None
        self._last_answered_stamp: int | None = None
        # Each core's time base: the stamp it was last stepped at.
        self._last_stepped: dict[str, int | None] = {OBSERVER: None, FUSION: None}

    @property
    def counts(self):
        """Occurrences by kind (a ``collections.Counter``)."""
        return self.notices.counts

    def take_notices(self) -> list[str]:
        """Notices of kinds seen for the first time since the last call."""
        return self.notices.take()

    # --- inputs --------------------------------------------------------------------------------
    def on_wheel_state(self, stamp_ns: int, omega_rad_s: float, brake_pressure_bar: float,
                       now_s: float) -> list[EstimationOutput]:
        outputs: list[EstimationOutput] = []
        if self._last_wheel_stamp is not None and stamp_ns <= self._last_wheel_stamp:
            if stamp_ns == self._last_wheel_stamp:
                self.notices.notice("duplicate_wheel_state",
                                    f"dropped a duplicate wheel_state stamped {stamp_ns} ns")
                return outputs
            self.notices.notice("stamp_reset", f"wheel_state stamp went back from "
                                f"{self._last_wheel_stamp} to {stamp_ns} ns: observer reset and "
                                "fusion reset (a looped replay?)")
            outputs += self._answer_all()
            self._reset()
        self._last_wheel_stamp = stamp_ns
        self._waiting[stamp_ns] = _Waiting(omega_rad_s, brake_pressure_bar,
                                           now_s + self.settings.imu_wait_s)
        if len(self._waiting) > self.settings.buffer_size:
            self.notices.notice("wait_overflow", "more wheel states waiting than buffer_size: "
                                "the oldest answered without waiting longer")
            outputs.append(self._answer_head())
        outputs += self._answer_ready(now_s)
        return outputs

    def on_imu(self, stamp_ns: int, acceleration_m_s2: float, variance_m2_s4: float,
               now_s: float) -> list[EstimationOutput]:
        """An imu sample: ``linear_acceleration.x`` (m/s^2) and its variance
        (``linear_acceleration_covariance[0]``, m^2/s^4; -1: no data).
        """
        if self._last_imu_stamp is not None and stamp_ns <= self._last_imu_stamp:
            if stamp_ns == self._last_imu_stamp:
                self.notices.notice("duplicate_imu",
                                    f"dropped a duplicate imu stamped {stamp_ns} ns")
                return []
            self.notices.notice("imu_stamp_reset", f"imu stamp went back to {stamp_ns} ns: "
                                "buffered imu samples dropped")
            self._imu.clear()
        self._last_imu_stamp = stamp_ns
        if self._last_answered_stamp is not None and stamp_ns <= self._last_answered_stamp:
            self.notices.notice("late_imu", f"imu {stamp_ns} ns arrived after its wheel_state "
                                "was answered: dropped")
            return []
        self._imu[stamp_ns] = (acceleration_m_s2, variance_m2_s4)
        while len(self._imu) > self.settings.buffer_size:
            self._imu.popitem(last=False)
        # imu samples arrive in stamp order: wheel states before this stamp lost theirs.
        outputs = []
        while self._waiting and next(iter(self._waiting)) < stamp_ns:
            outputs.append(self._answer_head())
        return outputs + self._answer_ready(now_s)

    def on_wait_timer(self, now_s: float) -> list[EstimationOutput]:
        """Answer the wheel states whose wait for their imu has run out."""
        return self._answer_ready(now_s)

    def next_deadline_s(self) -> float | None:
        """Wall time at which the oldest waiting wheel_state gives up waiting, or None."""
        return next(iter(self._waiting.values())).deadline_s if self._waiting else None

    def reset_cores(self) -> None:
        """Reset both cores and their time bases (what a stamp going back does)."""
        self.observer.reset()
        if self.fusion is not None:
            self.fusion.reset()
        self._last_stepped = {OBSERVER: None, FUSION: None}

    # --- internals -----------------------------------------------------------------------------
    def _reset(self) -> None:
        self.reset_cores()
        self._imu.clear()
        self._last_imu_stamp = None
        self._last_answered_stamp = None

    def _answer_ready(self, now_s: float) -> list[EstimationOutput]:
        outputs = []
        while self._waiting:
            head, waiting = next(iter(self._waiting.items()))
            if head in self._imu or not self.settings.imu_expected or waiting.deadline_s <= now_s:
                outputs.append(self._answer_head())
            else:
                break
        return outputs

    def _answer_all(self) -> list[EstimationOutput]:
        return [self._answer_head() for _ in range(len(self._waiting))]

    def _answer_head(self) -> EstimationOutput:
        stamp_ns, sample = self._waiting.popitem(last=False)
        self._last_answered_stamp = stamp_ns
        # imu samples before this stamp can never pair again.
        while self._imu and next(iter(self._imu)) < stamp_ns:
            self._imu.popitem(last=False)
        imu = self._imu.pop(stamp_ns, None)
        if imu is None and self.settings.imu_expected:
            self.notices.notice("imu_missing", f"no imu for the wheel_state {stamp_ns} ns: "
                                "answered without the accelerometer")
        acceleration, variance = imu if imu is not None else (math.nan, -1.0)
        has_accelerometer = math.isfinite(acceleration) and math.isfinite(variance) \
            and variance >= 0.0
        choice = self.settings.estimator
        source = FUSION if choice == "fusion" or (choice == "auto" and has_accelerometer) \
            else OBSERVER
        dt_s = interval_s(stamp_ns, self._last_stepped[source])
        self._last_stepped[source] = stamp_ns
        self.counts[source] += 1
        if source == OBSERVER:
            estimate = self.observer.step(sample.omega_rad_s, sample.brake_pressure_bar, dt_s)
            output = EstimationOutput(
                stamp_ns, estimate.theta_hat, estimate.vehicle_speed_hat_m_s,
                bool(estimate.valid), math.nan, 1.0, OBSERVER, bool(estimate.accepted))
        else:
            if not has_accelerometer:
                self.notices.notice("no_accelerometer", f"the imu of {stamp_ns} ns carries no "
                                    "accelerometer data: the fusion holds its estimate")
            estimate = self.fusion.step(sample.omega_rad_s, acceleration, variance, dt_s)
            output = EstimationOutput(
                stamp_ns, estimate.theta_hat, estimate.vehicle_speed_hat_m_s,
                bool(estimate.valid), estimate.vehicle_speed_std_m_s, estimate.slip_scale,
                FUSION, bool(estimate.accepted))
        if not output.accepted:
            self.notices.notice("rejected", f"rejected wheel_state at {stamp_ns} ns (omega "
                                f"{sample.omega_rad_s}, brake_pressure "
                                f"{sample.brake_pressure_bar}, acceleration {acceleration}): "
                                "held estimate published with valid = false")
        return output


def build_estimation_stage(values: dict) -> EstimationStage:
    """The estimator node's core from its parameter values (names as in estimator_node: the
    observer's, the fusion's, the vehicle's, ``estimator``, ``expected_imu_publishers`` and
    ``imu_wait_s``).  The node and the one-process loop of the benchmarks both build it here.

    Raises:
        ValueError: a bad value (the message names it).
    """
    settings = StageSettings(estimator=values["estimator"],
                             imu_expected=values["expected_imu_publishers"] > 0,
                             imu_wait_s=values["imu_wait_s"])
    fusion = None if settings.estimator == "observer" else build_speed_fusion(values)
    return EstimationStage(build_observer(values), fusion, settings)
