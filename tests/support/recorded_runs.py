"""A complete recording of the whole graph by run_stack.sh, for the tests that replay or
re-simulate a real run (tests/test_replay.py, tests/test_replay_sim_time.py).

Exactly-zero differences need every sample of the run in the bag: a lost wheel_state gives the
re-simulated nodes a gap the original nodes never saw.  The recorder does lose samples when the
machine is overloaded (seen: 23 consecutive steps of every topic at 183 steps/s, with its
"topics are short" warning); that is the recorder's business (tests/test_run_stack.py), so a
short recording is made again, at most three times.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from support.ros_harness import REPO, DomainLease, ros_env

RUN_STACK = REPO / "scripts" / "run_stack.sh"
#: Steps of the recorded run (dry, plant time_limit_s 0.5: samples 0 .. 500 ms).
RUN_STEPS = 501
#: The per-step topics every complete recording holds RUN_STEPS messages of.
PER_STEP_TOPICS = ("/clock", "/wheel_state", "/imu", "/road_estimate", "/speed_estimate",
                   "/slip_reference", "/brake_command")


def bag_counts(bag: Path) -> dict[str, int]:
    """{topic: message count} of a bag."""
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


def record_full_stack_run(folder: Path, scenario: str = "dry") -> Path:
    """The run folder of a complete run_stack.sh recording (``scenario``, 0.5 s of sim time,
    RUN_STEPS samples on every per-step topic), made on a domain of its own under ``folder``."""
    limits = folder / "limits.yaml"
    limits.write_text("plant:\n  ros__parameters:\n    time_limit_s: 0.5\n")
    short = []
    for attempt in range(3):
        run = folder / f"run{attempt}"
        lease = DomainLease.acquire()
        try:
            result = subprocess.run(
                [str(RUN_STACK), scenario, "--out", str(run), "--no-plots", "--ros-args-file",
                 str(limits)], capture_output=True, text=True, timeout=180,
                env=ros_env(lease.domain_id, folder / "ros_log"), stdin=subprocess.DEVNULL)
        finally:
            lease.release()
        assert result.returncode == 0, result.stdout + result.stderr
        assert json.loads((run / "summary.json").read_text())["steps"] == RUN_STEPS
        counts = bag_counts(run / "bag")
        if all(counts.get(topic) == RUN_STEPS for topic in PER_STEP_TOPICS):
            return run
        short.append(counts)
    pytest.fail(f"three recordings of {RUN_STEPS} steps were all short: {short}")
