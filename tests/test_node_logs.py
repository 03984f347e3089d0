"""abs_stack.processes.NodeProcess: what run_stack quotes from a failed node's log, and whether its
teardown hung."""

from __future__ import annotations

import pytest

from abs_stack.processes import NodeProcess

INFO = "[INFO] [1797554697.04] [estimator]: run ended (time_limit): 501 estimates"
#: A teardown watchdog dump, as abs_graph.spin's faulthandler writes it.
TEARDOWN_DUMP = """Timeout (0:00:10)!
Thread 0x00007f6b43c20540 (most recent call first):
  File "/repo/.venv/lib/python3.11/site-packages/rclpy/node.py", line 1965 in destroy_node
  File "/repo/abs_graph/spin.py", line 116 in run_node"""
TRACEBACK = """Traceback (most recent call last):
  File "/repo/abs_estimator/estimator_node.py", line 190, in on_wheel_state
    estimate = self.observer.step(msg.omega, msg.brake_pressure, dt_s)
ZeroDivisionError: float division by zero"""
ERROR = "[ERROR] [1797554697.10] [estimator]: no input on wheel_state for 5.0 s"


@pytest.mark.unit
@pytest.mark.parametrize("log, said", [
    (INFO, None),
    (f"{INFO}\n{ERROR}", "no input on wheel_state for 5.0 s"),
    (f"{INFO}\n{TRACEBACK}", "ZeroDivisionError: float division by zero"),
    (f"{INFO}\n{TEARDOWN_DUMP}", 'Timeout (0:00:10)! in File "/repo/.venv/lib/python3.11/'
                                 'site-packages/rclpy/node.py", line 1965 in destroy_node'),
    # Whichever comes last is what the node died of.
    (f"{ERROR}\n{TRACEBACK}", "ZeroDivisionError: float division by zero"),
    (f"{TRACEBACK}\n{ERROR}", "no input on wheel_state for 5.0 s"),
    ("Fatal Python error: Segmentation fault\n", "Fatal Python error: Segmentation fault"),
    ("Traceback (most recent call last):\n", "Traceback (most recent call last):"),
])
def test_the_last_thing_a_node_said_as_it_failed(tmp_path, log, said):
    node = NodeProcess("estimator", ["estimator_node"], tmp_path / "estimator.log")
    node.log_path.write_text(log + "\n")
    assert node.last_error() == said


@pytest.mark.unit
def test_a_node_without_a_log_said_nothing(tmp_path):
    assert NodeProcess("plant", ["plant_node"], tmp_path / "missing.log").last_error() is None


@pytest.mark.unit
@pytest.mark.parametrize("log, hung", [
    (INFO, False),
    (f"{INFO}\n{TEARDOWN_DUMP}", True),
    (f"{INFO}\n{TRACEBACK}", False),
    ("Fatal Python error: Segmentation fault\n", False),
])
def test_a_hung_teardown_is_told_by_its_watchdog_dump(tmp_path, log, hung):
    node = NodeProcess("estimator", ["estimator_node"], tmp_path / "estimator.log")
    node.log_path.write_text(log + "\n")
    assert node.teardown_hung() is hung
    assert NodeProcess("plant", ["plant_node"], tmp_path / "missing.log").teardown_hung() is False


@pytest.mark.unit
def test_a_hung_teardown_is_warned_of_once_with_who_and_after_what(tmp_path, capsys):
    node = NodeProcess("estimator", ["estimator_node"], tmp_path / "estimator.log")
    node.log_path.write_text(f"{INFO}\n{TEARDOWN_DUMP}\n")
    node.warn_if_teardown_hung("resim", "the RunStatus")
    node.log_path.write_text(f"{INFO}\n")
    node.warn_if_teardown_hung("resim", "the RunStatus")
    assert capsys.readouterr().err == (
        f"resim: warning: node 'estimator' hung in its rclpy teardown after the RunStatus and "
        f"was ended by its watchdog (log: {node.log_path})\n")
