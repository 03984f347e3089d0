"""The graph split across two hosts (docs/two_hosts.md), the hosts being two network namespaces
joined by a veth pair: the vehicle side (plant, recorder) in one, the ABS side (estimator,
mapping, controller) in the other, each started by ``run_stack.sh --only ... --discovery
subnet``.

The namespaces share /dev/shm, so Fast DDS could carry the data over shared memory and never
touch the veth: both sides are forced onto UDP (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``) and the
veth's byte counters must have grown by at least the payload that had to cross.  Needs root
(CI runs as root); where namespaces cannot be created the tests are skipped with the reason.
"""

from __future__ import annotations

import json
import time
from collections import Counter

import pytest

from abs_graph import topology
from abs_stack import veth
from support.ros_harness import REPO

pytestmark = pytest.mark.slow

RUN_STACK = REPO / "scripts" / "run_stack.sh"
VEHICLE_SIDE = ("plant", "recorder")
ABS_SIDE = ("estimator", "mapping", "controller")
UDP_ONLY = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
#: A bag's topic (resolved in the root namespace) by its last name -> the description's name.
DESCRIBED = {t.leaf: t.name for t in topology.TOPICS}


@pytest.fixture
def link(ros_domain):
    reason = veth.unavailable()
    if reason is not None:
        pytest.skip(f"two hosts need two network namespaces: {reason}")
    with veth.veth_link(ros_domain) as pair:
        yield pair


def start_side(ros_graph, link, namespace, nodes, scenario, out):
    argv = link.exec_argv(namespace, [str(RUN_STACK), scenario, "--only", ",".join(nodes),
                                      "--discovery", "subnet", "--out", str(out), "--no-plots"])
    return ros_graph.start(argv[0], argv[1:], name=f"{nodes[0]}_side", env=UDP_ONLY)


def decoded_bag(bag):
    """topic -> decoded messages as text, in bag order (/diagnostics sorted: the messages of
    different nodes with one stamp share a log time), and topic -> bytes of payload that had to
    cross between the sides (a message published on one side and read on the other)."""
    from rosbags.highlevel import AnyReader
    messages, crossing = {}, Counter()
    side = {name: "vehicle" for name in VEHICLE_SIDE} | {name: "abs" for name in ABS_SIDE}
    with AnyReader([bag]) as reader:
        for connection, _, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            messages.setdefault(connection.topic, []).append(repr(message))
            described = DESCRIBED[connection.topic.rpartition("/")[2]]
            if described == topology.DIAGNOSTICS.name:
                publisher = message.status[0].name.split(":")[0]
            else:
                (publisher,) = topology.publishers_of(described)
            readers = topology.subscribers_of(described)
            if any(side[r] != side[publisher] for r in readers):
                crossing[connection.topic] += len(raw)
    messages[topology.DIAGNOSTICS.name].sort()
    return messages, crossing


def test_the_two_sides_over_udp_record_what_one_host_records(ros_graph, link, tmp_path):
    single = ros_graph.start(RUN_STACK, ["dry", "--out", str(tmp_path / "one_host"),
                                         "--no-plots"], name="one_host")
    assert single.wait(timeout=180) == 0, single.logs()
    before = link.byte_counters()
    vehicle = start_side(ros_graph, link, link.vehicle_ns, VEHICLE_SIDE, "dry",
                         tmp_path / "vehicle")
    abs_side = start_side(ros_graph, link, link.abs_ns, ABS_SIDE, "dry", tmp_path / "abs")
    assert vehicle.wait(timeout=180) == 0, vehicle.logs() + abs_side.logs()
    assert abs_side.wait(timeout=60) == 0, abs_side.logs()
    carried = link.byte_counters() - before

    expected, _ = decoded_bag(tmp_path / "one_host" / "bag")
    recorded, crossing = decoded_bag(tmp_path / "vehicle" / "bag")
    assert set(recorded) == set(expected)
    for topic in expected:
        assert recorded[topic] == expected[topic], topic
    assert json.loads((tmp_path / "vehicle" / "summary.json").read_text())["steps"] == 1426
    # Everything that crossed went over the veth, not through shared memory.
    assert set(crossing) >= {"/wheel_state", "/road_estimate", "/slip_reference",
                             "/brake_command", "/run_status", "/diagnostics"}
    assert carried >= sum(crossing.values()), (carried, crossing)
    assert not (tmp_path / "abs" / "bag").exists()  # the bag is the vehicle side's


def test_the_link_going_down_ends_both_sides_with_an_error_naming_what_they_lost(
        ros_graph, link, tmp_path):
    vehicle = start_side(ros_graph, link, link.vehicle_ns, VEHICLE_SIDE, "ice",
                         tmp_path / "vehicle")
    abs_side = start_side(ros_graph, link, link.abs_ns, ABS_SIDE, "ice", tmp_path / "abs")
    vehicle.expected_exit = abs_side.expected_exit = True
    progress = tmp_path / "vehicle" / "progress.json"

    def stepped() -> int:
        try:
            return json.loads(progress.read_text())["steps"]
        except (OSError, ValueError):
            return 0

    ros_graph.spin_until(lambda: stepped() >= 500, timeout=120,
                         what=lambda: f"500 steps across the link (have {stepped()})")
    link.set_down()
    down_at = time.monotonic()
    codes = {}
    while len(codes) < 2 and time.monotonic() - down_at < 30:
        for name, side in (("vehicle", vehicle), ("abs", abs_side)):
            if name not in codes and side.returncode is not None:
                codes[name] = (side.returncode, time.monotonic() - down_at)
        time.sleep(0.05)
    assert set(codes) == {"vehicle", "abs"}, vehicle.logs() + abs_side.logs()
    print(f"after the link went down: {codes}")  # (exit code, wall s) per side, for -s runs
    for name, (code, after_s) in codes.items():
        assert code == 1 and after_s <= 10.0, (name, code, after_s)
    # Each names what it lost: the vehicle side its silent controller, the ABS side its inputs.
    assert "no brake_command for t =" in vehicle.stderr() and "re-sends" in vehicle.stderr()
    assert "no input on" in abs_side.stderr() and "input_timeout_s" in abs_side.stderr()
    # The vehicle side's bag was closed and reads back.
    summary = json.loads((tmp_path / "vehicle" / "summary.json").read_text())
    assert summary["exit_code"] == 1 and summary["steps"] >= 500
