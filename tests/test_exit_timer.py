"""abs_graph.exit_timer: a process exit at a deadline that needs no GIL."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from abs_graph.exit_timer import ExitTimer

pytestmark = pytest.mark.unit

HOLD_THE_GIL = "import ctypes; ctypes.PyDLL(None).sleep(3600)"


def run_python(code: str) -> tuple[subprocess.CompletedProcess, float]:
    started = time.monotonic()
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=60)
    return result, time.monotonic() - started


@pytest.mark.parametrize("exit_code", [0, 1, 7, 255])
def test_an_armed_timer_ends_a_process_that_holds_the_gil_with_its_code(exit_code):
    result, elapsed_s = run_python(
        "from abs_graph.exit_timer import ExitTimer\n"
        f"ExitTimer(0.3, {exit_code}).arm()\n" + HOLD_THE_GIL)
    assert result.returncode == exit_code, result.stderr
    assert 0.3 <= elapsed_s < 10.0, elapsed_s


def test_a_cancelled_timer_leaves_the_process_alone():
    result, elapsed_s = run_python(
        "import time\n"
        "from abs_graph.exit_timer import ExitTimer\n"
        "timer = ExitTimer(0.2, 9)\n"
        "timer.arm()\n"
        "timer.cancel()\n"
        "time.sleep(0.5)\n"
        "print('alive')\n")
    assert result.returncode == 0, result.stderr
    assert result.stdout == "alive\n"
    assert elapsed_s >= 0.5


@pytest.mark.parametrize("delay_s, exit_code", [(0.0, 0), (-1.0, 0), (float("nan"), 0),
                                                 (float("inf"), 0), (1.0, -1), (1.0, 256)])
def test_a_bad_delay_or_exit_code_is_refused(delay_s, exit_code):
    with pytest.raises(ValueError):
        ExitTimer(delay_s, exit_code)
