"""abs_stack.ring, the benchmark's transport baseline: it runs typed and raw, and ends cleanly."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from support.realtime_permission import fifo_permitted, without_realtime_permission
from support.ros_harness import REPO

pytestmark = pytest.mark.graph


@pytest.mark.parametrize("options, style", [((), "typed messages"), (("--raw",), "raw bytes")])
def test_ring_reports_laps_per_s_and_leaves_no_relay(ros_graph, options, style):
    result = subprocess.run(
        [sys.executable, "-m", "abs_stack.ring", "--hops", "4", "--laps", "200",
         "--cpu-wakeup-latency-us", "off", *options],
        cwd=REPO / "scripts", env=ros_graph.env(), capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    # Every process of the ring under run_stack's SCHED_FIFO where permitted (the relays read
    # back one by one), else the reason.
    scheduling = ("nodes at SCHED_FIFO 10" if fifo_permitted() else
                  "ring_0, ring_1, ring_2, ring_3 not at SCHED_FIFO 10")
    match = re.search(rf"ring of 4 processes \({style}\): ([0-9]+) laps/s "
                      rf"\(no CPU wake-up latency request; {scheduling}", result.stdout)
    assert match and int(match.group(1)) > 0, result.stdout
    # The relays are its children: none may outlive it.
    leftover = subprocess.run(["pgrep", "-f", "abs_stack.ring --hops 4 --relay .*"],
                              capture_output=True, text=True)
    assert leftover.stdout.strip() == "", leftover.stdout


def test_ring_without_realtime_permission_runs_and_says_so(ros_graph):
    result = subprocess.run(
        [sys.executable, "-m", "abs_stack.ring", "--hops", "4", "--laps", "200"],
        cwd=REPO / "scripts", env=ros_graph.env(), capture_output=True, text=True, timeout=120,
        preexec_fn=without_realtime_permission)
    assert result.returncode == 0, result.stderr
    assert re.search(r"[0-9]+ laps/s \(.*; ring_0, ring_1, ring_2, ring_3 not at SCHED_FIFO 10 "
                     r"\(needs root, CAP_SYS_NICE", result.stdout), result.stdout


def test_ring_refuses_a_bad_latency_request(ros_graph):
    result = subprocess.run([sys.executable, "-m", "abs_stack.ring", "--cpu-wakeup-latency-us",
                             "soon"], cwd=REPO / "scripts", env=ros_graph.env(),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "whole number" in result.stderr


def test_ring_refuses_a_bad_realtime_priority(ros_graph):
    result = subprocess.run([sys.executable, "-m", "abs_stack.ring", "--realtime-priority",
                             "100"], cwd=REPO / "scripts", env=ros_graph.env(),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "outside [1, 99]" in result.stderr
