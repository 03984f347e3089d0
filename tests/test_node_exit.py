"""A node that ends on run_status does not take its last messages with it (abs_graph.spin).

The graph nodes exit as soon as the plant's run_status arrives, which can be before a lagging
reliable subscriber (the recorder) has acknowledged the node's last message; a CI run lost the
last slip_reference and brake_command of a bag that way.  ``run_node`` therefore waits, bounded by
``ACK_TIMEOUT_S``, for every subscriber's acknowledgement before destroying the node.  The
lagging subscriber here is the echo helper, frozen with SIGSTOP."""

from __future__ import annotations

import os
import signal
import time

import pytest

from support.ros_harness import HELPERS, REPO

pytestmark = pytest.mark.graph

ESTIMATOR = ("abs_estimator", "estimator_node")
CONFIG = REPO / "abs_estimator" / "config" / "estimator.yaml"
RUN_ENDED_LOG = "run ended"
PERIOD_NS = 1_000_000


class FrozenSubscriberGraph:
    """An estimator whose road_estimate has a second, reliable subscriber (the echo helper) that
    is frozen after the first estimate went through it; then one more estimate and run_status."""

    def __init__(self, graph):
        from abs_msgs.msg import RoadEstimate, RunStatus, WheelState
        self.graph = graph
        self.estimator = graph.start(ESTIMATOR, ["--ros-args", "--params-file", str(CONFIG)])
        self.echo = graph.start(HELPERS / "echo_node.py")
        self.wheel_type = WheelState
        self.wheel_pub = graph.publisher(WheelState, "wheel_state")
        self.status_pub = graph.publisher(RunStatus, "run_status")
        self.status = RunStatus(steps=2, reason=RunStatus.REASON_STOPPED, detail="stopped")
        direct_sub, self.direct = graph.collect(RoadEstimate, "road_estimate")
        echo_sub, self.echoed = graph.collect(RoadEstimate, "road_estimate_echo")
        # The echo waits (blocking) for a reader of each echo topic it republishes on.
        self.unread = [graph.collect(WheelState, "wheel_state_echo"),
                       graph.collect(RunStatus, "run_status_echo")]
        graph.wait_for_subscribers(self.wheel_pub, 2, timeout=30.0)  # estimator and echo
        graph.wait_for_subscribers(self.status_pub, 2, timeout=30.0)  # estimator and echo
        graph.wait_for_publishers(direct_sub, 1, timeout=30.0)
        graph.wait_for_publishers(echo_sub, 1, timeout=30.0)
        # Matching is not symmetric at first (a reader may drop the first samples of a writer it
        # has not matched yet, although the writer has matched it): send until an estimate has
        # come back directly and through the echo.
        deadline = time.monotonic() + 30.0
        self.sent = 0
        while not (self.direct and self.echoed):
            assert time.monotonic() < deadline, "no road_estimate came through the echo in 30 s"
            self.publish_wheel_state()
            for _ in range(50):
                graph.spin_once(0.02)
        os.killpg(self.echo.pid, signal.SIGSTOP)
        before = len(self.direct)
        self.publish_wheel_state()
        graph.spin_until(lambda: len(self.direct) > before, timeout=10.0,
                         what="the road_estimate sent while the echo is frozen")

    def publish_wheel_state(self) -> None:
        """One wheel_state, stamped with the next period."""
        from abs_graph import stamps
        msg = self.wheel_type()
        msg.header.stamp = stamps.ns_to_stamp(self.sent * PERIOD_NS)
        msg.omega, msg.brake_pressure, msg.vehicle_speed = 30.0, 10.0, -1.0
        self.wheel_pub.publish(msg)
        self.sent += 1

    def end_run(self) -> float:
        """Publish run_status; wall time (monotonic) at which the estimator logged it."""
        self.estimator.expected_exit = True
        self.status_pub.publish(self.status)
        self.graph.spin_until(lambda: RUN_ENDED_LOG in self.estimator.stderr(), timeout=10.0,
                              what="the estimator's run-ended log line")
        return time.monotonic()

    def thaw(self) -> None:
        os.killpg(self.echo.pid, signal.SIGCONT)


def test_a_node_ending_on_run_status_waits_for_a_lagging_subscriber(ros_graph):
    from abs_graph.spin import ACK_TIMEOUT_S
    graph = FrozenSubscriberGraph(ros_graph)
    try:
        graph.end_run()
        time.sleep(ACK_TIMEOUT_S / 2)
        assert graph.estimator.alive(), "the estimator exited with an unacknowledged estimate"
    finally:
        graph.thaw()
    assert graph.estimator.wait(ACK_TIMEOUT_S + 5.0) == 0
    # Not asserted: that the thawed echo then republishes that estimate.  Once in a fresh-clone
    # CI run it did not within 10 s: a process frozen whole (its DDS threads too) handles the
    # sample only after the writer is gone, and a reader may drop samples of a writer that left
    # before they were handed on (our reading of it, not confirmed in Fast DDS's code).  The
    # recorder's DDS threads never freeze; that its bag is complete is checked end to end
    # (test_run_stack.py, test_bench_one_process.py: per-topic counts equal the steps).


def test_the_wait_for_a_subscriber_that_never_answers_is_bounded(ros_graph):
    from abs_graph.spin import ACK_TIMEOUT_S
    graph = FrozenSubscriberGraph(ros_graph)
    try:
        logged_at = graph.end_run()
        assert graph.estimator.wait(ACK_TIMEOUT_S + 5.0) == 0
        waited_s = time.monotonic() - logged_at
    finally:
        graph.thaw()
    assert ACK_TIMEOUT_S * 0.8 < waited_s < ACK_TIMEOUT_S + 3.0, waited_s


STUCK_TEARDOWN = """
import ctypes
import sys
from rclpy.node import Node
from rclpy.task import Future
from abs_graph import spin

spin.TEARDOWN_TIMEOUT_S = 1.0
if sys.argv[2] == "no_timer":
    def no_timer(self):
        raise OSError("no timer_create here")
    spin.ExitTimer.arm = no_timer


class StuckNode(Node):
    def __init__(self):
        super().__init__("stuck")
        self.done = Future()
        self.done.set_result(int(sys.argv[1]))

    def destroy_node(self):
        # The hang seen in rclpy's destroy_when_not_in_use: it never returns and holds the GIL
        # (a PyDLL call keeps it), so no Python code can end the process.
        ctypes.PyDLL(None).sleep(3600)


sys.exit(spin.run_node(StuckNode))
"""


def run_stuck_teardown(ros_graph, run_exit_code: int, timer: str):
    import subprocess
    import sys
    started = time.monotonic()
    result = subprocess.run([sys.executable, "-c", STUCK_TEARDOWN, str(run_exit_code), timer],
                            env=ros_graph.env(), capture_output=True, text=True, timeout=60)
    return result, time.monotonic() - started


@pytest.mark.parametrize("run_exit_code", [0, 3])
def test_a_teardown_that_never_returns_ends_the_process_with_the_runs_exit_code(
        ros_graph, run_exit_code):
    """destroy_node once hung after a finished run: the traceback is dumped and the process
    ends with the code the run had (a good run stays good)."""
    from abs_graph.spin import DUMP_TO_EXIT_S
    result, elapsed_s = run_stuck_teardown(ros_graph, run_exit_code, "timer")
    assert result.returncode == run_exit_code, result.stderr
    assert "Timeout" in result.stderr and "destroy_node" in result.stderr, result.stderr
    # 1 s of watchdog, the dump-to-exit delay, and the interpreter's start-up
    assert 1.0 + DUMP_TO_EXIT_S < elapsed_s < 15.0, elapsed_s


def test_without_a_posix_timer_a_hung_teardown_still_ends_with_code_1(ros_graph):
    result, elapsed_s = run_stuck_teardown(ros_graph, 0, "no_timer")
    assert result.returncode == 1, result.stderr
    assert "no timer_create here" in result.stderr and "destroy_node" in result.stderr, \
        result.stderr
    assert elapsed_s < 15.0, elapsed_s
