"""Replay and re-simulation of recorded bags (scripts/replay.sh, the abs_stack.replay package).

Replay: every message of the chosen topics arrives with its recorded stamp, in order; --rate
scales the wall duration; --start-offset drops the first seconds; --loop makes the stamps go
back, and an estimator fed by the loop answers the repeated stamps with the values of the first
pass (its state reset); bad bag paths and bad options exit 2 naming the problem.
Re-simulation: on a run of the full stack (run_stack.sh) every difference is exactly 0; a changed
parameter shows up as a difference; a killed, failing or silent node makes it exit non-zero
naming the node; Ctrl-C stops every node it started.

Bags are written here with rosbags the way the recorder writes them (log time = header stamp),
from a short open-loop braking simulated with the plant core, or recorded by run_stack.sh.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

from support.recorded_runs import RUN_STEPS, bag_counts, record_full_stack_run
from support.ros_harness import REPO

REPLAY = REPO / "scripts" / "replay.sh"
ESTIMATOR = ("abs_estimator", "estimator_node")
ESTIMATOR_YAML = REPO / "abs_estimator" / "config" / "estimator.yaml"
PERIOD_NS = 1_000_000
ANSWER_TOPICS = ("/road_estimate", "/slip_reference", "/brake_command")
#: What a re-simulation report compares: the fed wheel_state and every per-step output.
COMPARED_TOPICS = ("/wheel_state", "/road_estimate", "/speed_estimate", "/slip_reference",
                   "/brake_command")


# --- bags ----------------------------------------------------------------------------------------
def write_bag(path: Path, topics: dict) -> Path:
    """A rosbag2 MCAP bag at ``path`` from {topic: (msgtype, [(stamp_ns, message)])}, each
    message written at log time = its stamp, in stamp order across topics."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from abs_stack.bag_types import graph_typestore
    store = graph_typestore()
    rows = []
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic, (msgtype, messages) in topics.items():
            connection = writer.add_connection(topic, msgtype, typestore=store)
            rows += [(stamp_ns, index, connection, store.serialize_cdr(message, msgtype))
                     for index, (stamp_ns, message) in enumerate(messages)]
        for stamp_ns, _, connection, data in sorted(rows, key=lambda row: row[:2]):
            writer.write(connection, stamp_ns, data)
    return path


def header(stamp_ns: int):
    from abs_stack.bag_types import graph_typestore
    types = graph_typestore().types
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id="")


def wheel_state_bag(path: Path, rows) -> Path:
    """wheel_state and /clock from rows of (stamp_ns, omega rad/s, pressure bar, speed m/s)."""
    from abs_stack.bag_types import graph_typestore
    types = graph_typestore().types
    wheel = [(s, types["abs_msgs/msg/WheelState"](header=header(s), omega=w, brake_pressure=p,
                                                   vehicle_speed=v)) for s, w, p, v in rows]
    clock = [(s, types["rosgraph_msgs/msg/Clock"](clock=header(s).stamp)) for s, *_ in rows]
    return write_bag(path, {"/clock": ("rosgraph_msgs/msg/Clock", clock),
                            "/wheel_state": ("abs_msgs/msg/WheelState", wheel)})


def braking_rows(duration_s: float):
    """(stamp_ns, measured omega, pressure, measured speed) of an open-loop stop on dry at
    1000 bar/s: the pressure ramps, the wheel slips and the estimator adapts theta_hat."""
    from abs_plant.oracle import constant_pressure_rate
    from abs_plant.road import load_scenario
    from abs_plant.simulation import simulate
    run = simulate(load_scenario("dry"), constant_pressure_rate(1000.0), time_limit_s=duration_s)
    return [(k * PERIOD_NS, float(w), float(p), float(v)) for k, (w, p, v) in enumerate(zip(
        run.measured_omega_rad_s, run.brake_pressure_bar, run.measured_vehicle_speed_m_s))]


def stamp_ns(message) -> int:
    from abs_graph import stamps
    return stamps.stamp_to_ns(message.header.stamp if hasattr(message, "header")
                                 else message.clock)


# --- running replay.sh ---------------------------------------------------------------------------
def start_replay(graph, *args):
    process = graph.start(REPLAY, [str(arg) for arg in args], name="replay")
    process.expected_exit = True
    return process


def wait_for_exit(graph, process, timeout: float = 60.0) -> int:
    """Spin the probe (its subscriptions keep taking messages) until the process has exited."""
    graph.spin_until(lambda: process.returncode is not None, timeout,
                     lambda: f"{process.describe()} to exit\n{process.logs()}")
    return process.returncode


def run_replay_cli(*args, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """replay.sh for a failure before anything is published (no graph needed)."""
    return subprocess.run([str(REPLAY), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)


def collect_with_arrival(graph, msg_type, topic: str) -> list:
    """(wall arrival s, message) of every message on ``topic`` (keep-all, like the recorder)."""
    from abs_graph.qos import recorder_qos
    received = []
    graph.node.create_subscription(msg_type, topic,
                                   lambda m: received.append((time.monotonic(), m)),
                                   recorder_qos())
    return received


# --- replay --------------------------------------------------------------------------------------
@pytest.mark.graph
def test_replay_publishes_every_message_of_the_chosen_topics_with_its_stamp_in_order(
        ros_graph, tmp_path):
    from abs_graph.qos import recorder_qos
    from abs_msgs.msg import BrakeCommand, WheelState
    from rosgraph_msgs.msg import Clock
    rows = braking_rows(0.3)
    bag = wheel_state_bag(tmp_path / "bag", rows)
    _, wheel = ros_graph.collect(WheelState, "wheel_state", recorder_qos())
    _, clock = ros_graph.collect(Clock, "/clock", recorder_qos())
    _, commands = ros_graph.collect(BrakeCommand, "brake_command", recorder_qos())
    replay = start_replay(ros_graph, bag, "--topics", "wheel_state", "/clock",
                          "--wait-for-subscribers", "1")
    assert wait_for_exit(ros_graph, replay) == 0
    ros_graph.spin_until(lambda: len(wheel) >= len(rows) and len(clock) >= len(rows), 10.0,
                         lambda: f"{len(rows)} messages (have {len(wheel)}, {len(clock)})")
    assert [(stamp_ns(m), m.omega, m.brake_pressure, m.vehicle_speed) for m in wheel] == rows
    assert [stamp_ns(m) for m in clock] == [row[0] for row in rows]
    assert commands == []
    assert f"published {2 * len(rows)} messages" in replay.stdout()


@pytest.mark.graph
def test_rate_scales_the_wall_duration(ros_graph, tmp_path):
    from abs_msgs.msg import WheelState
    rows = braking_rows(0.3)  # 0.3 s of sim time
    bag = wheel_state_bag(tmp_path / "bag", rows)
    received = collect_with_arrival(ros_graph, WheelState, "wheel_state")
    spans = {}
    for rate in (0.5, 4.0):
        received.clear()
        replay = start_replay(ros_graph, bag, "--rate", rate, "--topics", "wheel_state",
                              "--wait-for-subscribers", "1")
        assert wait_for_exit(ros_graph, replay) == 0
        ros_graph.spin_until(lambda: len(received) >= len(rows), 10.0, "every wheel_state")
        assert [stamp_ns(m) for _, m in received] == [row[0] for row in rows]
        spans[rate] = received[-1][0] - received[0][0]
    assert spans[0.5] >= 0.5  # 0.6 s ideally
    assert spans[4.0] < 0.3  # 0.075 s ideally


@pytest.mark.graph
def test_start_offset_drops_the_earlier_messages(ros_graph, tmp_path):
    from abs_graph.qos import recorder_qos
    from abs_msgs.msg import WheelState
    rows = braking_rows(0.3)
    bag = wheel_state_bag(tmp_path / "bag", rows)
    _, wheel = ros_graph.collect(WheelState, "wheel_state", recorder_qos())
    replay = start_replay(ros_graph, bag, "--start-offset", "0.1", "--topics", "wheel_state",
                          "--wait-for-subscribers", "1")
    assert wait_for_exit(ros_graph, replay) == 0
    expected = [row for row in rows if row[0] >= 100_000_000]
    ros_graph.spin_until(lambda: len(wheel) >= len(expected), 10.0, "the later wheel_state")
    assert [(stamp_ns(m), m.omega, m.brake_pressure, m.vehicle_speed) for m in wheel] == expected
    assert len(expected) == 201


@pytest.mark.graph
def test_loop_goes_back_in_time_and_the_estimator_answers_the_repeat_exactly_as_the_first_pass(
        ros_graph, tmp_path):
    from abs_graph.qos import recorder_qos
    from abs_msgs.msg import RoadEstimate
    rows = braking_rows(0.2)
    bag = wheel_state_bag(tmp_path / "bag", rows)
    _, estimates = ros_graph.collect(RoadEstimate, "road_estimate", recorder_qos())
    estimator = ros_graph.start(ESTIMATOR, ["--ros-args", "--params-file", ESTIMATOR_YAML,
                                            "-p", "expected_subscribers:=1"])
    ros_graph.wait_for_endpoint("wheel_state", "estimator", timeout=30.0)
    replay = start_replay(ros_graph, bag, "--loop", "--rate", "0.5", "--topics", "wheel_state",
                          "--wait-for-subscribers", "1")
    passes = 2
    ros_graph.spin_until(lambda: len(estimates) > passes * len(rows), 60.0,
                         lambda: f"{passes} passes of estimates (have {len(estimates)})")
    assert ros_graph.stop(replay) == 0  # Ctrl-C ends a looped replay normally
    answers = [(stamp_ns(m), m.theta_hat, m.vehicle_speed_hat, m.valid) for m in estimates]
    first, second = answers[:len(rows)], answers[len(rows):2 * len(rows)]
    assert [a[0] for a in first] == [a[0] for a in second] == [row[0] for row in rows]
    assert second == first
    # Not vacuous: the observer's state moves during a pass, so without the reset the second
    # pass would start from the end of the first.
    theta = [a[1] for a in first]
    assert max(theta) - min(theta) > 0.1
    assert answers[2 * len(rows)] == first[0]
    ros_graph.stop(estimator)
    assert "observer reset" in estimator.stdout() + estimator.stderr()


def bag_with_its_mcap_cut_in_half(tmp_path: Path) -> Path:
    bag = wheel_state_bag(tmp_path / "bag", braking_rows(0.05))
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) // 2])
    return bag


def directory_without_metadata(tmp_path: Path) -> Path:
    bag = wheel_state_bag(tmp_path / "bag", braking_rows(0.05))
    (bag / "metadata.yaml").unlink()
    return bag


def text_file(tmp_path: Path) -> Path:
    path = tmp_path / "notes.txt"
    path.write_text("not a bag\n")
    return path


@pytest.mark.graph
@pytest.mark.parametrize("make_path, reason", [
    (lambda tmp: tmp / "no_such_bag", "no such file or directory"),
    (directory_without_metadata, "without metadata.yaml"),
    (bag_with_its_mcap_cut_in_half, "not a readable bag"),
    (text_file, "not a readable bag"),
], ids=["missing", "no_metadata", "truncated_mcap", "not_a_bag"])
def test_a_path_that_is_not_a_readable_bag_exits_2_naming_it(tmp_path, make_path, reason):
    path = make_path(tmp_path)
    for mode in ([], ["--resim", "--out", tmp_path / "resim"]):
        result = run_replay_cli(path, *mode)
        assert result.returncode == 2, result.stderr
        assert str(path) in result.stderr and reason in result.stderr
        assert "Traceback" not in result.stderr
    assert not (tmp_path / "resim").exists()  # nothing started, nothing written


@pytest.mark.graph
@pytest.mark.parametrize("options, message", [
    (["--rate", "0"], "--rate: must be a finite number > 0"),
    (["--rate", "nan"], "--rate: must be a finite number > 0"),
    (["--start-offset", "-1"], "--start-offset: must be a finite number >= 0"),
    (["--start-offset", "5"], "nothing to replay"),
    (["--wait-for-subscribers", "-2"], "--wait-for-subscribers: must be >= 0"),
    (["--topics", "gravel"], "the bag has no topic /gravel; it has: /clock, /wheel_state"),
    (["--resim", "--loop"], "--loop: not with --resim"),
    (["--out", "somewhere"], "--out: only with --resim"),
], ids=["rate_zero", "rate_nan", "negative_offset", "offset_past_the_end",
        "negative_subscribers", "unknown_topic", "resim_with_loop", "out_without_resim"])
def test_bad_options_exit_2_naming_the_option(tmp_path, options, message):
    bag = wheel_state_bag(tmp_path / "bag", braking_rows(0.05))
    result = run_replay_cli(bag, *options)
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr


# --- re-simulation -------------------------------------------------------------------------------
@pytest.mark.graph
@pytest.mark.parametrize("case, message", [
    ("out_below_a_file", "is not writable"),
    ("out_not_empty", "exists and is not an empty folder"),
    ("missing_ros_args_file", "--ros-args-file"),
    ("ros_args_file_for_an_unknown_node", "unknown node 'gravel'"),
    ("ros_args_file_with_an_unknown_parameter", "unknown parameter 'adaptation_gian'"),
])
def test_bad_resim_input_exits_2_before_any_node_starts(tmp_path, case, message):
    bag = wheel_state_bag(tmp_path / "bag", braking_rows(0.05))
    (tmp_path / "file").write_text("")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "old_report.json").write_text("{}")
    (tmp_path / "gravel.yaml").write_text("gravel:\n  ros__parameters:\n    x: 1\n")
    (tmp_path / "typo.yaml").write_text("estimator:\n  ros__parameters:\n    adaptation_gian: 1\n")
    options = {
        "out_below_a_file": ["--out", tmp_path / "file" / "resim"],
        "out_not_empty": ["--out", tmp_path / "full"],
        "missing_ros_args_file": ["--out", tmp_path / "resim", "--ros-args-file",
                                  tmp_path / "none.yaml"],
        "ros_args_file_for_an_unknown_node": ["--out", tmp_path / "resim", "--ros-args-file",
                                              tmp_path / "gravel.yaml"],
        "ros_args_file_with_an_unknown_parameter": ["--out", tmp_path / "resim",
                                                    "--ros-args-file", tmp_path / "typo.yaml"],
    }[case]
    result = run_replay_cli(bag, "--resim", *options)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr
    assert "started" not in result.stdout
    assert not (tmp_path / "resim").exists()


def road_estimate(stamp, theta_hat, speed_hat, valid):
    from abs_stack.bag_types import graph_typestore
    return graph_typestore().types["abs_msgs/msg/RoadEstimate"](
        header=header(stamp), theta_hat=theta_hat, vehicle_speed_hat=speed_hat, valid=valid)


@pytest.mark.unit
def test_compare_reports_the_largest_difference_per_field_and_the_missing_stamps():
    from abs_stack.replay.compare import compare_messages
    nan = float("nan")
    original = {s: road_estimate(s, *values) for s, values in {
        0: (1.0, 30.0, False), 1: (0.9, 29.0, True), 2: (0.8, nan, True), 3: (0.7, 27.0, True),
        4: (0.6, 26.0, True)}.items()}
    resim = {s: road_estimate(s, *values) for s, values in {
        0: (1.0, 30.0, False), 1: (0.65, 29.0, True), 2: (0.3, nan, False), 3: (0.7, nan, True),
        5: (0.5, 25.0, True)}.items()}
    assert compare_messages(original, resim) == {
        "compared": 4, "missing_in_resim": 1, "missing_in_original": 1,
        "max_abs_difference": {"theta_hat": 0.5, "vehicle_speed_hat": float("inf")},
        "mismatches": {"valid": 1}}
    assert compare_messages(original, {})["max_abs_difference"] == {
        "theta_hat": None, "vehicle_speed_hat": None}


@pytest.mark.unit
def test_gaps_in_the_fed_wheel_state_are_found():
    from abs_stack.replay.resim import Sample, feed_gaps
    stamps = [0, 1, 2, 5, 6, 9, 0, 1]  # two lost runs, then a looped recording going back
    samples = [Sample(k * PERIOD_NS, b"", None) for k in stamps]
    assert feed_gaps(samples) == [(2 * PERIOD_NS, 5 * PERIOD_NS), (6 * PERIOD_NS, 9 * PERIOD_NS)]
    assert feed_gaps(samples[:3]) == []


@pytest.fixture(scope="module")
def full_stack_run(tmp_path_factory):
    """A complete recording of the whole graph by run_stack.sh (dry, 0.5 s of sim time), on a
    domain of its own (support.recorded_runs: made again if the recorder lost samples)."""
    return record_full_stack_run(tmp_path_factory.mktemp("full_stack"))


@pytest.fixture(scope="module")
def long_feed(tmp_path_factory):
    """20 s of free-rolling wheel_state: a re-simulation of it runs for many seconds."""
    rows = [(k * PERIOD_NS, 100.0, 0.0, 25.0) for k in range(20_000)]
    return wheel_state_bag(tmp_path_factory.mktemp("long") / "bag", rows)


def read_report(out: Path) -> dict:
    return json.loads((out / "resim_report.json").read_text())


def started_pids(replay) -> dict[str, int]:
    return {name: int(pid) for name, pid in
            re.findall(r"started (\w+) \(pid (\d+)", replay.stdout())}


def gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state == "Z"


@pytest.fixture(scope="module")
def field_stack_run(tmp_path_factory):
    """The same of ice_field: no speed sensor, the accelerometer on imu, the fusion."""
    return record_full_stack_run(tmp_path_factory.mktemp("field_stack"), "ice_field")


@pytest.mark.slow
@pytest.mark.parametrize("recording", ["full_stack_run", "field_stack_run"])
def test_resim_of_a_full_stack_run_reproduces_every_output_exactly(ros_graph, recording,
                                                                   tmp_path, request):
    run = request.getfixturevalue(recording)
    out = tmp_path / "resim"
    replay = start_replay(ros_graph, run / "bag", "--resim", "--out", out)
    assert wait_for_exit(ros_graph, replay, timeout=120.0) == 0, replay.logs()
    report = read_report(out)
    assert report["ok"] and report["answered"] == report["samples"] == RUN_STEPS
    assert set(report["topics"]) == set(COMPARED_TOPICS)
    for topic in COMPARED_TOPICS:
        result = report["topics"][topic]
        assert result["compared"] == RUN_STEPS
        assert result["missing_in_resim"] == result["missing_in_original"] == 0
        assert result["max_abs_difference"] and \
            set(result["max_abs_difference"].values()) == {0.0}, (topic, result)
        assert set(result["mismatches"].values()) <= {0}
    counts = bag_counts(out / "bag")
    for topic in ("/clock", "/imu") + COMPARED_TOPICS:
        assert counts[topic] == RUN_STEPS
    assert counts["/run_status"] == 1
    assert re.search(r"/road_estimate +theta_hat +0 +501 +0 +0", replay.stdout())
    assert all(gone(pid) for pid in started_pids(replay).values())


@pytest.mark.slow
def test_resim_with_a_changed_parameter_reports_the_difference(ros_graph, full_stack_run,
                                                               tmp_path):
    slower = tmp_path / "slower_estimator.yaml"
    slower.write_text("estimator:\n  ros__parameters:\n    adaptation_gain: 300.0\n")
    out = tmp_path / "resim"
    replay = start_replay(ros_graph, full_stack_run / "bag", "--resim", "--out", out,
                          "--ros-args-file", slower)
    assert wait_for_exit(ros_graph, replay, timeout=120.0) == 0  # reported, not judged
    topics = read_report(out)["topics"]
    assert set(topics["/wheel_state"]["max_abs_difference"].values()) == {0.0}
    assert topics["/road_estimate"]["max_abs_difference"]["theta_hat"] > 1e-3
    assert topics["/road_estimate"]["compared"] == RUN_STEPS


def wait_for_lockstep(graph, replay):
    graph.spin_until(lambda: "in lockstep" in replay.stdout() or replay.returncode is not None,
                     60.0, lambda: f"the lockstep to start\n{replay.logs()}")
    assert replay.returncode is None, replay.logs()
    return started_pids(replay)


@pytest.mark.graph
def test_resim_with_a_node_killed_mid_run_exits_1_naming_it(ros_graph, long_feed, tmp_path):
    out = tmp_path / "resim"
    replay = start_replay(ros_graph, long_feed, "--resim", "--out", out)
    pids = wait_for_lockstep(ros_graph, replay)
    os.killpg(pids["estimator"], signal.SIGKILL)
    assert wait_for_exit(ros_graph, replay, timeout=30.0) == 1
    assert re.search(r"estimator \(pid \d+, killed by SIGKILL\) ended before the "
                     "re-simulation did", replay.stderr())
    assert all(gone(pid) for pid in pids.values())
    report = read_report(out)
    assert not report["ok"] and report["answered"] < report["samples"]
    assert (out / "bag" / "metadata.yaml").is_file()  # the bag of the part that ran is closed


@pytest.mark.graph
def test_resim_with_a_node_that_cannot_start_exits_1_naming_it(ros_graph, long_feed, tmp_path):
    broken = tmp_path / "broken_mapping.yaml"
    broken.write_text(f"mapping:\n  ros__parameters:\n    weights_file: {tmp_path / 'none.npz'}\n")
    replay = start_replay(ros_graph, long_feed, "--resim", "--out", tmp_path / "resim",
                          "--ros-args-file", broken)
    assert wait_for_exit(ros_graph, replay, timeout=60.0) == 1
    assert re.search(r"mapping \(pid \d+, exit code 2\) ended before the re-simulation did",
                     replay.stderr())
    assert "none.npz" in replay.stderr()  # the node's own message, from its log
    assert all(gone(pid) for pid in started_pids(replay).values())


@pytest.mark.graph
def test_resim_with_a_silent_node_exits_1_naming_the_silent_topic(ros_graph, long_feed,
                                                                  tmp_path):
    replay = start_replay(ros_graph, long_feed, "--resim", "--out", tmp_path / "resim",
                          "--answer-timeout", "1")
    pids = wait_for_lockstep(ros_graph, replay)
    os.killpg(pids["estimator"], signal.SIGSTOP)  # alive and matched, but answers nothing
    assert wait_for_exit(ros_graph, replay, timeout=30.0) == 1
    assert re.search(r"no answer within 1 s to the wheel_state stamped \d+ ns \(sample \d+ of "
                     r"20000\) on: road_estimate \(from estimator \(pid \d+, running\)\)",
                     replay.stderr()), replay.stderr()
    assert all(gone(pid) for pid in pids.values())


@pytest.mark.graph
def test_ctrl_c_stops_the_resim_and_every_node_it_started(ros_graph, long_feed, tmp_path):
    from abs_msgs.msg import BrakeCommand
    out = tmp_path / "resim"
    _, commands = ros_graph.collect(BrakeCommand, "brake_command")
    replay = start_replay(ros_graph, long_feed, "--resim", "--out", out)
    pids = wait_for_lockstep(ros_graph, replay)
    # Interrupted mid-run, not before the first answer (a CI run once stopped it at sample 1).
    ros_graph.spin_until(lambda: len(commands) >= 10, 30.0, "ten brake commands of the resim")
    assert ros_graph.stop(replay) == 128 + signal.SIGINT
    assert set(pids) == {"estimator", "mapping", "controller"}
    assert all(gone(pid) for pid in pids.values())
    assert read_report(out)["interrupted_by"] == "SIGINT"
    counts = bag_counts(out / "bag")
    assert 0 < counts["/brake_command"] < 20_000


@pytest.mark.graph
def test_a_resim_killed_outright_leaves_no_node_behind(ros_graph, long_feed, tmp_path):
    replay = start_replay(ros_graph, long_feed, "--resim", "--out", tmp_path / "resim")
    pids = wait_for_lockstep(ros_graph, replay)
    os.kill(replay.pid, signal.SIGKILL)  # no clean-up runs: the parent-death signal must do it
    replay.popen.wait(10.0)
    deadline = time.monotonic() + 10.0
    while not all(gone(pid) for pid in pids.values()) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert {name: gone(pid) for name, pid in pids.items()} == {
        "estimator": True, "mapping": True, "controller": True}
