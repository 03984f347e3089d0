"""Run figures (abs_stack.run_figures): every PNG written, curves from the bag, and
'no data' rather than a crash for empty topics."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from abs_stack.run_figures import draw_run_figures
from abs_stack.bag_reader import read_run
from support.synthetic_bags import synthetic_run, write_bag_without_estimator, write_synthetic_bag

REPO = Path(__file__).resolve().parents[1]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
NAMES = ["fig5_theta.png", "fig6_speeds.png", "fig7_slip.png", "fig8_control.png",
         "brake_pressure.png", "friction.png"]
#: A bag with accelerometer data (imu) gets one more.
NAMES_WITH_IMU = NAMES + ["accelerometer.png"]


@pytest.fixture
def kept_figures(monkeypatch):
    """The matplotlib figures the code closes, kept open for inspection, in drawing order."""
    close, figures = plt.close, []
    monkeypatch.setattr(plt, "close", figures.append)
    yield figures
    for figure in figures:
        close(figure)


def _assert_pngs(paths, out_dir, names=NAMES):
    assert [Path(p) for p in paths] == [out_dir / name for name in names]
    for path in paths:
        data = Path(path).read_bytes()
        assert data.startswith(PNG_SIGNATURE)
        width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
        assert width >= 600 and height >= 400


def _texts(figure) -> str:
    return "\n".join(text.get_text() for axis in figure.axes for text in axis.texts)


def _legend(axis) -> list[str]:
    return [text.get_text() for text in axis.get_legend().get_texts()]


@pytest.mark.slow  # 2.5-4.4 s: every figure of a full run
def test_full_run_figures(tmp_path):
    run = read_run(write_synthetic_bag(tmp_path / "bag"))
    paths = draw_run_figures(run, tmp_path / "plots", scenario_name="synthetic")
    _assert_pngs(paths, tmp_path / "plots", NAMES_WITH_IMU)


@pytest.mark.unit
def test_curves_titles_and_units(tmp_path, kept_figures):
    arrays = synthetic_run()
    run = read_run(write_synthetic_bag(tmp_path / "bag", arrays))
    draw_run_figures(run, tmp_path / "plots", wheel_radius_m=0.3, scenario_name="synthetic")
    theta, speeds, slip, control, pressure, friction, accelerometer = kept_figures
    with_unit = re.compile(r"\((s|m/s|bar|bar/s|-|%)\)$")
    for figure in kept_figures:
        assert figure.axes[0].get_title().startswith("synthetic: ")
        assert any(axis.get_xlabel() == "time (s)" for axis in figure.axes)
        assert "no data" not in _texts(figure)
    for figure in (speeds, slip, control, pressure, friction):  # fig5 is plot_theta's
        for axis in figure.axes:
            assert with_unit.search(axis.get_ylabel()), axis.get_ylabel()
    lines = {line.get_label(): line for line in speeds.axes[0].get_lines()}
    np.testing.assert_allclose(lines[r"wheel speed $R\omega$"].get_ydata(),
                               0.3 * arrays["plant_state.omega"], rtol=1e-15)
    np.testing.assert_array_equal(lines["vehicle speed $v$"].get_xdata(),
                                  np.arange(len(arrays["stamp_ns"])) / 1000)
    lines = {line.get_label(): line for line in slip.axes[0].get_lines()}
    np.testing.assert_array_equal(lines[r"reference $\lambda_d$"].get_ydata(),
                                  arrays["slip_reference.slip_ratio"])
    (command,) = control.axes[0].get_lines()
    assert command.get_drawstyle() == "steps-post"
    np.testing.assert_array_equal(command.get_ydata(), arrays["brake_command.pressure_rate"])
    top = theta.axes[0]
    np.testing.assert_array_equal(top.get_lines()[1].get_ydata(),
                                  arrays["road_estimate.theta_hat"])
    assert len(pressure.axes[0].get_lines()) == 2
    scatter = friction.axes[1].collections[0]
    np.testing.assert_array_equal(scatter.get_offsets()[:, 0], arrays["plant_state.slip_ratio"])
    # v_hat against v: the observer's is v + 0.1, the speed estimate's v - 0.2 (synthetic_run),
    # judged while v > 3 m/s.
    v = arrays["plant_state.vehicle_speed"]
    fast = v > 3.0
    errors = {line.get_label(): line for line in speeds.axes[1].get_lines()}
    np.testing.assert_allclose(errors[r"observer's $\hat v$"].get_ydata(), 10.0 / v[fast],
                               rtol=1e-9)
    np.testing.assert_allclose(errors[r"speed estimate $\hat v$"].get_ydata(), -20.0 / v[fast],
                               rtol=1e-9)
    # The accelerometer against the true mean acceleration over each period (-8 m/s^2).
    measured, true = accelerometer.axes[0].get_lines()
    np.testing.assert_array_equal(measured.get_ydata(), arrays["imu.linear_acceleration.x"])
    np.testing.assert_allclose(true.get_ydata()[1:], -8.0, rtol=1e-6)
    assert true.get_ydata()[0] == 0.0


@pytest.mark.unit
def test_a_bag_without_estimator(tmp_path, kept_figures):
    run = read_run(write_bag_without_estimator(tmp_path / "bag"))
    paths = draw_run_figures(run, tmp_path / "plots", scenario_name="wet")
    _assert_pngs(paths, tmp_path / "plots", NAMES_WITH_IMU)
    theta, speeds, slip, control, pressure, friction, _ = kept_figures
    assert _texts(theta) == "no data\n(empty: /road_estimate)"
    assert r"reference $\lambda_d$: no data (/slip_reference)" in _legend(slip.axes[0])
    assert r"observer's $\hat v$: no data (/road_estimate)" in _legend(speeds.axes[0])
    for figure in (speeds, slip, control, pressure, friction):
        assert "no data" not in _texts(figure)


@pytest.mark.unit
def test_missing_topics_say_no_data(tmp_path, kept_figures):
    run = read_run(write_synthetic_bag(tmp_path / "bag", topics=("clock", "wheel_state")))
    paths = draw_run_figures(run, tmp_path / "plots")
    _assert_pngs(paths, tmp_path / "plots")
    theta, speeds, slip, control, pressure, friction = kept_figures
    # The bag directory is called 'bag', so the titles name the run directory.
    assert theta.axes[0].get_title().startswith(f"{tmp_path.name}: ")
    assert _texts(theta) == "no data\n(empty: plant_state, road_estimate)"
    for figure, topics in ((speeds, "plant_state, road_estimate"),
                           (slip, "plant_state, slip_reference"), (control, "brake_command")):
        assert _texts(figure) == f"no data\n(empty: {topics})"
    assert "no data" not in _texts(pressure)  # the measured pressure is there
    assert _legend(pressure.axes[0]) == ["true: no data (plant_state)", "measured"]
    assert _texts(friction).count("no data") == 2


def _cli(*args):
    """The figures command in a fresh process, with this process's environment (env.sh's)."""
    return subprocess.run([sys.executable, "-m", "abs_stack.run_figures", *map(str, args)],
                          cwd=REPO, capture_output=True, text=True, timeout=120)


@pytest.mark.graph
def test_cli_writes_the_figures(tmp_path):
    bag = write_bag_without_estimator(tmp_path / "bag")
    result = _cli(bag, "--out", tmp_path / "plots", "--scenario", "wet")
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == [str(tmp_path / "plots" / name) for name in NAMES_WITH_IMU]
    assert all((tmp_path / "plots" / name).stat().st_size > 10_000 for name in NAMES_WITH_IMU)


@pytest.mark.graph
def test_cli_bad_bag_exits_2(tmp_path):
    result = _cli(tmp_path / "none", "--out", tmp_path / "plots")
    assert result.returncode == 2 and f"{tmp_path / 'none'}: no such bag" in result.stderr
    assert not (tmp_path / "plots").exists()
