"""scripts/run_stack.sh end to end: the bag, the summary, determinism, faults and bad input.

Each test runs the real graph (five processes) on a ROS_DOMAIN_ID of this module's own (the
module's runs one after the other; a test that runs two stacks at once leases its own)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from abs_stack.cpu_latency import cpuidle_driver
from abs_stack.realtime import DEFAULT_PRIORITY
from support.realtime_permission import fifo_permitted, without_realtime_permission
from support.ros_harness import REPO

RUN_STACK = REPO / "scripts" / "run_stack.sh"
PER_STEP_TOPICS = ["/clock", "/wheel_state", "/plant_state", "/road_estimate",
                   "/slip_reference", "/brake_command"]
NODES = ["plant", "estimator", "mapping", "controller", "recorder"]


@pytest.fixture(scope="module", autouse=True)
def _module_domain():
    """A leased ROS_DOMAIN_ID and LOCALHOST discovery for the runs of this module (the
    module-scoped dry run included)."""
    from support.ros_harness import DomainLease
    lease = DomainLease.acquire()
    saved = {name: os.environ.get(name)
             for name in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ.update(ROS_DOMAIN_ID=str(lease.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    try:
        yield lease.domain_id
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
        lease.release()


def start_stack(out: Path, *args: str, preexec_fn=None) -> subprocess.Popen:
    return subprocess.Popen([str(RUN_STACK), *args, "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=preexec_fn)


def run_stack(out: Path, *args: str, timeout: float = 240.0,
              preexec_fn=None) -> subprocess.CompletedProcess:
    process = start_stack(out, *args, preexec_fn=preexec_fn)
    try:
        stdout, stderr = process.communicate(timeout=timeout)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


def decoded_messages(bag: Path) -> dict[str, list]:
    """Every message of the bag, decoded with rosbags (no type registration), as field tuples
    (fixed arrays, which rosbags gives as numpy arrays, as tuples; NaN as the string "nan", so
    that equal runs compare equal: the imu of a car without accelerometer carries NaN).
    """
    import math

    import numpy as np
    from rosbags.highlevel import AnyReader

    def values(msg):
        if hasattr(msg, "__dataclass_fields__"):
            return tuple(values(getattr(msg, name)) for name in msg.__dataclass_fields__)
        if isinstance(msg, (list, np.ndarray)):
            return tuple(values(item) for item in list(msg))
        if isinstance(msg, (float, np.floating)) and math.isnan(msg):
            return "nan"
        return msg

    messages: dict[str, list] = {}
    with AnyReader([bag]) as reader:
        for connection, log_time, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            messages.setdefault(connection.topic, []).append((log_time, values(msg)))
    return messages


@pytest.fixture(scope="module")
def dry_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("dry") / "run"
    result = run_stack(out, "dry")
    assert result.returncode == 0, result.stderr
    return out, result


@pytest.mark.slow
def test_dry_run_writes_bag_summary_plots_and_logs(dry_run):
    out, result = dry_run
    assert {p.name for p in out.iterdir()} >= {"bag", "summary.json", "plots", "logs",
                                                 "params.yaml", "scenario.yaml"}
    summary = json.loads((out / "summary.json").read_text())
    for key in ("scenario", "stop_time_s", "stop_distance_m", "ideal_stop_distance_m",
                "locked_time_s", "slip_rms_error", "theta_hat_final", "steps", "wall_s",
                "steps_per_s"):
        assert key in summary, key
    assert summary["scenario"] == "dry"
    assert summary["ideal_stop_distance_m"] < summary["stop_distance_m"] < 1.2 * 26.89
    assert summary["locked_time_s"] == 0.0
    assert abs(summary["theta_hat_final"] - 0.425) / 0.425 < 0.05
    assert summary["steps_per_s"] > 0
    # The default PM QoS request, held or not (it needs root), is on record with the speed.
    latency = summary["cpu_wakeup_latency"]
    assert latency["requested_us"] == 0 and isinstance(latency["held"], bool)
    assert latency["held"] or latency["reason"]  # not held: it says why
    # The machine's cpuidle driver ("none" where the request cannot change anything).
    assert latency["idle_driver"] == cpuidle_driver()
    # The four nodes under SCHED_FIFO where this machine permits it, the recorder one below.
    scheduling = summary["realtime_priority"]
    node_policy, recorder_policy = ((f"SCHED_FIFO {DEFAULT_PRIORITY}",
                                     f"SCHED_FIFO {DEFAULT_PRIORITY - 1}")
                                    if fifo_permitted() else ("SCHED_OTHER", "SCHED_OTHER"))
    assert scheduling["requested"] == DEFAULT_PRIORITY
    assert scheduling["policies"] == {**{n: node_policy for n in NODES if n != "recorder"},
                                      "recorder": recorder_policy}
    assert scheduling["description"].endswith(f"; recorder at {recorder_policy}")
    assert scheduling["held"] == fifo_permitted()
    assert f"scheduling: {scheduling['description']}" in result.stdout
    assert {p.name for p in (out / "logs").iterdir()} == {f"{n}.log" for n in NODES}
    pngs = sorted((out / "plots").glob("*.png"))
    assert len(pngs) >= 6 and all(p.stat().st_size > 10_000 for p in pngs)
    assert "dry" in result.stdout and "steps/s" in result.stdout


@pytest.mark.slow
def test_bag_is_rosbag2_mcap_readable_without_type_registration(dry_run):
    import yaml
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    out, _ = dry_run
    bag = out / "bag"
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert metadata["version"] == 9 and metadata["storage_identifier"] == "mcap"
    mcaps = list(bag.glob("*.mcap"))
    assert len(mcaps) == 1
    steps = json.loads((out / "summary.json").read_text())["steps"]

    counts: dict[str, int] = {}
    with open(mcaps[0], "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        for _, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert message.log_time == decoded.header.stamp.sec * 10**9 + \
                decoded.header.stamp.nanosec if channel.topic != "/clock" else True
    for topic in PER_STEP_TOPICS:
        assert counts[topic] == steps, topic
    assert counts["/run_status"] == 1
    messages = decoded_messages(bag)
    assert {topic: len(values) for topic, values in messages.items()} == counts


@pytest.mark.slow
def test_two_runs_give_identical_decoded_messages(dry_run, tmp_path):
    out, _ = dry_run
    second = tmp_path / "again"
    result = run_stack(second, "dry", "--no-plots")
    assert result.returncode == 0, result.stderr
    assert_same_messages(decoded_messages(out / "bag"), decoded_messages(second / "bag"))


def assert_same_messages(first: dict[str, list], second: dict[str, list]) -> None:
    """Equal decoded messages on every topic, in bag order -- except /diagnostics, whose
    messages of different nodes with one stamp share a log time (any order among them)."""
    assert first.keys() == second.keys()
    for topic in first:
        if topic == "/diagnostics":
            assert sorted(first[topic], key=repr) == sorted(second[topic], key=repr)
        else:
            assert first[topic] == second[topic], topic


@pytest.mark.slow
def test_the_graph_split_in_two_run_stacks_records_what_one_records(dry_run, tmp_path):
    vehicle = start_stack(tmp_path / "vehicle", "dry", "--no-plots", "--only", "plant,recorder")
    abs_side = start_stack(tmp_path / "abs", "dry", "--only", "controller,mapping,estimator")
    try:
        _, vehicle_err = vehicle.communicate(timeout=240)
        abs_out, abs_err = abs_side.communicate(timeout=60)
    finally:
        for stack in (vehicle, abs_side):
            if stack.poll() is None:
                os.killpg(stack.pid, signal.SIGKILL)
    assert (vehicle.returncode, abs_side.returncode) == (0, 0), vehicle_err + abs_err
    assert "estimator, mapping, controller ended" not in abs_out  # start order, as given none
    assert "controller, mapping, estimator ended" in abs_out
    assert not (tmp_path / "abs" / "bag").exists() and not (tmp_path / "abs" / "summary.json").exists()
    out, _ = dry_run
    assert_same_messages(decoded_messages(out / "bag"), decoded_messages(tmp_path / "vehicle" / "bag"))


@pytest.mark.graph
def test_only_with_an_unknown_node_exits_2_naming_the_nodes(tmp_path):
    result = run_stack(tmp_path / "run", "dry", "--only", "plant,brakes", timeout=60)
    assert result.returncode == 2
    assert "brakes" in result.stderr and "estimator" in result.stderr
    assert not (tmp_path / "run").exists()


def wait_for_clock_start(out: Path, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    plant_log = out / "logs" / "plant.log"
    while time.monotonic() < deadline:
        if plant_log.exists() and "starting the clock" in plant_log.read_text(errors="replace"):
            return
        time.sleep(0.05)
    raise AssertionError(f"the plant did not start the clock within {timeout} s")


def node_pid(out: Path, node: str, stack: subprocess.Popen) -> int:
    """PID of a node of this run: a child of run_stack whose command line names it."""
    marker = {"recorder": "lib/abs_stack/recorder"}.get(node, f"{node}_node")
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        parent = int(stat.rsplit(")", 1)[1].split()[1])
        if parent == stack.pid and marker in cmdline and str(out) in cmdline:
            return int(entry.name)
    raise AssertionError(f"no {node} process of this run")


def fastdds_segments() -> set[str]:
    return {p.name for p in Path("/dev/shm").glob("fastrtps_*")}


def segments_in_use() -> set[str]:
    """Fast DDS segments some live process has mapped or open (other ROS programs on the
    machine keep theirs: only segments nobody holds are left behind)."""
    used = set()
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            used.update(line.rsplit("/", 1)[1].strip() for line in
                        (proc / "maps").read_text().splitlines() if "/dev/shm/fastrtps_" in line)
            used.update(Path(os.readlink(fd)).name for fd in (proc / "fd").iterdir()
                        if "/dev/shm/fastrtps_" in os.readlink(fd))
        except OSError:
            continue
    return used


@pytest.mark.graph
@pytest.mark.parametrize("node", NODES)
def test_killing_a_node_fails_the_run_naming_it_and_keeps_the_bag(node, tmp_path):
    out = tmp_path / "run"
    stack = start_stack(out, "wet", "--no-plots")
    try:
        wait_for_clock_start(out)
        time.sleep(1.5)  # the recorder writes its chunk out every 0.5 s
        os.kill(node_pid(out, node, stack), signal.SIGKILL)
        killed_at = time.monotonic()
        stdout, stderr = stack.communicate(timeout=30)
        # The run ends within 5 s of the fault (summary and bag reading come after that).
        ended = time.monotonic() - killed_at
    finally:
        if stack.poll() is None:
            os.killpg(stack.pid, signal.SIGKILL)
    assert stack.returncode != 0
    assert f"'{node}'" in stderr
    assert ended < 5.0 + 10.0, ended  # 5 s to stop the run, the rest is the summary
    assert (out / "summary.json").is_file(), stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_code"] != 0 and node in summary["failure"]
    messages = decoded_messages(out / "bag")
    wheel = messages["/wheel_state"]
    # A killed recorder loses what it had not written to disk yet (its open chunk); any other
    # fault leaves everything recorded before it.
    assert len(wheel) > (0 if node == "recorder" else 50)
    # What is there has no gap: stamps are k * T_s.
    assert [t for t, _ in wheel] == [k * 1_000_000 for k in range(len(wheel))]
    if node == "recorder":
        assert "rebuilt" in stderr


@pytest.mark.graph
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_stops_everything_and_finalises_the_bag(sig, tmp_path):
    before = fastdds_segments()
    out = tmp_path / "run"
    stack = start_stack(out, "ice", "--no-plots")
    try:
        wait_for_clock_start(out)
        time.sleep(0.5)
        children = [node_pid(out, node, stack) for node in NODES]
        os.kill(stack.pid, sig)
        stack.communicate(timeout=30)
    finally:
        if stack.poll() is None:
            os.killpg(stack.pid, signal.SIGKILL)
    assert stack.returncode == 128 + sig
    for pid in children:
        assert not Path(f"/proc/{pid}").exists() or \
            Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z", pid
    messages = decoded_messages(out / "bag")
    assert len(messages["/plant_state"]) > 50
    assert not (fastdds_segments() - before - segments_in_use())


@pytest.mark.graph
def test_unknown_scenario_exits_2_listing_the_shipped_ones(tmp_path):
    result = run_stack(tmp_path / "run", "gravel")
    assert result.returncode == 2
    for name in ("dry", "wet", "snow", "ice", "dry_to_ice", "ice_to_dry"):
        assert name in result.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.graph
def test_malformed_scenario_file_exits_2_naming_the_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("road:\n  - {from_x: 0.0, theta: 1.0}\n  - {from_x: 0.0, theta: 2.0}\n")
    result = run_stack(tmp_path / "run", str(bad))
    assert result.returncode == 2
    assert "'road[1].from_x'" in result.stderr


@pytest.mark.graph
def test_unwritable_out_is_refused_before_any_node_starts(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):  # root ignores permissions: use a path under a file
            target = tmp_path / "a_file"
            target.write_text("")
            out = target / "run"
        else:
            out = locked / "run"
        result = run_stack(out, "dry")
    finally:
        locked.chmod(0o700)
    assert result.returncode == 2
    assert "--out" in result.stderr and "not writable" in result.stderr
    assert "logs" not in result.stderr


@pytest.mark.graph
def test_bad_cpu_wakeup_latency_exits_2_before_any_node_starts(tmp_path):
    result = run_stack(tmp_path / "run", "dry", "--cpu-wakeup-latency-us", "-5")
    assert result.returncode == 2
    assert "--cpu-wakeup-latency-us" in result.stderr and "outside" in result.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.graph
def test_bad_realtime_priority_exits_2_before_any_node_starts(tmp_path):
    result = run_stack(tmp_path / "run", "dry", "--realtime-priority", "0")
    assert result.returncode == 2
    assert "--realtime-priority" in result.stderr and "outside [1, 99]" in result.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.graph
def test_without_realtime_permission_the_run_goes_on_and_says_so(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("plant:\n  ros__parameters:\n    time_limit_s: 0.3\n")
    out = tmp_path / "run"
    result = run_stack(out, "wet", "--no-plots", "--ros-args-file", str(params),
                       preexec_fn=without_realtime_permission)
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 301 and summary["topics_not_matching_steps"] == []
    scheduling = summary["realtime_priority"]
    assert scheduling["held"] is False
    assert set(scheduling["policies"].values()) == {"SCHED_OTHER"}
    assert ("controller, estimator, mapping, plant not at SCHED_FIFO 10" in result.stdout
            and "CAP_SYS_NICE" in result.stdout)


@pytest.mark.slow
def test_busy_cpus_do_not_make_the_recorder_lose_messages(tmp_path):
    """Two busy loops take the CPU the nodes leave.  At the normal policy the recorder then lost
    messages of every run (4 of 4, 9-795 per topic); one priority below the nodes it keeps up.
    Without the permission for SCHED_FIFO the run may lose some, and must say which."""
    out = tmp_path / "run"
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        result = run_stack(out, "wet", "--no-plots")
    finally:
        for loop in busy:
            loop.kill()
            loop.wait()
    summary = json.loads((out / "summary.json").read_text())
    per_step = {topic: count for topic, count in summary["topic_counts"].items()
                if topic not in ("/run_status", "/diagnostics")}
    short = sorted(topic for topic, count in per_step.items() if count != summary["steps"])
    assert summary["topics_not_matching_steps"] == short
    if fifo_permitted():
        assert result.returncode == 0, result.stderr
        assert short == [] and summary["topic_counts"]["/run_status"] == 1


@pytest.mark.graph
@pytest.mark.parametrize("text, message", [
    ("controller: {ros__parameters: [1, 2\n", "malformed YAML"),
    ("controller:\n  ros__parameters:\n    controler_type: pid\n",
     "unknown parameter 'controler_type' for node 'controller' (did you mean controller_type"),
])
def test_a_bad_parameter_file_exits_2_naming_it_before_anything_runs(tmp_path, text, message):
    bad = tmp_path / "params.yaml"
    bad.write_text(text)
    result = run_stack(tmp_path / "run", "dry", "--ros-args-file", str(bad))
    assert result.returncode == 2
    assert f"--ros-args-file {bad}: " in result.stderr and message in result.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.graph
def test_parameter_file_overrides_reach_the_nodes(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("controller:\n  ros__parameters:\n    controller_type: pid\n"
                      "plant:\n  ros__parameters:\n    time_limit_s: 0.3\n")
    out = tmp_path / "run"
    result = run_stack(out, "ice", "--no-plots", "--ros-args-file", str(params))
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 301 and summary["end_reason"] == "time_limit"
    assert "pid" in (out / "logs" / "controller.log").read_text()
    assert not math.isnan(summary["stop_time_s"])
