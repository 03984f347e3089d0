"""The progress of a run: the recorder's file and run_stack's one line per wall second."""

from __future__ import annotations

import io
import json

import pytest

from abs_stack.progress import ProgressPrinter, write_progress

pytestmark = pytest.mark.unit


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_write_progress_replaces_the_file_whole(tmp_path):
    path = tmp_path / "progress.json"
    write_progress(path, 1.5, 20.25, 30.5, 1500)
    write_progress(path, 2.0, 18.0, 40.0, 2000)
    assert json.loads(path.read_text()) == {"sim_time_s": 2.0, "vehicle_speed_m_s": 18.0,
                                            "distance_m": 40.0, "steps": 2000}
    assert [p.name for p in tmp_path.iterdir()] == ["progress.json"]


def test_one_line_per_period_with_the_steps_per_wall_second(tmp_path):
    path, stream, clock = tmp_path / "progress.json", io.StringIO(), FakeClock()
    printer = ProgressPrinter(path, stream, period_s=1.0, clock=clock)
    printer()                                   # not due yet
    clock.now += 1.0
    printer()                                   # due, but the recorder wrote nothing yet
    assert stream.getvalue() == ""
    write_progress(path, 1.0, 25.0, 29.0, 1000)
    clock.now += 1.0
    printer()
    write_progress(path, 2.2, 17.5, 55.0, 2200)
    clock.now += 0.5
    printer()                                   # half a second later: nothing
    clock.now += 0.5
    printer()
    lines = stream.getvalue().splitlines()
    assert lines == ["run: t = 1.00 s, v = 25.0 m/s, x = 29.0 m, 1000 steps",
                     "run: t = 2.20 s, v = 17.5 m/s, x = 55.0 m, 2200 steps, 1200 steps/s"]


def test_a_half_written_or_foreign_file_prints_nothing(tmp_path):
    path, stream, clock = tmp_path / "progress.json", io.StringIO(), FakeClock()
    printer = ProgressPrinter(path, stream, clock=clock)
    for text in ('{"sim_time_s": 1.0, ', '{"steps": 3}', '[1, 2]'):
        path.write_text(text)
        clock.now += 2.0
        printer()
    assert stream.getvalue() == ""
