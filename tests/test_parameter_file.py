"""A run's parameters from the user (abs_stack.parameter_file): a parameter no node has is
refused with its name and the closest known ones, wherever the user's values enter -- run_stack's
``--ros-args-file``, the one-process loop, the benchmarks' ``--set``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from abs_stack.bench.common import parse_overrides
from abs_stack.parameter_file import UsageError, check_user_parameters, load_user_parameters, \
    run_parameters
from abs_stack.runs.one_process import graph_parameters

pytestmark = pytest.mark.unit


def test_a_typo_is_refused_naming_the_node_and_the_closest_names():
    with pytest.raises(UsageError, match=r"unknown parameter 'fusion\.bias_initial_std_m2' for "
                       r"node 'estimator' \(did you mean fusion\.bias_initial_std_m_s2"):
        check_user_parameters({"estimator": {"fusion": {"bias_initial_std_m2": 0.1}}})


@pytest.mark.parametrize("user", [
    {"estimator": {"fusion": {"bias_initial_std_m_s2": 0.1}}},        # nested, as in a file
    {"estimator": {"fusion.bias_initial_std_m_s2": 0.1}},             # dotted, as from --set
    {"controller": {"use_sim_time": True, "qos_overrides./clock.subscription.depth": 5}},
    {"/**": {"time_limit_s": 1.0}},                                   # one node has it
])
def test_shipped_and_rclpy_parameters_pass(user):
    check_user_parameters(user)


def test_a_parameter_of_another_node_is_refused_for_this_one():
    with pytest.raises(UsageError, match="'time_limit_s' for node 'controller'"):
        check_user_parameters({"controller": {"time_limit_s": 1.0}})
    with pytest.raises(UsageError, match="'no_such_parameter' for any node"):
        check_user_parameters({"/**": {"no_such_parameter": 1}})


def test_the_one_process_loop_refuses_what_run_stack_refuses(tmp_path):
    user = {"controller": {"dafc": {"boundary_layr": 1e-4}}}
    with pytest.raises(UsageError, match="dafc.boundary_layr"):
        run_parameters(Path("scenario.yaml"), user)
    with pytest.raises(UsageError, match="dafc.boundary_layr"):
        graph_parameters(user)
    file = tmp_path / "params.yaml"
    file.write_text("controller:\n  ros__parameters:\n    dafc:\n      boundary_layr: 1.0e-4\n")
    with pytest.raises(UsageError, match=f"--ros-args-file {file}: unknown parameter"):
        load_user_parameters(file)


def test_a_benchmark_set_with_a_typo_ends_with_one_line():
    assert parse_overrides(["controller.dafc.boundary_layer=2.0e-4"]) == {
        "controller": {"dafc.boundary_layer": 2.0e-4}}
    with pytest.raises(SystemExit, match=r"^--set: unknown parameter 'dafc\.boundary_layr'"):
        parse_overrides(["controller.dafc.boundary_layr=2.0e-4"])
