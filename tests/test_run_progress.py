"""run_stack's status line: one per wall second on a terminal, from the recorder's view of the
graph's ground truth; nothing extra when the output is not a terminal."""

from __future__ import annotations

import os
import pty
import re
import select
import subprocess
import time

import pytest

from support.ros_harness import REPO

pytestmark = pytest.mark.graph

RUN_STACK = REPO / "scripts" / "run_stack.sh"
STATUS = re.compile(r"^run: t = (\d+\.\d\d) s, v = (\d+\.\d) m/s, x = (\d+\.\d) m, (\d+) steps"
                    r"(, \d+ steps/s)?\r?$")


def run_on_a_terminal(args: list[str], timeout_s: float = 240.0) -> tuple[int, str]:
    """Run with stdout (and stderr) on a pseudo-terminal; exit code and everything printed."""
    controller, terminal = pty.openpty()
    process = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=terminal, stderr=terminal,
                               start_new_session=True)
    os.close(terminal)
    output = b""
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([controller], [], [], 0.5)
            if ready:
                try:
                    chunk = os.read(controller, 65536)
                except OSError:  # the terminal closed: every writer has exited
                    break
                if not chunk:
                    break
                output += chunk
            elif process.poll() is not None:
                break
        code = process.wait(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        if process.poll() is None:
            os.killpg(process.pid, 9)
            process.wait()
        os.close(controller)
    return code, output.decode(errors="replace")


def test_a_terminal_gets_a_status_line_per_second_from_the_ground_truth(ros_domain, tmp_path):
    # ice: about 20 s of sim time, long enough for several lines at any graph speed.
    code, output = run_on_a_terminal([str(RUN_STACK), "ice", "--out", str(tmp_path / "run"),
                                      "--no-plots"])
    assert code == 0, output
    lines = [m for m in (STATUS.match(line) for line in output.splitlines()) if m]
    assert len(lines) >= 3, output
    times = [float(m.group(1)) for m in lines]
    speeds = [float(m.group(2)) for m in lines]
    distances = [float(m.group(3)) for m in lines]
    assert times == sorted(times) and distances == sorted(distances)
    assert speeds == sorted(speeds, reverse=True) and 0.0 < speeds[-1] < 33.4
    assert all(m.group(5) for m in lines[1:])  # steps/s from the second line on
    assert "ice: stopped in" in output  # the final summary line stays


def test_a_pipe_gets_only_the_summary(ros_domain, tmp_path):
    result = subprocess.run([str(RUN_STACK), "wet", "--out", str(tmp_path / "run"), "--no-plots"],
                            capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stderr
    assert not any(STATUS.match(line) for line in result.stdout.splitlines())
    assert result.stdout.splitlines()[0].startswith("wet: stopped in")
