"""Run summary: a bag read into arrays (abs_stack.bag_reader), the run's metrics
(abs_stack.runs.metrics) and the summary line and file (abs_stack.summary).

The bags are synthetic (tests/support/synthetic_bags.py): a made-up trajectory written with
rosbags the way the recorder writes (rosbag2 v9, MCAP, zstd chunks), so every metric has an
answer known from the construction.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from abs_plant.road import RoadSegment, Scenario
from abs_stack.bag_reader import BagError, read_run
from abs_stack.runs.data import PER_STEP_SERIES
from abs_stack.runs.metrics import summarize
from abs_stack.runs.stops import ideal_stop
from abs_stack.summary import summary_line, write_summary
from support.synthetic_bags import (LAST_FAST_K, LOCKED_K, PERIOD_NS, ROAD_CHANGE_K, SCENARIO,
                                    SLIP_REFERENCE, SLIP_RIPPLE, STEPS, V0_M_S, run_messages,
                                    synthetic_run, write_bag, write_bag_without_estimator,
                                    write_synthetic_bag)

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def synthetic_bag(tmp_path_factory):
    return write_synthetic_bag(tmp_path_factory.mktemp("synthetic") / "bag")


@pytest.fixture(scope="module")
def synthetic_summary(synthetic_bag):
    return summarize(read_run(synthetic_bag), SCENARIO, wall_s=2.0)


@pytest.mark.unit
def test_read_run_gives_the_arrays_written(synthetic_bag):
    arrays = synthetic_run()
    run = read_run(synthetic_bag)
    for name in PER_STEP_SERIES:
        np.testing.assert_array_equal(getattr(run, name).stamp_ns, arrays["stamp_ns"])
    np.testing.assert_array_equal(run.plant_state.time_s, np.arange(STEPS) / 1000)
    np.testing.assert_array_equal(run.plant_state.distance_m, arrays["plant_state.distance"])
    np.testing.assert_array_equal(run.wheel_state.omega_rad_s, arrays["wheel_state.omega"])
    np.testing.assert_array_equal(run.road_estimate.valid, arrays["road_estimate.valid"])
    assert run.road_estimate.valid.dtype == bool
    np.testing.assert_array_equal(run.brake_command.pressure_rate_bar_s,
                                  arrays["brake_command.pressure_rate"])
    assert run.run_end.steps == STEPS and run.run_end.reason == "stopped"
    assert run.topics["wheel_state"] == "/wheel_state"


@pytest.mark.unit
def test_stop_time_distance_and_locked_time(synthetic_summary):
    stop_s = 2.438  # first sample with 20 - 8 t <= 0.5
    assert synthetic_summary["stop_time_s"] == pytest.approx(stop_s, abs=1e-12)
    assert synthetic_summary["stop_distance_m"] == pytest.approx(20 * stop_s - 4 * stop_s ** 2,
                                                                 abs=1e-9)
    assert synthetic_summary["locked_time_s"] == pytest.approx(len(LOCKED_K) * 1e-3, abs=1e-12)
    ideal = ideal_stop(SCENARIO)
    assert synthetic_summary["ideal_stop_distance_m"] == ideal.stop_distance_m
    assert synthetic_summary["ideal_stop_time_s"] == ideal.stop_time_s
    assert synthetic_summary["stop_distance_ratio"] == pytest.approx(
        synthetic_summary["stop_distance_m"] / ideal.stop_distance_m, rel=1e-12)


@pytest.mark.unit
def test_slip_rms_skips_the_first_0_2_s_and_slow_samples(synthetic_summary):
    # Judged: k = 200 .. 2124 (1925 samples): 200 locked (error 0.9), the rest +-0.02.
    judged = LAST_FAST_K - 200 + 1
    locked = len(LOCKED_K)
    expected = math.sqrt((locked * 0.9 ** 2 + (judged - locked) * SLIP_RIPPLE ** 2) / judged)
    assert synthetic_summary["braking_onset_s"] == 0.0
    assert synthetic_summary["slip_rms_samples"] == judged
    assert synthetic_summary["slip_rms_error"] == pytest.approx(expected, rel=1e-9)


@pytest.mark.unit
def test_braking_onset_is_the_first_positive_command_or_pressure(tmp_path):
    arrays = synthetic_run()
    k = np.arange(STEPS)
    arrays["brake_command.pressure_rate"] = np.where(k >= 300, 2000.0, 0.0)
    arrays["plant_state.brake_pressure"] = np.where(k > 300, 10.0, 0.0)
    arrays["plant_state.slip_ratio"][k < 500] = 0.7   # the 0.2 s after the onset at 0.3 s
    summary = summarize(read_run(write_synthetic_bag(tmp_path / "bag", arrays)), SCENARIO)
    assert summary["braking_onset_s"] == 0.3
    assert summary["slip_rms_samples"] == LAST_FAST_K - 500 + 1
    judged = arrays["plant_state.slip_ratio"][500:LAST_FAST_K + 1] - SLIP_REFERENCE
    assert summary["slip_rms_error"] == pytest.approx(np.sqrt(np.mean(judged ** 2)), rel=1e-12)


@pytest.mark.unit
def test_theta_hat_settling_per_road_segment(synthetic_summary):
    assert synthetic_summary["theta_hat_settling_s"] == pytest.approx([0.151, 0.300], abs=1e-12)
    first, second = synthetic_summary["road_segments"]
    assert (first["theta"], first["entered_s"]) == (0.425, 0.0)
    assert (second["theta"], second["entered_s"]) == (8.0, ROAD_CHANGE_K / 1000)
    assert second["entered_distance_m"] == pytest.approx(10.0, abs=0.01)
    assert synthetic_summary["theta_hat_final"] == 1.0
    assert synthetic_summary["theta_hat_final_valid"] is True


@pytest.mark.unit
def test_theta_hat_that_leaves_the_band_at_the_end_never_settled(tmp_path):
    arrays = synthetic_run()
    arrays["road_estimate.theta_hat"][LAST_FAST_K] = 8.0 * 1.2  # the last judged sample
    summary = summarize(read_run(write_synthetic_bag(tmp_path / "bag", arrays)), SCENARIO)
    assert summary["theta_hat_settling_s"] == [pytest.approx(0.151, abs=1e-12), None]


@pytest.mark.unit
def test_steps_counts_and_speed(synthetic_summary):
    assert synthetic_summary["steps"] == STEPS
    assert synthetic_summary["end_reason"] == "stopped"
    assert synthetic_summary["wall_s"] == 2.0
    assert synthetic_summary["steps_per_s"] == STEPS / 2.0
    expected = {f"/{name}": STEPS for name in PER_STEP_SERIES} | {"/run_status": 1}
    assert synthetic_summary["topic_counts"] == expected
    assert synthetic_summary["topics_not_matching_steps"] == []


@pytest.mark.unit
def test_a_lost_message_shows_in_the_counts_and_pairing_skips_it(tmp_path):
    messages = run_messages(synthetic_run())
    ros_type, items = messages["/slip_reference"]
    messages["/slip_reference"] = (ros_type, items[:1500] + items[1501:])
    summary = summarize(read_run(write_bag(tmp_path / "bag", messages)), SCENARIO)
    assert summary["topic_counts"]["/slip_reference"] == STEPS - 1
    assert summary["topics_not_matching_steps"] == ["/slip_reference"]
    assert summary["slip_rms_samples"] == LAST_FAST_K - 200  # one judged sample fewer


@pytest.mark.unit
def test_summary_line(synthetic_summary):
    ideal = synthetic_summary["ideal_stop_distance_m"]
    ratio = synthetic_summary["stop_distance_m"] / ideal
    assert summary_line(synthetic_summary) == (
        f"synthetic: stopped in 2.44 s / 25.0 m (ideal {ideal:.1f} m, {ratio:.2f}x), "
        f"slip RMS {synthetic_summary['slip_rms_error']:.3f}, locked 0.20 s, theta_hat 1.000, "
        "2439 steps, 1220 steps/s")


@pytest.mark.unit
def test_write_summary_sorted_keys_and_nan_as_null(tmp_path, synthetic_summary):
    summary = dict(synthetic_summary, wall_s=float("nan"), steps_per_s=float("inf"))
    path = write_summary(tmp_path, summary)
    assert path == tmp_path / "summary.json"
    text = path.read_text()
    loaded = json.loads(text)
    assert loaded["wall_s"] is None and loaded["steps_per_s"] is None
    assert loaded["stop_distance_m"] == synthetic_summary["stop_distance_m"]  # floats as is
    assert list(loaded) == sorted(loaded)
    assert list(loaded["road_segments"][0]) == sorted(loaded["road_segments"][0])
    for key in ("scenario", "stop_time_s", "stop_distance_m", "ideal_stop_distance_m",
                "locked_time_s", "slip_rms_error", "theta_hat_final", "steps", "wall_s",
                "steps_per_s"):
        assert key in loaded


@pytest.mark.unit
def test_missing_topics_give_empty_arrays_and_null_metrics(tmp_path):
    arrays = synthetic_run()
    k = np.arange(STEPS)
    arrays["plant_state.brake_pressure"] = np.where(k >= 250, 5.0, 0.0)
    bag = write_synthetic_bag(tmp_path / "bag", arrays,
                              topics=("clock", "wheel_state", "plant_state"))
    run = read_run(bag)
    for name in ("road_estimate", "slip_reference", "brake_command"):
        assert len(getattr(run, name)) == 0 and getattr(run, name).stamp_ns.dtype == np.int64
    assert run.road_estimate.theta_hat.shape == (0,) and run.run_end is None
    # No imu topic (a bag recorded before the accelerometer existed): no series, no error.
    assert run.imu is None and "imu" not in run.topics
    summary = summarize(run, SCENARIO)
    assert summary["stop_time_s"] == pytest.approx(2.438, abs=1e-12)
    assert summary["braking_onset_s"] == 0.25          # from the pressure alone
    assert summary["slip_rms_error"] is None and summary["slip_rms_samples"] == 0
    assert summary["theta_hat_final"] is None
    assert summary["theta_hat_settling_s"] == [None, None]
    assert summary["steps"] == STEPS                    # the plant_state count
    assert summary["end_reason"] is None
    assert summary["topics_not_matching_steps"] == ["brake_command", "road_estimate",
                                                    "slip_reference", "speed_estimate"]
    assert "steps/s" not in summary_line(summary) and "slip RMS n/a" in summary_line(summary)


@pytest.mark.unit
def test_a_bag_without_plant_state_has_no_stop_metrics(tmp_path):
    bag = write_synthetic_bag(tmp_path / "bag", topics=("wheel_state", "road_estimate"))
    summary = summarize(read_run(bag), SCENARIO)
    assert summary["stop_time_s"] is None and summary["locked_time_s"] is None
    assert summary["road_segments"] == [] and summary["theta_hat_final"] == 1.0
    assert summary["steps"] == 0
    assert "n/a" in summary_line(summary)


@pytest.mark.unit
def test_a_bag_without_estimator(tmp_path):
    run = read_run(write_bag_without_estimator(tmp_path / "bag"))
    assert len(run.road_estimate) == 0 and len(run.slip_reference) == 0
    assert len(run.plant_state) == run.run_end.steps == STEPS
    summary = summarize(run, SCENARIO)
    assert summary["slip_rms_error"] is None and summary["theta_hat_final"] is None
    assert summary["topics_not_matching_steps"] == ["/road_estimate", "/slip_reference",
                                                    "/speed_estimate"]
    assert summary["stop_time_s"] == pytest.approx(2.438, abs=1e-12)
    assert summary["locked_time_s"] == pytest.approx(0.2, abs=1e-12)  # from the plant alone
    assert summary["ideal_stop_distance_m"] == ideal_stop(SCENARIO).stop_distance_m


@pytest.mark.unit
def test_topics_under_a_namespace(tmp_path):
    run = read_run(write_synthetic_bag(tmp_path / "bag", namespace="/car1"))
    assert run.topics["wheel_state"] == "/car1/wheel_state" and run.topics["clock"] == "/clock"
    assert len(run.wheel_state) == STEPS and run.run_end.steps == STEPS


@pytest.mark.unit
def test_two_namespaces_need_the_namespace_argument(tmp_path):
    arrays = synthetic_run()
    other = dict(arrays, **{"plant_state.vehicle_speed": arrays["plant_state.vehicle_speed"] + 1})
    messages = run_messages(arrays, namespace="/car1", topics=("clock", "plant_state"))
    messages.update(run_messages(other, namespace="/car2", topics=("plant_state",)))
    bag = write_bag(tmp_path / "bag", messages)
    with pytest.raises(BagError, match=r"/car1/plant_state, /car2/plant_state.*namespace"):
        read_run(bag)
    run = read_run(bag, namespace="car2")
    np.testing.assert_array_equal(run.plant_state.vehicle_speed_m_s,
                                  other["plant_state.vehicle_speed"])
    assert len(run.clock) == STEPS


@pytest.mark.unit
def test_a_re_sent_sample_is_read_once(tmp_path):
    """The plant re-sends the sample it waits on after command_timeout_s (the same message): a
    CI run whose mapping was killed had one, and its summary failed on the repeated stamp."""
    arrays = synthetic_run()
    messages = run_messages(arrays, topics=("wheel_state", "plant_state"))
    for topic in ("/wheel_state", "/plant_state"):
        ros_type, items = messages[topic]
        messages[topic] = (ros_type, items[:11] + [items[10], items[10]] + items[11:])
    run = read_run(write_bag(tmp_path / "bag", messages))
    np.testing.assert_array_equal(run.wheel_state.stamp_ns, arrays["stamp_ns"])
    np.testing.assert_array_equal(run.plant_state.distance_m, arrays["plant_state.distance"])
    assert run.topic_counts["/wheel_state"] == STEPS + 2


@pytest.mark.unit
def test_a_repeated_stamp_with_other_values_is_an_error(tmp_path):
    messages = run_messages(synthetic_run(), topics=("wheel_state",))
    ros_type, items = messages["/wheel_state"]
    stamp_ns, message = items[10]
    changed = type(message)(header=message.header, omega=message.omega + 1.0,
                            brake_pressure=message.brake_pressure,
                            vehicle_speed=message.vehicle_speed)
    messages["/wheel_state"] = (ros_type, items[:11] + [(stamp_ns, changed)] + items[11:])
    bag = write_bag(tmp_path / "bag", messages)
    with pytest.raises(BagError, match=r"/wheel_state.*message 11 \(stamp 10000000 ns\) repeats "
                                       r"10000000 ns with another omega_rad_s"):
        read_run(bag)


@pytest.mark.unit
def test_stamps_going_backwards_are_an_error(tmp_path):
    # A looped replay recorded with receive times as log times: the stamps restart at 0.
    messages = run_messages(synthetic_run(), topics=("plant_state",))
    ros_type, items = messages["/plant_state"]
    looped = items[:50] + [(50 * PERIOD_NS + ns, message) for ns, message in items[:10]]
    messages["/plant_state"] = (ros_type, looped)
    bag = write_bag(tmp_path / "bag", messages)
    expected = r".*/plant_state.*message 50 \(stamp 0 ns\) goes back from 49000000 ns"
    with pytest.raises(BagError, match=re.escape(str(bag)) + expected):
        read_run(bag)


@pytest.mark.unit
def test_a_graph_topic_of_the_wrong_type_is_an_error(tmp_path):
    messages = run_messages(synthetic_run(), topics=("slip_reference",))
    messages["/wheel_state"] = messages.pop("/slip_reference")
    with pytest.raises(BagError, match="/wheel_state has type abs_msgs/msg/SlipReference"):
        read_run(write_bag(tmp_path / "bag", messages))


@pytest.mark.unit
def test_missing_bag_path(tmp_path):
    with pytest.raises(BagError, match=re.escape(f"{tmp_path / 'none'}: no such bag directory")):
        read_run(tmp_path / "none")


@pytest.mark.unit
def test_a_file_is_not_a_bag(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("not a bag")
    with pytest.raises(BagError, match=re.escape(f"{path}: not a bag directory")):
        read_run(path)


@pytest.mark.unit
def test_a_directory_without_metadata_is_not_a_bag(tmp_path, synthetic_bag):
    bag = tmp_path / "bag"
    shutil.copytree(synthetic_bag, bag)
    (bag / "metadata.yaml").unlink()
    expected = f"{bag}: not a rosbag2 bag: metadata.yaml is missing"
    with pytest.raises(BagError, match=re.escape(expected)):
        read_run(bag)


@pytest.mark.unit
def test_a_truncated_mcap_is_an_error(tmp_path, synthetic_bag):
    bag = tmp_path / "bag"
    shutil.copytree(synthetic_bag, bag)
    (mcap,) = bag.glob("*.mcap")
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) // 2])
    with pytest.raises(BagError, match=re.escape(f"{bag}: cannot read the bag (") + ".*truncated"):
        read_run(bag)


@pytest.mark.unit
def test_a_scenario_that_is_not_the_recorded_one_is_refused(synthetic_bag):
    run = read_run(synthetic_bag)
    dry = Scenario(name="dry", road=(RoadSegment(0.0, 0.425),), initial_speed_m_s=V0_M_S)
    with pytest.raises(ValueError, match=r"theta \[0.425, 8.0\] is not that of scenario 'dry'"):
        summarize(run, dry)
    faster = Scenario(name="fast", road=SCENARIO.road, initial_speed_m_s=33.33)
    with pytest.raises(ValueError, match="v0 20.0 m/s is not that of scenario 'fast'"):
        summarize(run, faster)


@pytest.mark.unit
def test_series_follow_the_graph_description_and_the_messages():
    """One series per per-step topic of abs_graph.topology, each field a field of its message."""
    import importlib

    from abs_graph import topology
    from abs_stack.recorder import PER_STEP_TOPICS
    from abs_stack.runs.data import MESSAGE_FIELDS
    assert list(PER_STEP_SERIES) == [t.leaf for t in topology.per_step_topics()]
    assert PER_STEP_TOPICS == tuple(t.name for t in topology.per_step_topics())
    for topic in topology.per_step_topics():
        package, _, name = topic.ros_type.split("/")
        message = getattr(importlib.import_module(f"{package}.msg"), name)
        assert PER_STEP_SERIES[topic.leaf][0] == topic.ros_type
        fields = message.get_fields_and_field_types()
        for _, message_field, _ in MESSAGE_FIELDS[topic.leaf]:
            # A path into the message (linear_acceleration.x, ..._covariance[0]): its first
            # component is a field of the message.
            assert re.split(r"[.\[]", message_field)[0] in fields, (topic.name, message_field)


def _cli(*args):
    """The summary command in a fresh process, with this process's environment (env.sh's)."""
    return subprocess.run([sys.executable, "-m", "abs_stack.summary", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.graph
def test_cli_prints_the_line_and_writes_json(tmp_path, synthetic_bag, synthetic_summary):
    scenario_file = tmp_path / "synthetic.yaml"
    scenario_file.write_text("name: synthetic\nv0: 20.0\nroad:\n  - {from_x: 0.0, theta: 0.425}\n"
                             "  - {from_x: 10.0, theta: 8.0}\n")
    out = tmp_path / "out.json"
    result = _cli(synthetic_bag, "--scenario", scenario_file, "--json", out, "--wall-s", "2")
    assert result.returncode == 0, result.stderr
    assert result.stdout == summary_line(synthetic_summary) + "\n"
    assert json.loads(out.read_text())["slip_rms_error"] == synthetic_summary["slip_rms_error"]


@pytest.mark.graph
def test_cli_bad_bag_and_bad_scenario_exit_2(tmp_path, synthetic_bag):
    result = _cli(tmp_path / "none", "--scenario", "dry")
    assert result.returncode == 2 and f"{tmp_path / 'none'}: no such bag" in result.stderr
    result = _cli(synthetic_bag, "--scenario", "tarmac")
    assert result.returncode == 2 and "unknown scenario 'tarmac'" in result.stderr
