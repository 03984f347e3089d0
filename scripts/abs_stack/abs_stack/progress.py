"""Progress of a run while it goes on: the recorder writes what the graph's messages say, run_stack
prints it once per wall second on a terminal.

The figures come from the graph's own ground truth (the recorder sees every ``plant_state``), not
from logs: the recorder rewrites a small JSON file (:func:`write_progress`, atomically) and
:class:`ProgressPrinter` reads it.  No rclpy here.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import TextIO


def write_progress(path: Path, sim_time_s: float, vehicle_speed_m_s: float, distance_m: float,
                   steps: int) -> None:
    """Replace ``path`` with the run's latest state: sim time s, true speed m/s, travelled
    distance m and the steps recorded so far (a reader never sees a half-written file).
    """
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps({"sim_time_s": sim_time_s, "vehicle_speed_m_s": vehicle_speed_m_s,
                                   "distance_m": distance_m, "steps": steps}))
    os.replace(partial, path)


class ProgressPrinter:
    """Prints one status line per ``period_s`` of wall time from the progress file.

    Args:
        path: the file the recorder writes (:func:`write_progress`).
        stream: where the lines go (a terminal).
        period_s: wall time between lines, s.
        clock: monotonic wall clock, s.
    """

    def __init__(self, path: Path, stream: TextIO, period_s: float = 1.0, clock=time.monotonic):
        self.path = Path(path)
        self.stream = stream
        self.period_s = period_s
        self.clock = clock
        self._due_s = clock() + period_s
        self._last: tuple[float, int] | None = None  # wall s, steps at the previous line

    def __call__(self) -> None:
        """Print a line if one is due and the file has news; cheap otherwise."""
        now = self.clock()
        if now < self._due_s:
            return
        self._due_s = now + self.period_s
        try:
            state = json.loads(self.path.read_text())
            steps = int(state["steps"])
            sim_time_s, speed, distance = (float(state[key]) for key in (
                "sim_time_s", "vehicle_speed_m_s", "distance_m"))
        except (OSError, ValueError, KeyError, TypeError):
            return  # the recorder has not written one yet (or it is not the recorder's)
        rate = ""
        if self._last is not None and now > self._last[0]:
            rate = f", {(steps - self._last[1]) / (now - self._last[0]):.0f} steps/s"
        self._last = (now, steps)
        print(f"run: t = {sim_time_s:.2f} s, v = {speed:.1f} m/s, x = {distance:.1f} m, "
              f"{steps} steps{rate}", file=self.stream, flush=True)
