"""abs_stack.realtime: the SCHED_FIFO request of run_stack's nodes and the ring, its argument,
and what a process gets when it may not have it."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import pytest

from abs_stack.realtime import (DEFAULT_PRIORITY, describe, fifo_in_child, parse_priority,
                                policy_of, priority_argument, recorder_priority, request_fifo)
from support.realtime_permission import fifo_permitted, without_realtime_permission


@pytest.mark.unit
@pytest.mark.parametrize("text, value", [("off", None), (" OFF ", None), ("1", 1), ("10", 10),
                                         ("99", 99)])
def test_priority_values(text, value):
    assert parse_priority(text) == value


@pytest.mark.unit
@pytest.mark.parametrize("text, message", [("0", "outside [1, 99]"), ("100", "outside [1, 99]"),
                                           ("-3", "outside"), ("ten", "neither"), ("", "neither")])
def test_bad_priorities_are_refused_naming_the_range(text, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_priority(text)
    with pytest.raises(argparse.ArgumentTypeError, match="outside|neither"):
        priority_argument(text)


@pytest.mark.unit
@pytest.mark.parametrize("nodes, recorder", [(10, 9), (99, 98), (2, 1), (1, None), (None, None)])
def test_the_recorder_runs_one_below_the_nodes(nodes, recorder):
    assert recorder_priority(nodes) == recorder


@pytest.mark.graph
def test_a_child_started_with_the_request_runs_under_sched_fifo_where_permitted():
    expected = f"SCHED_FIFO {DEFAULT_PRIORITY}" if fifo_permitted() else "SCHED_OTHER"
    with subprocess.Popen(["sleep", "10"], preexec_fn=fifo_in_child(DEFAULT_PRIORITY)) as child:
        try:
            assert policy_of(child.pid) == expected
        finally:
            child.kill()
    # Nothing asked: no preexec_fn, and the child keeps the normal policy.
    assert fifo_in_child(None) is None
    with subprocess.Popen(["sleep", "10"]) as child:
        try:
            assert policy_of(child.pid) == "SCHED_OTHER"
        finally:
            child.kill()


@pytest.mark.graph
def test_without_permission_the_request_says_why_and_the_process_keeps_its_policy():
    code = ("from abs_stack.realtime import request_fifo, policy_of; "
            "print(repr(request_fifo(10)), policy_of())")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            preexec_fn=without_realtime_permission, check=True)
    assert result.stdout.split(maxsplit=2) == ["'Operation", "not", "permitted' SCHED_OTHER\n"]
    assert request_fifo(None) == ""


@pytest.mark.graph
def test_a_process_that_is_gone_has_no_policy():
    child = subprocess.Popen(["true"])
    child.wait()
    assert policy_of(child.pid) == ""


@pytest.mark.unit
def test_descriptions_name_the_nodes_that_missed_it():
    fifo = f"SCHED_FIFO {DEFAULT_PRIORITY}"
    assert describe(DEFAULT_PRIORITY, {"plant": fifo, "mapping": fifo}) == f"nodes at {fifo}"
    missed = describe(DEFAULT_PRIORITY, {"plant": fifo, "mapping": "SCHED_OTHER",
                                         "estimator": ""})
    assert missed.startswith(f"estimator, mapping not at {fifo}") and "CAP_SYS_NICE" in missed
    assert "normal scheduling policy" in describe(None, {"plant": "SCHED_OTHER"})


@pytest.mark.graph
@pytest.mark.parametrize("permitted", [True, False])
def test_a_node_process_leaves_sched_fifo_on_every_thread_before_its_teardown(permitted):
    """abs_graph.spin.leave_real_time: the main thread and the threads it started (which
    inherited the policy, as the DDS threads of a node do) all end at SCHED_OTHER; a process
    that never had SCHED_FIFO has nothing to move."""
    code = """if True:
        import json, os, threading
        from abs_graph.spin import leave_real_time
        release = threading.Event()
        threads = [threading.Thread(target=release.wait) for _ in range(3)]
        for thread in threads:
            thread.start()
        tasks = [int(t) for t in os.listdir("/proc/self/task")]
        before = [os.sched_getscheduler(t) for t in tasks]
        moved = leave_real_time()
        after = [os.sched_getscheduler(t) for t in tasks]
        release.set()
        print(json.dumps({"before": before, "moved": moved, "after": after}))
    """
    under_fifo = permitted and fifo_permitted()
    preexec = fifo_in_child(DEFAULT_PRIORITY) if under_fifo else without_realtime_permission
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            preexec_fn=preexec, check=True)
    seen = json.loads(result.stdout)
    assert len(seen["before"]) >= 4
    assert set(seen["before"]) == {os.SCHED_FIFO if under_fifo else os.SCHED_OTHER}
    assert seen["moved"] == (len(seen["before"]) if under_fifo else 0)
    assert set(seen["after"]) == {os.SCHED_OTHER}
