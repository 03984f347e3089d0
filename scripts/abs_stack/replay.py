"""Replay and re-simulation of a recorded run (DESIGN.md §6, issue 7).

Replay publishes the messages of a rosbag2 bag as they were recorded (serialised bytes, graph QoS)
at their recorded sim times (each message's log time, which the recorder sets to its header
stamp), paced on the wall clock and scaled by ``--rate``; ``/clock`` is one of the recorded
topics, so nodes on sim time follow the bag.  Topics without messages get no publisher.  The
options mirror ``ros2 bag play`` (``--topics`` selects every published topic, /clock included)::

    scripts/replay.sh BAG [--rate R] [--topics T ...] [--loop] [--start-offset S]
                          [--wait-for-subscribers N] [--start-timeout S] [--ros-args ...]

Re-simulation (``--resim``) is an open-loop regression check of the nodes: it starts fresh
estimator, mapping and controller processes (the shipped parameter files, then ``--ros-args-file``)
and feeds them the recorded ``wheel_state`` (with its ``/clock``) in lockstep -- a sample goes out
only once ``road_estimate``, ``slip_reference`` and ``brake_command`` of the previous one arrived.
An in-process :class:`abs_stack.recorder.Recorder` writes the fed and the answered messages to
``DIR/bag`` and is also what sees the answers, so each node's output has exactly the two readers
that ``expected_subscribers:=2`` waits for (the next node and the recorder).  Then a RunStatus
ends the nodes, and the answers are compared with the original bag by stamp: the largest absolute
difference of every float field and the stamps missing on either side, per topic, printed and
written to ``DIR/resim_report.json``.  On the same code and parameters every difference is 0
(the graph is deterministic); with ``--ros-args-file`` it shows what a change does to the outputs.
It says nothing about braking: the recorded wheel came from the old commands.

    scripts/replay.sh BAG --resim [--out DIR] [--ros-args-file YAML] [--answer-timeout S]
                                  [--start-timeout S]

Exit codes: 0 done (replay: also after Ctrl-C / SIGTERM; resim: every sample was answered, the
differences are reported, not judged); 1 a failure while running (replay: no subscriber matched
in time; resim: a node died, fell silent or did not exit); 2 bad input (a path that is not a
readable bag, bad options, an unusable --out), reported before anything is published or started;
128 + signal number (130 Ctrl-C, 143 SIGTERM) a re-simulation interrupted (every node it started
is stopped, the bag closed and the partial report written).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rosbags.highlevel import AnyReader, AnyReaderError

import abs_graph
from abs_graph import wire
from abs_graph.signal_stop import SignalStop, StopFlag
from abs_graph.spin import spin_until_done, wait_for_acknowledgements
from abs_msgs.msg import RunStatus, WheelState
from abs_stack.bag_types import graph_typestore
from abs_stack.recorder import Recorder, message_class
from abs_stack.run_stack import (REPO, NodeProcess, UsageError, clean_shared_memory,
                                 load_user_parameters, prepare_out_dir)
from abs_stack.summary import BagError
from rosgraph_msgs.msg import Clock

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2

INSTALL = REPO / "ros2_ws" / "install"

#: Longest sleep of the pacing loop, s: a signal is noticed within it.
PACING_SLICE_S = 0.05
#: Wall time to let reliable subscribers take the last messages before the replay exits, s.
FLUSH_TIMEOUT_S = 5.0
#: History depth of the replay's publishers (graph QoS otherwise).  Paced on the wall clock, the
#: replay runs ahead of its readers; with the graph's depth of 10 a reader whose process stalls
#: for 10 messages (a loaded machine, 10 ms at 1 kHz) would lose the samples a reliable writer
#: must re-send.  Depth only sizes the writer's buffer: every graph reader still matches.
REPLAY_HISTORY_DEPTH = 1000


@dataclasses.dataclass(frozen=True)
class ResimNode:
    """A re-simulated node: its console script, its shipped parameter file (repo-relative), the
    topic that answers each wheel_state sample, and that topic's readers in a re-simulation --
    the ``expected_subscribers`` it waits for before it subscribes to its inputs."""

    name: str
    package: str
    script: str
    shipped_parameters: str
    output_topic: str
    output_readers: tuple[str, ...]


#: The chain in order.  No plant here, so the recorder alone reads brake_command.
RESIM_NODES = (
    ResimNode("estimator", "abs_estimator", "estimator_node",
              "abs_estimator/config/estimator.yaml", abs_graph.ROAD_ESTIMATE,
              ("mapping", "recorder")),
    ResimNode("mapping", "abs_mapping", "mapping_node", "abs_mapping/config/mapping.yaml",
              abs_graph.SLIP_REFERENCE, ("controller", "recorder")),
    ResimNode("controller", "abs_controller", "controller_node",
              "abs_controller/config/controller.yaml", abs_graph.BRAKE_COMMAND, ("recorder",)),
)
ANSWER_TOPICS = tuple(node.output_topic for node in RESIM_NODES)
#: Topics the resim report compares with the original bag (the fed one checks the feed).
COMPARED_TOPICS = ("/" + abs_graph.WHEEL_STATE,) + tuple("/" + topic for topic in ANSWER_TOPICS)
#: Readers of wheel_state and run_status in a re-simulation: the three nodes and the recorder.
RESIM_READERS = tuple(node.name for node in RESIM_NODES) + ("recorder",)
#: Resolution of the lockstep's watchdog (start-up matching, timeouts, dead nodes), wall s.
WATCHDOG_PERIOD_S = 0.02
#: Wall time the nodes get to exit after the RunStatus, s.
NODE_EXIT_TIMEOUT_S = 10.0
#: Runs a node with SIGTERM as its parent-death signal (util-linux setpriv, then exec), so even a
#: replay.py killed outright (SIGKILL, no clean-up) leaves no node behind.  Without setpriv the
#: clean-up on exit, error and signals still stops every node.
_SETPRIV = shutil.which("setpriv")
PDEATHSIG_PREFIX = [_SETPRIV, "--pdeathsig", "TERM", "--"] if _SETPRIV else []


# --- the bag -------------------------------------------------------------------------------------
@contextmanager
def open_bag(path: Path):
    """Context manager: an opened rosbags AnyReader of the rosbag2 directory (or single .mcap
    file) at ``path``, closed on exit.

    Raises BagError for a missing path, a directory without metadata.yaml (e.g. a recording
    that never finished), a truncated or corrupt .mcap, or anything else that is not a bag.
    """
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise BagError(f"{path}: a directory without metadata.yaml is not a rosbag2 bag "
                       "(a recording that did not finish?)")
    try:
        reader = AnyReader([path], default_typestore=graph_typestore())
        reader.open()
    except (AnyReaderError, OSError) as error:
        raise BagError(f"{path}: not a readable bag: {error}") from None
    try:
        yield reader
    finally:
        reader.close()


def resolved_topic(name: str) -> str:
    """The bag's (absolute) spelling of a topic name given with or without the leading '/'."""
    return name if name.startswith("/") else "/" + name


def topic_messages(reader: AnyReader, topic: str):
    """(connection, log time ns, serialised data) of ``topic`` in log-time order; nothing when
    the bag lacks the topic (rosbags' messages() without connections reads every topic)."""
    connections = [c for c in reader.connections if c.topic == topic]
    return reader.messages(connections) if connections else iter(())


def select_connections(reader: AnyReader, topics: list[str] | None) -> list:
    """The bag's connections of ``topics`` (every topic when None) that hold messages;
    UsageError for a topic the bag does not have."""
    available = sorted({connection.topic for connection in reader.connections})
    if topics is not None:
        unknown = sorted({resolved_topic(topic) for topic in topics} - set(available))
        if unknown:
            raise UsageError(f"the bag has no topic {', '.join(unknown)}; it has: "
                             f"{', '.join(available)}")
    wanted = set(available) if topics is None else {resolved_topic(topic) for topic in topics}
    return [connection for connection in reader.connections
            if connection.topic in wanted and connection.msgcount > 0]


# --- replay --------------------------------------------------------------------------------------
def wait_for_subscribers(publishers: dict, count: int, timeout_s: float,
                         stop: StopFlag) -> bool:
    """Wait until every publisher has >= count matched subscriptions.  False if ``stop`` was set
    first; RuntimeError naming the topics short of subscribers after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while True:
        short = {topic: matched for topic, publisher in publishers.items()
                 if (matched := publisher.get_subscription_count()) < count}
        if not short:
            return True
        if time.monotonic() > deadline:
            raise RuntimeError(f"no {count} matched subscriber(s) within {timeout_s:g} s on: " +
                               ", ".join(f"{topic} ({n} matched)" for topic, n in short.items()))
        if stop.wait(0.01):
            return False


def sleep_until(wall_due_s: float, stop: StopFlag) -> bool:
    """Sleep until time.monotonic() reaches wall_due_s; False if ``stop`` was set first."""
    while not stop.is_set():
        remaining = wall_due_s - time.monotonic()
        if remaining <= 0.0:
            return True
        stop.wait(min(remaining, PACING_SLICE_S))
    return False


def play(reader: AnyReader, args, ros_argv: list[str], stop: StopFlag) -> int:
    """Publish the chosen topics of the bag at their sim times / rate (see the module doc)."""
    connections = select_connections(reader, args.topics)
    topics = sorted({connection.topic for connection in connections})
    start_ns = reader.start_time + round(args.start_offset * 1e9)
    if not connections or next(reader.messages(connections, start=start_ns), None) is None:
        raise UsageError(f"nothing to replay: no message of {', '.join(topics)} at or after "
                         f"{args.start_offset:g} s into the bag")
    rclpy.init(args=ros_argv, signal_handler_options=SignalHandlerOptions.NO)
    node = Node("replay")
    try:
        qos = abs_graph.graph_qos()
        qos.depth = REPLAY_HISTORY_DEPTH
        publishers = {topic: None for topic in topics}
        for connection in connections:
            if publishers[connection.topic] is None:
                publishers[connection.topic] = node.create_publisher(
                    message_class(connection.msgtype), connection.topic, qos)
        try:
            if not wait_for_subscribers(publishers, args.wait_for_subscribers,
                                        args.start_timeout, stop):
                return EXIT_OK
        except RuntimeError as error:
            print(f"replay: {error}", file=sys.stderr)
            return EXIT_FAILED
        published, passes = 0, 0
        wall_start_s = pass_start_s = time.monotonic()
        # Sim time of one pass in wall seconds: the next pass starts where this one ended.
        pass_wall_s = (reader.end_time - start_ns) * 1e-9 / args.rate
        while not stop.is_set():
            for connection, log_time_ns, data in reader.messages(connections, start=start_ns):
                if not sleep_until(pass_start_s + (log_time_ns - start_ns) * 1e-9 / args.rate,
                                   stop):
                    break
                publishers[connection.topic].publish(data)
                published += 1
            else:
                passes += 1
                pass_start_s += pass_wall_s
                if not args.loop:
                    break
        wall_s = time.monotonic() - wall_start_s
        wait_for_acknowledgements(node, FLUSH_TIMEOUT_S)
        print(f"replay: published {published} messages of {', '.join(topics)} in {wall_s:.3f} "
              f"s wall ({published / wall_s if wall_s > 0 else 0.0:.0f} messages/s), {passes} "
              f"complete pass(es) at rate {args.rate:g}", flush=True)
        return EXIT_OK
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


# --- re-simulation: the node processes -----------------------------------------------------------
def describe(process: NodeProcess) -> str:
    """'name (pid N, running | exit code C | killed by SIGNAME)'."""
    code = process.popen.poll()
    if code is None:
        return f"{process.name} (pid {process.popen.pid}, running)"
    how = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"
    return f"{process.name} (pid {process.popen.pid}, {how})"


def log_tail(process: NodeProcess, lines: int = 5) -> str:
    """The last lines of a node's log, indented, for an error message."""
    try:
        text = process.log_path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return "\n    ".join(text[-lines:])


def wait_all(processes: list[NodeProcess], timeout_s: float) -> list[NodeProcess]:
    """Wait for every process to exit by itself; returns those still running after timeout_s."""
    deadline = time.monotonic() + timeout_s
    for process in processes:
        try:
            process.popen.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    return [p for p in processes if p.popen.poll() is None]


def resim_processes(log_dir: Path, parameter_file: Path | None) -> list[NodeProcess]:
    """The three nodes (not started): installed console scripts with the shipped parameter
    files, gated on the readers of their output, then the user's parameter file."""
    processes = []
    for node in RESIM_NODES:
        executable = INSTALL / node.package / "lib" / node.package / node.script
        if not executable.is_file():
            raise UsageError(f"{executable} is missing: run scripts/setup.sh")
        argv = [*PDEATHSIG_PREFIX, sys.executable, str(executable), "--ros-args",
                "--params-file", str(REPO / node.shipped_parameters),
                "-p", f"expected_subscribers:={len(node.output_readers)}"]
        if parameter_file is not None:
            argv += ["--params-file", str(parameter_file)]
        processes.append(NodeProcess(node.name, argv, log_dir / f"{node.name}.log"))
    return processes


# --- re-simulation: the feed and the lockstep ----------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Sample:
    """One fed step: the recorded wheel_state and the /clock of its stamp (serialised)."""

    stamp_ns: int
    wheel_state: bytes
    clock: bytes | None


def load_feed(reader: AnyReader) -> tuple[list[Sample], int, object | None]:
    """The bag's wheel_state samples in recorded order, each with the /clock of its stamp.

    A sample repeating the previous stamp (the plant's re-send of an unanswered step) is skipped:
    the nodes drop duplicates, so it would never be answered.  Returns (samples, skipped
    duplicates, the bag's first RunStatus decoded or None).
    """
    clocks = {}
    for _, _, data in topic_messages(reader, abs_graph.CLOCK):
        clocks.setdefault(wire.stamp_ns(data), data)
    samples, duplicates = [], 0
    for _, _, data in topic_messages(reader, "/" + abs_graph.WHEEL_STATE):
        stamp_ns = wire.stamp_ns(data)
        if samples and samples[-1].stamp_ns == stamp_ns:
            duplicates += 1
            continue
        samples.append(Sample(stamp_ns, data, clocks.get(stamp_ns)))
    run_status = None
    for connection, _, data in topic_messages(reader, "/" + abs_graph.RUN_STATUS):
        run_status = reader.deserialize(data, connection.msgtype)
        break
    return samples, duplicates, run_status


def feed_gaps(samples: list[Sample]) -> list[tuple[int, int]]:
    """(stamp before, stamp after) of every step between consecutive samples that is longer than
    the shortest one (the sample period): samples the recording lost.  A gap makes the nodes see
    a different input sequence than the original nodes did, so outputs after it differ."""
    steps = [b.stamp_ns - a.stamp_ns for a, b in zip(samples, samples[1:])]
    period_ns = min((step for step in steps if step > 0), default=None)
    return [(samples[i].stamp_ns, samples[i + 1].stamp_ns)
            for i, step in enumerate(steps) if period_ns is not None and step > period_ns]


class LockstepRecorder(Recorder):
    """The recorder, also handing every recorded message to ``on_recorded(topic, data)``."""

    def __init__(self, bag_path: str):
        super().__init__(bag_path)
        self.on_recorded = None

    def on_message(self, topic: str, data: bytes):
        super().on_message(topic, data)
        self.on_recorded(topic, data)


class Lockstep:
    """Feeds the samples one at a time through ``feeder``'s publishers; the next sample goes out
    once the recorder has seen the three answers of the current one.

    Runs in the recorder's executor: ``on_recorded`` for each message, a wall-clock watchdog for
    the start-up matching, the answer timeout and dead nodes.  ``done`` gets None when every
    sample was answered and the RunStatus recorded, or the error text.
    """

    STARTING, STEPPING, ENDING = "starting", "stepping", "ending"

    def __init__(self, feeder: Node, recorder: LockstepRecorder, samples: list[Sample],
                 run_status: RunStatus, nodes: list[NodeProcess], start_timeout_s: float,
                 answer_timeout_s: float):
        qos = abs_graph.graph_qos()
        self.feeder = feeder
        self.recorder = recorder
        self.samples = samples
        self.run_status = run_status
        self.nodes = nodes
        self.answer_timeout_s = answer_timeout_s
        self.clock_pub = feeder.create_publisher(Clock, abs_graph.CLOCK, qos)
        self.wheel_pub = feeder.create_publisher(WheelState, abs_graph.WHEEL_STATE, qos)
        self.status_pub = feeder.create_publisher(RunStatus, abs_graph.RUN_STATUS, qos)
        self.feeds_clock = any(sample.clock is not None for sample in samples)
        self.phase = self.STARTING
        self.index = 0  # the sample in flight; every earlier one was answered
        self.pending: set[str] = set()
        self.unexpected_answers = 0
        self.started_s = time.monotonic()
        self.stepping_s = self.ended_s = None
        self.deadline_s = self.started_s + start_timeout_s
        self.start_timeout_s = start_timeout_s
        self.done = Future()
        recorder.on_recorded = self.on_recorded
        recorder.create_timer(WATCHDOG_PERIOD_S, self.watchdog)

    # -- start-up -------------------------------------------------------------------------------
    def not_ready(self) -> list[str]:
        """What is not matched yet (empty when the first sample can go out without loss)."""
        missing = []
        for publisher in (self.wheel_pub, self.status_pub):
            matched = publisher.get_subscription_count()
            if matched < len(RESIM_READERS):
                present = self.subscribed_nodes(publisher.topic_name)
                absent = [name for name in RESIM_READERS if name not in present]
                missing.append(f"{publisher.topic_name}: {matched} of {len(RESIM_READERS)} "
                               "readers matched" +
                               (f" (no subscription from {', '.join(absent)})" if absent else ""))
        if self.feeds_clock and self.clock_pub.get_subscription_count() < 1:
            missing.append(f"{abs_graph.CLOCK}: the recorder is not matched")
        for node in RESIM_NODES:
            subscription, _ = self.recorder.subscriptions_by_topic[node.output_topic]
            if subscription.get_publisher_count() < 1:
                missing.append(f"{node.output_topic}: no publisher matched ({node.name} not up)")
            elif node.name not in self.subscribed_nodes("/" + abs_graph.WHEEL_STATE):
                # A gated node subscribes to its inputs only once its output is matched.
                readers = self.subscribed_nodes("/" + node.output_topic)
                missing.append(f"{node.name} waits for {', '.join(node.output_readers)} to read "
                               f"{node.output_topic} (readers seen: "
                               f"{', '.join(sorted(readers)) or 'none'})")
        return missing

    def subscribed_nodes(self, topic: str) -> set[str]:
        """Names of the nodes with a subscription on ``topic`` (as discovery shows the graph)."""
        return {info.node_name for info in self.feeder.get_subscriptions_info_by_topic(topic)}

    # -- the steps ------------------------------------------------------------------------------
    def publish_sample(self) -> None:
        sample = self.samples[self.index]
        if sample.clock is not None:
            self.clock_pub.publish(sample.clock)
        self.pending = set(ANSWER_TOPICS)
        self.deadline_s = time.monotonic() + self.answer_timeout_s
        self.wheel_pub.publish(sample.wheel_state)

    def on_recorded(self, topic: str, data: bytes) -> None:
        if self.done.done():
            return
        if self.phase == self.STEPPING and topic in ANSWER_TOPICS:
            if topic not in self.pending or wire.stamp_ns(data) != \
                    self.samples[self.index].stamp_ns:
                self.unexpected_answers += 1
                return
            self.pending.discard(topic)
            if not self.pending:
                self.index += 1
                if self.index < len(self.samples):
                    self.publish_sample()
                else:
                    self.end_run()
        elif self.phase == self.ENDING and topic == abs_graph.RUN_STATUS:
            self.done.set_result(None)

    def end_run(self) -> None:
        self.phase = self.ENDING
        self.ended_s = time.monotonic()
        self.deadline_s = self.ended_s + self.answer_timeout_s
        self.status_pub.publish(self.run_status)

    # -- the watchdog ---------------------------------------------------------------------------
    def watchdog(self) -> None:
        if self.done.done():
            return
        now = time.monotonic()
        if self.phase != self.ENDING:  # after the RunStatus the nodes exit by design
            dead = [p for p in self.nodes if p.popen.poll() is not None]
            if dead:
                self.fail("; ".join(
                    f"{describe(p)} ended before the re-simulation did; its log "
                    f"({p.log_path}) ends:\n    {log_tail(p)}" for p in dead))
                return
        if self.phase == self.STARTING:
            missing = self.not_ready()
            if not missing:
                self.phase = self.STEPPING
                self.stepping_s = now
                print(f"resim: nodes ready after {now - self.started_s:.2f} s; feeding "
                      f"{len(self.samples)} wheel_state samples in lockstep", flush=True)
                self.publish_sample()
            elif now > self.deadline_s:
                self.fail(f"the nodes were not ready within {self.start_timeout_s:g} s: "
                          + "; ".join(missing))
        elif now > self.deadline_s:
            if self.phase == self.STEPPING:
                silent = [f"{node.output_topic} (from {describe(self.process(node.name))})"
                          for node in RESIM_NODES if node.output_topic in self.pending]
                sample = self.samples[self.index]
                self.fail(f"no answer within {self.answer_timeout_s:g} s to the wheel_state "
                          f"stamped {sample.stamp_ns} ns (sample {self.index + 1} of "
                          f"{len(self.samples)}) on: {', '.join(silent)}")
            else:
                self.fail(f"the recorder did not receive the RunStatus within "
                          f"{self.answer_timeout_s:g} s")

    def process(self, name: str) -> NodeProcess:
        return next(p for p in self.nodes if p.name == name)

    def fail(self, text: str) -> None:
        if not self.done.done():
            self.done.set_result(text)


# --- re-simulation: the report -------------------------------------------------------------------
def messages_by_stamp(reader: AnyReader, topic: str) -> dict[int, object]:
    """Decoded messages of ``topic`` keyed by header stamp (ns); the first of a repeated stamp."""
    result = {}
    for connection, _, data in topic_messages(reader, topic):
        result.setdefault(wire.stamp_ns(data), (connection, data))
    return {stamp: reader.deserialize(data, connection.msgtype)
            for stamp, (connection, data) in result.items()}


def compare_messages(original: dict[int, object], resim: dict[int, object]) -> dict:
    """Per-field comparison of two {stamp_ns: decoded message} maps of one topic.

    Returns {"compared": stamps on both sides, "missing_in_resim": count, "missing_in_original":
    count, "max_abs_difference": {float field: largest |resim - original| over the common stamps
    (0 for two NaNs, inf for one), None with nothing compared}, "mismatches": {bool or integer
    field: stamps where they differ}}.  The header is the pairing key and not compared.
    """
    common = sorted(original.keys() & resim.keys())
    report = {"compared": len(common),
              "missing_in_resim": len(original.keys() - resim.keys()),
              "missing_in_original": len(resim.keys() - original.keys()),
              "max_abs_difference": {}, "mismatches": {}}
    sample = next(iter(original.values() or resim.values()), None)
    if sample is None:
        return report
    for field in dataclasses.fields(sample):
        value = getattr(sample, field.name)
        if field.name == "header":
            continue
        if isinstance(value, float):
            largest = None if not common else 0.0
            for stamp in common:
                a, b = getattr(original[stamp], field.name), getattr(resim[stamp], field.name)
                if math.isnan(a) and math.isnan(b):
                    continue
                difference = abs(b - a) if not (math.isnan(a) or math.isnan(b)) else math.inf
                largest = max(largest, difference)
            report["max_abs_difference"][field.name] = largest
        elif isinstance(value, (bool, int)):
            report["mismatches"][field.name] = sum(
                getattr(original[s], field.name) != getattr(resim[s], field.name) for s in common)
    return report


def compare_bags(original: AnyReader, resim: AnyReader, topics=COMPARED_TOPICS) -> dict:
    """{topic: compare_messages(...)} of ``topics`` between two opened bags."""
    return {topic: compare_messages(messages_by_stamp(original, topic),
                                    messages_by_stamp(resim, topic)) for topic in topics}


def format_report(topics: dict) -> str:
    """The comparison as a table: one row per compared field."""
    rows = [("topic", "field", "max |diff|", "compared", "missing in resim",
             "missing in original")]
    for topic, result in topics.items():
        fields = [(name, "-" if value is None else f"{value:.3g}")
                  for name, value in result["max_abs_difference"].items()]
        fields += [(name, f"{count} differ") for name, count in result["mismatches"].items()]
        for name, text in fields or [("-", "-")]:
            rows.append((topic, name, text, str(result["compared"]),
                         str(result["missing_in_resim"]), str(result["missing_in_original"])))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(cell.ljust(width) for cell, width in zip(row, widths)).rstrip()
                     for row in rows)


# --- re-simulation: the run ----------------------------------------------------------------------
def resim_run_status(samples: list[Sample], original: object | None, bag: Path) -> RunStatus:
    """The RunStatus that ends the re-simulated nodes: the fed steps, the last fed stamp, and the
    original run's end reason."""
    status = RunStatus()
    last_ns = samples[-1].stamp_ns
    status.header.stamp = abs_graph.ns_to_stamp(last_ns)
    status.steps = len(samples)
    status.reason = RunStatus.REASON_TIME_LIMIT if original is None else int(original.reason)
    status.detail = f"re-simulation of {bag}"
    status.sim_time = last_ns * 1e-9
    return status


def resim(reader: AnyReader, bag: Path, args, ros_argv: list[str], stop: SignalStop) -> int:
    """Re-simulate the estimator, mapping and controller on the bag's wheel_state (module doc)."""
    samples, duplicates, original_status = load_feed(reader)
    if not samples:
        raise UsageError(f"{bag} has no wheel_state messages to feed")
    if args.ros_args_file is not None:
        load_user_parameters(args.ros_args_file)  # UsageError (exit 2) before any node starts
    out = prepare_out_dir(args.out, "resim")
    nodes = resim_processes(out / "logs", args.ros_args_file)
    print(f"resim: {bag} -> {out} ({len(samples)} wheel_state samples"
          f"{f', {duplicates} re-sent duplicates skipped' if duplicates else ''})", flush=True)
    gaps = feed_gaps(samples)
    if gaps:
        print(f"resim: warning: the bag's wheel_state has {len(gaps)} gap(s), the first after "
              f"{gaps[0][0]} ns up to {gaps[0][1]} ns"
              + (f" ({original_status.steps - len(samples)} of the run's {original_status.steps} "
                 "samples are missing)" if original_status is not None else "")
              + ": the nodes see an input the original nodes did not, so their outputs differ "
              "after it", file=sys.stderr, flush=True)

    rclpy.init(args=ros_argv, signal_handler_options=SignalHandlerOptions.NO)
    feeder = recorder = lockstep = None
    outcome = None
    try:
        feeder = Node("replay")
        recorder = LockstepRecorder(str(out / "bag"))
        lockstep = Lockstep(feeder, recorder, samples,
                            resim_run_status(samples, original_status, bag), nodes,
                            args.start_timeout, args.answer_timeout)
        for process in nodes:
            process.start(dict(os.environ, PYTHONUNBUFFERED="1"))
            print(f"resim: started {process.name} (pid {process.popen.pid}, log "
                  f"{process.log_path})", flush=True)
        spin_until_done(recorder, lockstep.done, stop.event)
        outcome = lockstep.done.result() if lockstep.done.done() else None
    finally:
        if recorder is not None:
            recorder.close()
            recorder.destroy_node()
        if feeder is not None:
            feeder.destroy_node()
        try:
            if lockstep is not None and lockstep.done.done() and outcome is None:
                outcome = nodes_exit_failure(nodes)
        finally:
            for process in nodes:
                if process.popen is not None:
                    process.stop()
            rclpy.try_shutdown()
            clean_shared_memory()

    interrupted = stop.signum
    report = write_report(out, bag, samples, duplicates, gaps, lockstep, nodes, outcome,
                          interrupted)
    if interrupted is not None:
        print(f"resim: interrupted by {signal.Signals(interrupted).name}; every node it started "
              "is stopped", file=sys.stderr)
        return 128 + interrupted
    if outcome is not None:
        print(f"resim: FAILED: {outcome}", file=sys.stderr)
        return EXIT_FAILED
    print(f"resim: {report['answered']} of {report['samples']} samples answered in "
          f"{report['wall_s']:.3f} s wall, {report['steps_per_s']:.0f} steps/s; report "
          f"{out / 'resim_report.json'}", flush=True)
    return EXIT_OK


def nodes_exit_failure(nodes: list[NodeProcess]) -> str | None:
    """After the RunStatus: wait for the nodes to exit; the failure text, or None if each
    exited 0 in time."""
    still_running = wait_all(nodes, NODE_EXIT_TIMEOUT_S)
    if still_running:
        return (f"{', '.join(p.name for p in still_running)} did not exit within "
                f"{NODE_EXIT_TIMEOUT_S:g} s of the RunStatus")
    failed = [p for p in nodes if p.popen.returncode != 0]
    return "; ".join(f"{describe(p)} after the RunStatus; its log ({p.log_path}) ends:\n    "
                     f"{log_tail(p)}" for p in failed) or None


def write_report(out: Path, bag: Path, samples, duplicates, gaps, lockstep, nodes, outcome,
                 interrupted) -> dict:
    """Compare the new bag with the original, print the table, write DIR/resim_report.json."""
    wall_s = 0.0
    if lockstep is not None and lockstep.stepping_s is not None:
        wall_s = (lockstep.ended_s or time.monotonic()) - lockstep.stepping_s
    answered = 0 if lockstep is None else lockstep.index
    report = {
        "original_bag": str(bag), "resim_bag": str(out / "bag"),
        "ok": outcome is None and interrupted is None, "error": outcome,
        "interrupted_by": None if interrupted is None else signal.Signals(interrupted).name,
        "samples": len(samples), "answered": answered,
        "duplicate_wheel_states_skipped": duplicates,
        "wheel_state_gaps": [list(gap) for gap in gaps],
        "unexpected_answers": 0 if lockstep is None else lockstep.unexpected_answers,
        "wall_s": wall_s, "steps_per_s": answered / wall_s if wall_s > 0 else 0.0,
        "nodes": {p.name: {"pid": p.popen.pid, "exit_code": p.popen.returncode,
                           "log": str(p.log_path)} for p in nodes if p.popen is not None},
        "topics": {},
    }
    if (out / "bag" / "metadata.yaml").is_file():
        with open_bag(Path(bag)) as original, open_bag(out / "bag") as new:
            report["topics"] = compare_bags(original, new)
        print(format_report(report["topics"]), flush=True)
    (out / "resim_report.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


# --- command line --------------------------------------------------------------------------------
#: Defaults of the options that belong to one mode only (None in the parser, so that main() can
#: tell an option given for the wrong mode).
OPTION_DEFAULTS = {"rate": 1.0, "start_offset": 0.0, "wait_for_subscribers": 0,
                   "answer_timeout": 5.0}


def non_negative_float(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def positive_float(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def parser() -> argparse.ArgumentParser:
    result = argparse.ArgumentParser(
        prog="replay.sh", description="Replay a recorded ABS run, or re-simulate the estimator, "
        "mapping and controller on its wheel_state (--resim).",
        epilog="Exit codes: 0 done (replay also after Ctrl-C; resim: every sample answered), "
        "1 failure while running, 2 bad input, 130/143 resim interrupted by SIGINT/SIGTERM.")
    result.add_argument("bag", type=Path, help="rosbag2 directory (or a single .mcap file)")
    result.add_argument("--rate", type=positive_float,
                        help="sim seconds per wall second (default 1)")
    result.add_argument("--topics", nargs="+", metavar="T",
                        help="publish only these topics (with or without the leading '/'; include "
                        "/clock for nodes on sim time)")
    result.add_argument("--loop", action="store_true",
                        help="start over at the end, until Ctrl-C (stamps then go backwards)")
    result.add_argument("--start-offset", type=non_negative_float, metavar="S",
                        help="skip the first S seconds of sim time (default 0)")
    result.add_argument("--wait-for-subscribers", type=non_negative_int, metavar="N",
                        help="before the first message, wait for N matched subscribers on "
                        "every published topic (default 0)")
    result.add_argument("--start-timeout", type=positive_float, default=30.0, metavar="S",
                        help="wall time to wait for the subscribers (replay) or for the nodes "
                        "to be up and matched (resim), s (default 30)")
    resim_group = result.add_argument_group("re-simulation")
    resim_group.add_argument("--resim", action="store_true",
                             help="feed the recorded wheel_state to fresh estimator, mapping and "
                             "controller nodes in lockstep and compare their outputs")
    resim_group.add_argument("--out", type=Path, metavar="DIR",
                             help="output directory: bag/, logs/, resim_report.json (default "
                             "runs/<timestamp>-resim)")
    resim_group.add_argument("--ros-args-file", type=Path, metavar="YAML",
                             help="ROS parameter file for the nodes (node names or /**, as for "
                             "run_stack.sh), applied after the shipped ones")
    resim_group.add_argument("--answer-timeout", type=positive_float, metavar="S",
                             help="wall time a sample waits for its answers, s (default 5)")
    return result


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    args = parser().parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    replay_only = [flag for flag, value in (
        ("--rate", args.rate), ("--topics", args.topics), ("--loop", args.loop or None),
        ("--start-offset", args.start_offset),
        ("--wait-for-subscribers", args.wait_for_subscribers)) if value is not None]
    resim_only = [flag for flag, value in (
        ("--out", args.out), ("--ros-args-file", args.ros_args_file),
        ("--answer-timeout", args.answer_timeout)) if value is not None]
    try:
        if args.resim and replay_only:
            raise UsageError(f"{', '.join(replay_only)}: not with --resim (it feeds every "
                             "wheel_state sample, in lockstep)")
        if not args.resim and resim_only:
            raise UsageError(f"{', '.join(resim_only)}: only with --resim")
        for name, default in OPTION_DEFAULTS.items():
            if getattr(args, name) is None:
                setattr(args, name, default)
        with SignalStop() as stop, open_bag(args.bag) as reader:
            if args.resim:
                return resim(reader, args.bag, args, argv, stop)
            return play(reader, args, argv, stop.event)
    except (BagError, UsageError) as error:
        print(f"replay: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
