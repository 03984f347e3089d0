"""Re-simulation: fresh estimator, mapping and controller fed a bag's wheel_state in lockstep,
their answers recorded and compared with the original (:mod:`abs_stack.replay`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sys
import time
from pathlib import Path

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu

from abs_graph import stamps, topology, wire
from abs_graph.gating import steady_clock
from abs_graph.qos import graph_qos
from abs_graph.signal_stop import SignalStop
from abs_graph.spin import ACK_TIMEOUT_S, DUMP_TO_EXIT_S, TEARDOWN_TIMEOUT_S, spin_until_done
from abs_msgs.msg import RunStatus, WheelState
from abs_stack.parameter_file import UsageError, load_user_parameters
from abs_stack.processes import NodeNotInstalled, NodeProcess, PDEATHSIG_PREFIX, \
    clean_shared_memory, node_executable, shipped_parameter_file, wait_all
from abs_stack.recorder import Recorder
from abs_stack.replay.bag import open_bag, topic_messages
from abs_stack.replay.compare import compare_bags, format_report
from abs_stack.replay.resim_graph import ANSWER_TOPICS, RESIM_GRAPH, RESIM_NODES, RESIM_READERS
from abs_stack.run_stack import prepare_out_dir

EXIT_OK, EXIT_FAILED = 0, 1
#: Resolution of the lockstep's watchdog (start-up matching, timeouts, dead nodes), wall s.
WATCHDOG_PERIOD_S = 0.02
#: Wall time the nodes get to exit after the RunStatus, s: their wait for acknowledgements and a
#: teardown that hangs until its watchdog ends it (abs_graph.spin), with time to spare.
NODE_EXIT_TIMEOUT_S = ACK_TIMEOUT_S + TEARDOWN_TIMEOUT_S + DUMP_TO_EXIT_S + 5.0


def resim_processes(log_dir: Path, parameter_file: Path | None,
                    feeds_imu: bool = False) -> list[NodeProcess]:
    """The three nodes (not started): installed console scripts with the shipped parameter
    files, the re-simulation's start-up match counts (:func:`abs_graph.topology.
    start_up_wiring` of :data:`RESIM_GRAPH`; with ``feeds_imu`` the feeder is the estimator's
    imu publisher, as the plant was), then the user's parameter file.
    """
    wiring = topology.start_up_wiring(RESIM_GRAPH)
    if feeds_imu:
        wiring[topology.ESTIMATOR.name][
            topology.ESTIMATOR.subscribes[topology.IMU.name]] = 1
    processes = []
    for resim_node in RESIM_NODES:
        node = resim_node.node
        try:
            executable = node_executable(node)
        except NodeNotInstalled as error:
            raise UsageError(str(error)) from error
        argv = [*PDEATHSIG_PREFIX, sys.executable, str(executable), "--ros-args",
                "--params-file", str(shipped_parameter_file(node))]
        for parameter, count in wiring[node.name].items():
            argv += ["-p", f"{parameter}:={count}"]
        if parameter_file is not None:
            argv += ["--params-file", str(parameter_file)]
        processes.append(NodeProcess(node.name, argv, log_dir / f"{node.name}.log"))
    return processes


# --- re-simulation: the feed and the lockstep ----------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Sample:
    """One fed step: the recorded wheel_state, and the /clock and imu of its stamp (serialised;
    None where the bag has none).
    """

    stamp_ns: int
    wheel_state: bytes
    clock: bytes | None
    imu: bytes | None = None


def _first_by_stamp(reader: AnyReader, topic: str) -> dict[int, bytes]:
    """stamp ns -> the first serialised message of ``topic`` with that stamp."""
    messages: dict[int, bytes] = {}
    for _, _, data in topic_messages(reader, topic):
        messages.setdefault(wire.stamp_ns(data), data)
    return messages


def load_feed(reader: AnyReader) -> tuple[list[Sample], int, object | None]:
    """The bag's wheel_state samples in recorded order, each with the /clock and the imu of its
    stamp.

    A sample repeating the previous stamp (the plant's re-send of an unanswered step) is skipped:
    the nodes drop duplicates, so it would never be answered.  Returns (samples, skipped
    duplicates, the bag's first RunStatus decoded or None).
    """
    clocks = _first_by_stamp(reader, topology.CLOCK.name)
    imus = _first_by_stamp(reader, "/" + topology.IMU.name)
    samples, duplicates = [], 0
    for _, _, data in topic_messages(reader, "/" + topology.WHEEL_STATE.name):
        stamp_ns = wire.stamp_ns(data)
        if samples and samples[-1].stamp_ns == stamp_ns:
            duplicates += 1
            continue
        samples.append(Sample(stamp_ns, data, clocks.get(stamp_ns), imus.get(stamp_ns)))
    run_status = None
    for connection, _, data in topic_messages(reader, "/" + topology.RUN_STATUS.name):
        run_status = reader.deserialize(data, connection.msgtype)
        break
    return samples, duplicates, run_status


def feed_gaps(samples: list[Sample]) -> list[tuple[int, int]]:
    """(stamp before, stamp after) of every step between consecutive samples that is longer than
    the shortest one (the sample period): samples the recording lost.  A gap makes the nodes see
    a different input sequence than the original nodes did, so outputs after it differ.
    """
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
        qos = graph_qos()
        self.feeder = feeder
        self.recorder = recorder
        self.samples = samples
        self.run_status = run_status
        self.nodes = nodes
        self.answer_timeout_s = answer_timeout_s
        self.clock_pub = feeder.create_publisher(Clock, topology.CLOCK.name, qos)
        self.wheel_pub = feeder.create_publisher(WheelState, topology.WHEEL_STATE.name, qos)
        self.status_pub = feeder.create_publisher(RunStatus, topology.RUN_STATUS.name, qos)
        self.imu_pub = feeder.create_publisher(Imu, topology.IMU.name, qos)
        self.feeds_clock = any(sample.clock is not None for sample in samples)
        self.feeds_imu = any(sample.imu is not None for sample in samples)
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
        recorder.create_timer(WATCHDOG_PERIOD_S, self.watchdog, clock=steady_clock())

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
            missing.append(f"{topology.CLOCK.name}: the recorder is not matched")
        imu_readers = topology.subscribers_of(topology.IMU.name, RESIM_GRAPH)
        if self.feeds_imu and self.imu_pub.get_subscription_count() < len(imu_readers):
            missing.append(f"{self.imu_pub.topic_name}: {self.imu_pub.get_subscription_count()} "
                           f"of {len(imu_readers)} readers matched")
        for node in RESIM_NODES:
            subscription, _ = self.recorder.subscriptions_by_topic[node.output_topic]
            if subscription.get_publisher_count() < 1:
                missing.append(f"{node.output_topic}: no publisher matched ({node.name} not up)")
            elif node.name not in self.subscribed_nodes("/" + topology.WHEEL_STATE.name):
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
        if sample.imu is not None:
            self.imu_pub.publish(sample.imu)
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
        elif self.phase == self.ENDING and topic == topology.RUN_STATUS.name:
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
                    f"{p.describe()} ended before the re-simulation did; its log "
                    f"({p.log_path}) ends:\n    {p.log_tail()}" for p in dead))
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
                silent = [f"{node.output_topic} (from {self.process(node.name).describe()})"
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


def resim_run_status(samples: list[Sample], original: object | None, bag: Path) -> RunStatus:
    """The RunStatus that ends the re-simulated nodes: the fed steps, the last fed stamp, and the
    original run's end reason.
    """
    status = RunStatus()
    last_ns = samples[-1].stamp_ns
    status.header.stamp = stamps.ns_to_stamp(last_ns)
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
    nodes = resim_processes(out / "logs", args.ros_args_file,
                            feeds_imu=any(sample.imu is not None for sample in samples))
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
    exited 0 in time.
    """
    still_running = wait_all(nodes, NODE_EXIT_TIMEOUT_S)
    if still_running:
        return (f"{', '.join(p.name for p in still_running)} did not exit within "
                f"{NODE_EXIT_TIMEOUT_S:g} s of the RunStatus")
    for process in nodes:
        process.warn_if_teardown_hung("resim", "the RunStatus")
    failed = [p for p in nodes if p.popen.returncode != 0]
    return "; ".join(f"{p.describe()} after the RunStatus; its log ({p.log_path}) ends:\n    "
                     f"{p.log_tail()}" for p in failed) or None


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
