"""The estimator node in its own process (docs/design.md §6): exactly one road_estimate per
wheel_state, stamped with it and equal to the offline core's answer; NaN input answered with the
held estimate and valid = false; a duplicate stamp dropped; a stamp going backwards resets the
observer; exit 0 on run_status; the parameter descriptors and the shipped YAML."""

from __future__ import annotations

import functools
import math

import pytest
import yaml

from support.ros_harness import REPO

PACKAGE = ("abs_estimator", "estimator_node")
CONFIG = REPO / "abs_estimator" / "config" / "estimator.yaml"
PERIOD_NS = 1_000_000
SAMPLES = 300


@functools.lru_cache(maxsize=None)
def dry_samples():
    """(omega, P) of the first samples of the offline dry run (brake onset at t = 0)."""
    from abs_estimator.accuracy import offline_run
    run = offline_run("dry")
    return list(zip(run.trajectory.measured_omega_rad_s[:SAMPLES].tolist(),
                    run.trajectory.brake_pressure_bar[:SAMPLES].tolist()))


def offline_estimates(samples, period_s=PERIOD_NS * 1e-9):
    from abs_estimator.observer import ThetaObserver
    observer = ThetaObserver()
    return [observer.step(omega, pressure, 0.0 if k == 0 else period_s)
            for k, (omega, pressure) in enumerate(samples)]


class EstimatorLink:
    """Probe side of a running estimator: send one wheel_state, wait for its road_estimate."""

    def __init__(self, graph, args=()):
        from abs_msgs.msg import RoadEstimate, WheelState
        self.graph = graph
        self.process = graph.start(PACKAGE, ["--ros-args", "--params-file", str(CONFIG), *args])
        self.wheel_type = WheelState
        self.publisher = graph.publisher(WheelState, "wheel_state")
        subscription, self.received = graph.collect(RoadEstimate, "road_estimate")
        graph.wait_for_subscribers(self.publisher, 1, timeout=30.0)
        graph.wait_for_publishers(subscription, 1, timeout=30.0)

    def send(self, stamp_ns, omega, pressure, expect_answer=True):
        from abs_graph import stamps
        msg = self.wheel_type()
        msg.header.stamp = stamps.ns_to_stamp(stamp_ns)
        msg.omega, msg.brake_pressure, msg.vehicle_speed = omega, pressure, -1.0
        before = len(self.received)
        self.publisher.publish(msg)
        if expect_answer:
            self.graph.spin_until(lambda: len(self.received) > before, timeout=10.0,
                                  what=f"road_estimate for {stamp_ns} ns")
            return self.received[-1]
        return None


def stamp_ns(msg):
    from abs_graph import stamps
    return stamps.stamp_to_ns(msg.header.stamp)


@pytest.mark.graph
def test_one_estimate_per_sample_with_its_stamp_equal_to_the_offline_core(ros_graph):
    link = EstimatorLink(ros_graph)
    samples = dry_samples()
    expected = offline_estimates(samples)
    for k, (omega, pressure) in enumerate(samples):
        link.send(k * PERIOD_NS, omega, pressure)
    assert [stamp_ns(m) for m in link.received] == [k * PERIOD_NS for k in range(SAMPLES)]
    for msg, want in zip(link.received, expected):
        # Bit for bit: lockstep and offline replay run the same core on the same (omega, P, dt).
        assert (msg.theta_hat, msg.vehicle_speed_hat, msg.valid) == \
            (want.theta_hat, want.vehicle_speed_hat_m_s, want.valid)
    assert any(m.valid for m in link.received), "300 ms of braking make the estimate valid"
    assert ros_graph.stop(link.process) == 0


@pytest.mark.graph
def test_an_adaptation_gain_set_while_running_changes_the_next_estimate_as_in_the_core(
        ros_graph):
    from abs_estimator.estimator_node import parameter_table
    from abs_estimator.observer import ThetaObserver, observer_parameters
    link = EstimatorLink(ros_graph)
    samples = dry_samples()
    change = {"adaptation_gain": 3600.0}
    retuned, untouched = ThetaObserver(), ThetaObserver()
    defaults = {row[0]: row[1] for row in parameter_table()}
    expected, unchanged = [], []
    for k, (omega, pressure) in enumerate(samples):
        if k == 100:
            (result,) = ros_graph.set_parameters("estimator", change)
            assert result.successful, result.reason
            retuned.retune(observer_parameters({**defaults, **change}))
        link.send(k * PERIOD_NS, omega, pressure)
        dt_s = 0.0 if k == 0 else PERIOD_NS * 1e-9
        expected.append(retuned.step(omega, pressure, dt_s).theta_hat)
        unchanged.append(untouched.step(omega, pressure, dt_s).theta_hat)
    assert [m.theta_hat for m in link.received] == expected
    # Sample 100 is the first integrated with the new gain: the estimate adapts faster from it.
    assert expected[:100] == unchanged[:100]
    assert all(a != b for a, b in zip(expected[100:], unchanged[100:]))
    for name, value in {"theta_min": 0.5, "substeps": 20, "brake_gain_nm_per_bar": 20.0,
                        "expected_subscribers": 0}.items():
        (result,) = ros_graph.set_parameters("estimator", {name: value})
        assert not result.successful and name in result.reason, (name, result.reason)
    assert ros_graph.stop(link.process) == 0


@pytest.mark.graph
def test_the_input_watchdog_ends_the_node_only_after_its_inputs_stopped(ros_graph):
    import time
    link = EstimatorLink(ros_graph, ["-p", "input_timeout_s:=0.5"])
    link.process.expected_exit = True
    quiet_until = time.monotonic() + 1.5  # nothing yet: the watchdog waits for a first input
    while time.monotonic() < quiet_until:
        ros_graph.spin_once(0.05)
    assert link.process.alive()
    for k, (omega, pressure) in enumerate(dry_samples()[:3]):
        link.send(k * PERIOD_NS, omega, pressure)
    stopped_at = time.monotonic()
    assert link.process.wait(timeout=10.0) == 1
    assert time.monotonic() - stopped_at >= 0.5
    assert "no input on wheel_state for" in link.process.stderr()


@pytest.mark.graph
def test_nan_input_is_answered_with_the_held_estimate_not_valid(ros_graph):
    link = EstimatorLink(ros_graph)
    samples = dry_samples()
    bad = {250: (math.nan, None), 251: (None, math.inf), 260: (-math.inf, math.nan)}
    for k, (omega, pressure) in enumerate(samples[:270]):
        if k in bad:
            omega = bad[k][0] if bad[k][0] is not None else omega
            pressure = bad[k][1] if bad[k][1] is not None else pressure
        link.send(k * PERIOD_NS, omega, pressure)
    out = link.received
    assert len(out) == 270
    assert out[249].valid
    for k in bad:
        assert not out[k].valid
        assert math.isfinite(out[k].theta_hat) and math.isfinite(out[k].vehicle_speed_hat)
    assert out[250].theta_hat == out[251].theta_hat == out[249].theta_hat
    assert out[260].theta_hat == out[259].theta_hat
    # The node carries on: the next good samples are accepted again and the estimate is sane.
    assert all(math.isfinite(m.theta_hat) for m in out)
    assert abs(out[-1].theta_hat - 0.425) / 0.425 < 0.05
    assert ros_graph.stop(link.process) == 0
    assert link.process.stderr().count("rejected wheel_state") + \
        link.process.stdout().count("rejected wheel_state") == 1, "logged once"


@pytest.mark.graph
def test_duplicate_stamp_is_dropped_and_a_backwards_stamp_resets(ros_graph):
    link = EstimatorLink(ros_graph)
    samples = dry_samples()[:120]
    for k, (omega, pressure) in enumerate(samples):
        link.send(k * PERIOD_NS, omega, pressure)
    first_pass = list(link.received)
    # A duplicate of the last sample: no answer; the next sample gets exactly one.
    link.send(119 * PERIOD_NS, *samples[119], expect_answer=False)
    link.send(120 * PERIOD_NS, *dry_samples()[120])
    assert [stamp_ns(m) for m in link.received[-2:]] == [119 * PERIOD_NS, 120 * PERIOD_NS]
    assert len(link.received) == 121
    # Looped replay: back to t = 0 resets the observer, so the second pass equals the first.
    for k, (omega, pressure) in enumerate(samples):
        link.send(k * PERIOD_NS, omega, pressure)
    second_pass = link.received[121:]
    assert [(stamp_ns(m), m.theta_hat, m.vehicle_speed_hat, m.valid) for m in second_pass] == \
        [(stamp_ns(m), m.theta_hat, m.vehicle_speed_hat, m.valid) for m in first_pass]
    assert ros_graph.stop(link.process) == 0


@pytest.mark.graph
def test_bytes_that_do_not_decode_are_dropped_and_logged_once(ros_graph):
    # The nodes take raw bytes (abs_graph.wire); a publisher writing a wrong layout is the only
    # source of such bytes.  They get no answer, the node stays up and answers the next sample.
    link = EstimatorLink(ros_graph)
    samples = dry_samples()
    link.send(0, *samples[0])
    for garbage in (b"\x00\x01\x00\x00\x01", b"\x00\x07\x00\x00" + bytes(40)):
        link.publisher.publish(garbage)
    link.send(PERIOD_NS, *samples[1])
    assert [stamp_ns(m) for m in link.received] == [0, PERIOD_NS]
    assert link.process.alive
    assert ros_graph.stop(link.process) == 0
    logs = link.process.stderr() + link.process.stdout()
    assert logs.count("does not decode") == 1, logs
    assert "WheelState" in logs


@pytest.mark.graph
def test_exits_0_on_run_status(ros_graph):
    from abs_msgs.msg import RunStatus
    link = EstimatorLink(ros_graph)
    link.send(0, 133.33, 0.0)
    status_pub = ros_graph.publisher(RunStatus, "run_status")
    ros_graph.wait_for_subscribers(status_pub, 1, timeout=30.0)
    link.process.expected_exit = True
    status = RunStatus(reason=RunStatus.REASON_STOPPED, detail="stopped", steps=1)
    status_pub.publish(status)
    assert link.process.wait(timeout=20.0) == 0, link.process.logs()
    assert "run ended" in link.process.stdout() + link.process.stderr()


@pytest.mark.graph
@pytest.mark.parametrize("override", ["theta_min:=20.0", "adaptation_gain:=-1.0",
                                      "brake_gain_nm_per_bar:=0.0"])
def test_a_bad_parameter_stops_the_node_with_exit_2(ros_graph, override):
    process = ros_graph.start(PACKAGE, ["--ros-args", "-p", override])
    process.expected_exit = True
    assert process.wait(timeout=30.0) == 2, process.logs()
    assert override.split(":=")[0] in process.stderr()


@pytest.mark.unit
def test_parameters_cover_every_observer_field_and_the_yaml_holds_the_defaults():
    from dataclasses import fields

    from abs_estimator import estimator_node
    from abs_estimator.observer import ObserverParameters

    assert ([name for name, _, _ in estimator_node.OBSERVER_PARAMETERS]
            == [f.name for f in fields(ObserverParameters)])
    assert ([name for name, _, _ in estimator_node.VEHICLE_PARAMETERS]
            == list(estimator_node.OBSERVER_VEHICLE_FIELDS)), "every field the model uses"

    table = estimator_node.parameter_table()
    for name, default, description, _ in table:
        assert description, name
    shipped = yaml.safe_load(CONFIG.read_text())["estimator"]["ros__parameters"]
    flat = {k: v for k, v in shipped.items() if k not in ("tire", "fusion")}
    for group in ("tire", "fusion"):
        flat.update({f"{group}.{k}": v for k, v in shipped[group].items()})
    assert flat == {name: default for name, default, _, _ in table}
