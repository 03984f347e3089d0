"""Sim-time windows of a node's counters: when its next ``/diagnostics`` message is due and what
grew since the last one.

Pure Python (no rclpy): the node shells feed it the stamp of each output they publish and their
counters; :mod:`abs_graph.diagnostics` turns a report into a DiagnosticArray.  Only stamps (sim
time) and counters go in, so a recorded run's diagnostics repeat bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

from abs_graph.timebase import interval_s


@dataclass(frozen=True)
class WindowReport:
    """What one closed window saw.

    Attributes:
        stamp_ns: the stamp that closed it (the message's stamp), integer ns.
        span_s: sim time from the window's first stamp to ``stamp_ns``, s (0 for a window that
            closed at its first stamp).
        grown: the warning counters that grew in the window, in the order they were declared.
        deltas: growth of every numeric value in the window (name -> increase).
        values: the node's values at ``stamp_ns``.
    """

    stamp_ns: int
    span_s: float
    grown: tuple[str, ...]
    deltas: Mapping[str, float]
    values: Mapping[str, object]

    def rate_hz(self, name: str) -> float:
        """Growth of ``name`` per second of sim time in the window (0 for an empty span)."""
        return self.deltas[name] / self.span_s if self.span_s > 0 else 0.0


class DiagnosticWindow:
    """Windows of ``period_s`` sim time over a node's counters.

    Args:
        period_s: sim time a window lasts, s (> 0).
        warn_counters: counters whose growth in a window makes its report a warning.

    Call :meth:`observe` with every output's stamp; it returns a report once the window has
    lasted ``period_s`` (and starts the next one there).  A stamp going backwards (a looped
    replay) starts a new window without a report.  :meth:`close` reports at once (the end of
    a run).
    """

    def __init__(self, period_s: float, warn_counters: Sequence[str]):
        self.warn_counters = tuple(warn_counters)
        self.period_s = period_s
        self._start: tuple[int, dict] | None = None  # first stamp ns, values then

    @property
    def period_s(self) -> float:
        """Window length, s; a change takes effect for the window under way."""
        return self._period_ns * 1e-9

    @period_s.setter
    def period_s(self, value: float) -> None:
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"diagnostics period must be > 0 s, got {value}")
        self._period_ns = round(value * 1e9)

    def observe(self, stamp_ns: int,
                values: Callable[[], Mapping[str, object]]) -> WindowReport | None:
        """A published output stamped ``stamp_ns``; ``values()`` returns the node's counters
        after it and is called only when a window starts or closes (once per window, not per
        sample).
        """
        if self._start is None or stamp_ns < self._start[0]:
            self._start = (stamp_ns, dict(values()))
            return None
        if stamp_ns - self._start[0] >= self._period_ns:
            return self.close(stamp_ns, values())
        return None

    def close(self, stamp_ns: int, values: Mapping[str, object]) -> WindowReport:
        """Report the window under way at ``stamp_ns`` and start the next one there."""
        start_stamp, start_values = self._start or (stamp_ns, dict(values))
        deltas = {name: value - start_values.get(name, 0) for name, value in values.items()
                  if _numeric(value)}
        grown = tuple(name for name in self.warn_counters if deltas.get(name, 0) > 0)
        self._start = (stamp_ns, dict(values))
        return WindowReport(stamp_ns, interval_s(stamp_ns, start_stamp), grown, deltas,
                            dict(values))


def _numeric(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)
