"""The shipped mapping net: accuracy on the surface, clamping, and that it is up to date."""

import inspect
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import abs_mapping
from abs_mapping.mapping_net import (SlipMap, WeightsFileError, plant_parameters_hash,
                                     shipped_weights_path)
from abs_mapping.surface import STEADY_STATE_MU, peak_locus_samples, peak_on_locus
from abs_mapping.train import (REPRODUCTION_TOLERANCE_SLIP, TrainingConfig, reproduction_error,
                               training_config_hash, vehicle_parameters_with)
from abs_plant.quarter_car import VehicleParameters
from abs_plant.tire import optimal_slip

REPO = Path(__file__).resolve().parents[1]
PARAMS = VehicleParameters()
CONFIG = TrainingConfig()


@pytest.fixture(scope="module")
def slip_map():
    return SlipMap.load(shipped_weights_path(), PARAMS)


@pytest.fixture(scope="module")
def dense_locus():
    # Denser than the 41 x 61 training grid in both directions, and not nested in it.
    assert 157 > CONFIG.theta_count and 211 > CONFIG.speed_count
    return peak_locus_samples(PARAMS, CONFIG.domain, theta_count=157, speed_count=211)


@pytest.mark.unit
def test_shipped_file_lives_in_the_package_and_matches_current_parameters_and_code(slip_map):
    # In the package as imported (the overlay's install), a copy of the source tree's file.
    shipped = shipped_weights_path()
    assert shipped == Path(abs_mapping.__file__).parent / "data" / "mapping_net.npz"
    source = REPO / "abs_mapping" / "abs_mapping" / "data" / "mapping_net.npz"
    assert shipped.read_bytes() == source.read_bytes(), "install is stale: run scripts/setup.sh"
    assert slip_map.metadata["plant_parameters_hash"] == plant_parameters_hash(PARAMS)
    assert slip_map.metadata["training_config_hash"] == training_config_hash(CONFIG)
    assert slip_map.domain == CONFIG.domain
    assert slip_map.net.layer_sizes == (2, 16, 16, 1)


@pytest.mark.unit
def test_net_is_accurate_on_a_grid_denser_than_the_training_grid(slip_map, dense_locus):
    slip_net = slip_map.reference_slip_ratios(dense_locus.theta, dense_locus.omega_rad_s)
    error = slip_net - dense_locus.slip_ratio
    assert math.sqrt(np.mean(error ** 2)) <= 0.005
    assert np.max(np.abs(error)) <= 0.02


@pytest.mark.unit
def test_friction_at_the_net_slip_is_within_0p2_percent_of_the_peak(slip_map, dense_locus):
    slip_net = slip_map.reference_slip_ratios(dense_locus.theta, dense_locus.omega_rad_s)
    # The node clips lambda_d to <= 1 (the net overshoots the locked edge by ~0.003).
    mu_net = STEADY_STATE_MU["lumped"](np.minimum(slip_net, 1.0), dense_locus.vehicle_speed_m_s,
                                       dense_locus.theta, PARAMS.tire)
    assert np.min(mu_net / dense_locus.mu) >= 0.998


@pytest.mark.unit
@pytest.mark.parametrize("theta, speed, slip", [(0.425, 33.33, 0.265), (1.0, 33.33, 0.174),
                                                (1.0, 5.0, 0.448), (4.0, 15.0, 0.136),
                                                (8.0, 33.33, 0.070), (8.0, 5.0, 0.177)])
def test_net_reproduces_the_design_table_at_the_locus_wheel_speed(slip_map, theta, speed, slip):
    _, _, omega = peak_on_locus(theta, speed, PARAMS)
    assert slip_map.evaluate(theta, float(omega)).slip_ratio == pytest.approx(slip, abs=0.003)


@pytest.mark.unit
def test_single_evaluation_matches_the_batch_path_and_flags_clamping(slip_map):
    rng = np.random.default_rng(0)
    thetas = np.exp(rng.uniform(np.log(0.05), np.log(40.0), 300))
    omegas = rng.uniform(-5.0, 220.0, 300)
    batch = slip_map.reference_slip_ratios(thetas, omegas)
    theta_c, omega_c = slip_map.clamp(thetas, omegas)
    for theta, omega, expected, tc, oc in zip(thetas, omegas, batch, theta_c, omega_c):
        result = slip_map.evaluate(float(theta), float(omega))
        assert result.slip_ratio == pytest.approx(expected, abs=1e-12)
        assert result.theta_clamped == (tc != theta)
        assert result.omega_clamped == (oc != omega)


@pytest.mark.unit
def test_inputs_outside_the_domain_give_the_value_at_its_edge(slip_map):
    domain = slip_map.domain
    low, high = slip_map.edge_omega_low_rad_s, slip_map.edge_omega_high_rad_s
    # theta below/above the domain at an in-range omega.
    assert (slip_map.evaluate(0.01, 60.0).slip_ratio
            == slip_map.evaluate(domain.theta_min, 60.0).slip_ratio)
    assert (slip_map.evaluate(50.0, 60.0).slip_ratio
            == slip_map.evaluate(domain.theta_max, 60.0).slip_ratio)
    # Free rolling above the locus, and a locked wheel below it, take the edge values.
    top = slip_map.evaluate(8.0, 500.0)
    assert top.omega_clamped and not top.theta_clamped
    assert top.slip_ratio == pytest.approx(peak_on_locus(8.0, domain.speed_max_m_s, PARAMS)[0],
                                           abs=0.003)
    locked = slip_map.evaluate(1.0, 0.0)
    assert locked.omega_clamped
    assert locked.slip_ratio == pytest.approx(
        peak_on_locus(1.0, domain.speed_min_m_s, PARAMS)[0], abs=0.005)
    # The tabulated edges are the locus at the bottom and top speeds.  They were computed where
    # the file was trained, maybe on another CPU: the golden-section search branches on mu's last
    # bits, so lambda* agrees to the search's tolerance there, and omega* = (1 - lambda*) v / R
    # to v / R times that (another CPU than the one that trained it differs by about 1e-6 rad/s).
    slip_tolerance = inspect.signature(optimal_slip).parameters["tolerance"].default
    thetas = np.geomspace(domain.theta_min, domain.theta_max, low.size)
    for edge, speed_m_s in ((low, domain.speed_min_m_s), (high, domain.speed_max_m_s)):
        np.testing.assert_allclose(edge, peak_on_locus(thetas, speed_m_s, PARAMS)[2], rtol=0,
                                   atol=speed_m_s / PARAMS.wheel_radius_m * slip_tolerance)


@pytest.mark.unit
@pytest.mark.parametrize("theta, omega", [(math.nan, 50.0), (1.0, math.nan),
                                          (math.inf, 50.0), (1.0, -math.inf)])
def test_non_finite_inputs_are_refused_not_propagated(slip_map, theta, omega):
    with pytest.raises(ValueError, match="non-finite"):
        slip_map.evaluate(theta, omega)


@pytest.mark.unit
def test_reproduction_error_sees_a_changed_weight(slip_map):
    copy = SlipMap.load(shipped_weights_path(), PARAMS)
    assert reproduction_error(slip_map, copy) == 0.0
    copy.net.biases[2][0] += 1e-4  # the batch path reads the weights in place
    assert reproduction_error(slip_map, copy) == pytest.approx(1e-4 * copy.slip_half_range,
                                                               rel=1e-6)
    assert reproduction_error(slip_map, copy) > REPRODUCTION_TOLERANCE_SLIP


def _train_mapping(*args):
    """train_mapping in a fresh process, with this process's environment (env.sh's)."""
    return subprocess.run([sys.executable, "-m", "abs_mapping.train", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=240)


@pytest.mark.slow
def test_retraining_reproduces_the_shipped_file():
    # A fresh process, as `train_mapping --check` runs (single-threaded BLAS, ~15 s).
    result = _train_mapping("--check")
    assert result.returncode == 0, result.stderr
    assert "matches retraining" in result.stdout


@pytest.mark.graph
def test_check_reports_a_file_from_another_training_configuration(tmp_path):
    stale = tmp_path / "stale.npz"
    copy = SlipMap.load(shipped_weights_path(), PARAMS)
    copy.metadata["training_config_hash"] = "0" * 64
    copy.save(stale)
    result = _train_mapping("--check", "--out", str(stale))
    assert result.returncode == 1
    assert "another training configuration" in result.stderr
    assert f"train_mapping --out {stale}" in result.stderr


@pytest.mark.slow
def test_the_retrain_command_in_the_refusal_makes_a_file_for_that_plant(tmp_path):
    other_tyre = PARAMS.with_overrides(**{"tire.mu_static": 1.5})
    out = tmp_path / "mu_static_1p5.npz"
    with pytest.raises(WeightsFileError) as refused:
        SlipMap.load(shipped_weights_path(), other_tyre)
    assert "--param tire.mu_static=1.5" in str(refused.value)
    result = _train_mapping("--out", str(out), "--param", "tire.mu_static=1.5")
    assert result.returncode == 0, result.stderr
    retrained = SlipMap.load(out, other_tyre)
    assert retrained.metadata["plant_parameters"]["tire.mu_static"] == 1.5
    with pytest.raises(WeightsFileError, match="other plant parameters"):
        SlipMap.load(out, PARAMS)


@pytest.mark.graph
@pytest.mark.parametrize("assignment", ["foo=1", "tire.mu_static", "tire.mu_static=abc"])
def test_bad_parameter_overrides_are_refused(assignment):
    with pytest.raises(ValueError, match="--param"):
        vehicle_parameters_with([assignment])
    result = _train_mapping("--check", "--param", assignment)
    assert result.returncode == 2
    assert "--param" in result.stderr


@pytest.mark.graph
def test_training_refuses_a_plant_whose_locus_is_not_monotone(tmp_path):
    out = tmp_path / "never.npz"
    result = _train_mapping("--out", str(out), "--param", "tire.sigma2_s_per_m=0.005")
    assert result.returncode == 1
    assert "decreases with v" in result.stderr
    assert not out.exists()
