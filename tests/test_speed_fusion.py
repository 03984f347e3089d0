"""The accelerometer speed fusion (abs_estimator.speed_fusion, docs/field_conditions.md, issue 16)."""

import dataclasses
import math

import numpy as np
import pytest

from abs_estimator.speed_fusion import (FUSION_PARAMETERS, FusionSettings, SpeedFusion,
                                        build_speed_fusion, fusion_settings)
from abs_plant.oracle import FullStateSlipTracker
from abs_plant.quarter_car import VehicleParameters
from abs_plant.road import load_scenario
from abs_plant.simulation import simulate

pytestmark = pytest.mark.unit

BELIEF = VehicleParameters()
PERIOD_S = 1e-3
NOISE_STD_M_S2 = 0.05
#: These tests feed the fusion the plant's true omega: an ideal wheel sensor, no teeth.
IDEAL_WHEEL = FusionSettings(encoder_teeth=0)


def tracked_run(scenario_name: str, slip_ratio: float, plant: VehicleParameters,
                bias_m_s2: float = 0.1, time_limit_s: float = 2.0,
                fusion: SpeedFusion | None = None):
    """The fusion (belief: Table 1) beside a plant held at a constant slip by the full-state
    oracle, fed the plant's omega and a_x = (v_k - v_{k-1})/T_s + bias + seeded noise.

    Returns (trajectory, estimates, fusion).
    """
    scenario = load_scenario(scenario_name)
    tracker = FullStateSlipTracker(scenario, plant, slip_reference=slip_ratio)
    fusion = fusion or SpeedFusion(BELIEF, IDEAL_WHEEL)
    rng = np.random.default_rng(3)
    estimates = []
    previous = []

    def controller(time_s, measured, state):
        first = not previous
        accel = 0.0 if first else (state.vehicle_speed_m_s - previous[-1]) / PERIOD_S
        accel += bias_m_s2 + NOISE_STD_M_S2 * rng.standard_normal()
        estimates.append(fusion.step(measured.omega_rad_s, accel, NOISE_STD_M_S2 ** 2,
                                     0.0 if first else PERIOD_S))
        previous.append(state.vehicle_speed_m_s)
        return tracker(time_s, measured, state)

    trajectory = simulate(scenario, controller, plant, time_limit_s=time_limit_s)
    return trajectory, estimates, fusion


def judged_errors(trajectory, estimates, settle_s: float = 0.5):
    """Worst |v_hat - v|/v while v > 3 m/s and worst |theta_hat - theta|/theta from settle_s
    after the onset and after each road change, while v > 3 m/s.
    """
    n = len(estimates)
    t, v, theta = (trajectory.time_s[:n], trajectory.vehicle_speed_m_s[:n],
                   trajectory.theta[:n])
    speed_hat = np.array([e.vehicle_speed_hat_m_s for e in estimates])
    theta_hat = np.array([e.theta_hat for e in estimates])
    fast = v > 3.0
    settled = fast.copy()
    for change in [0.0] + [t[i] for i in np.flatnonzero(np.diff(theta) != 0.0) + 1]:
        settled &= ~((t >= change) & (t < change + settle_s))
    return (float(np.max(np.abs(speed_hat - v)[fast] / v[fast])),
            float(np.max(np.abs(theta_hat - theta)[settled] / theta[settled])))


@pytest.mark.parametrize("road, slip_ratio", [("dry", 0.15), ("wet", 0.1), ("ice", 0.05)])
def test_converges_on_a_plant_with_known_theta(road, slip_ratio):
    trajectory, estimates, _ = tracked_run(road, slip_ratio, BELIEF, time_limit_s=1.0)
    speed_error, theta_error = judged_errors(trajectory, estimates)
    assert speed_error <= 0.01
    assert theta_error <= 0.06
    assert estimates[-1].valid
    assert estimates[-1].accelerometer_bias_m_s2 == pytest.approx(0.1, abs=0.1)


@pytest.mark.parametrize("brake_gain_scale", [0.8, 1.2])
def test_robust_to_the_brake_gain_twenty_percent_off(brake_gain_scale):
    # The plant's K_b 20 % off what the ABS believes, and 20 % more mass with its load: the
    # fusion uses neither, so it stays within the bounds.
    plant = BELIEF.with_overrides(
        brake_gain_nm_per_bar=BELIEF.brake_gain_nm_per_bar * brake_gain_scale,
        mass_kg=BELIEF.mass_kg * 1.2, normal_force_n=BELIEF.normal_force_n * 1.2)
    trajectory, estimates, _ = tracked_run("wet", 0.1, plant)
    speed_error, theta_error = judged_errors(trajectory, estimates)
    assert speed_error <= 0.04
    assert theta_error <= 0.10


def test_a_road_change_fires_the_gate_and_theta_follows():
    trajectory, estimates, fusion = tracked_run("dry_to_ice", 0.05, BELIEF, time_limit_s=1.5)
    assert fusion.counters.road_changes >= 1
    speed_error, theta_error = judged_errors(trajectory, estimates)
    assert speed_error <= 0.02
    assert theta_error <= 0.10


def test_first_sample_initialises_from_free_rolling():
    fusion = SpeedFusion(BELIEF, IDEAL_WHEEL)
    first = fusion.step(100.0, 0.3, 0.0025, 123.0)   # dt of the first sample is ignored
    assert first.accepted and not first.valid
    assert first.vehicle_speed_hat_m_s == BELIEF.wheel_radius_m * 100.0
    assert first.theta_hat == pytest.approx(FusionSettings().theta_initial)
    assert first.accelerometer_bias_m_s2 == 0.0
    assert first.slip_scale == 1.0


@pytest.mark.parametrize("omega, accel, variance, dt", [
    (math.nan, 0.0, 0.0025, 1e-3), (math.inf, 0.0, 0.0025, 1e-3), (1e4, 0.0, 0.0025, 1e-3),
    (100.0, math.nan, 0.0025, 1e-3), (100.0, -math.inf, 0.0025, 1e-3),
    (100.0, 0.0, math.nan, 1e-3), (100.0, 0.0, -1.0, 1e-3), (100.0, 0.0, math.inf, 1e-3),
    (100.0, 0.0, 0.0025, math.nan), (100.0, 0.0, 0.0025, 0.0), (100.0, 0.0, 0.0025, -1e-3)])
def test_bad_input_is_rejected_and_the_estimate_held(omega, accel, variance, dt):
    fusion = SpeedFusion(BELIEF, IDEAL_WHEEL)
    fusion.step(100.0, 0.0, 0.0025, 0.0)
    held = fusion.step(99.9, -0.2, 0.0025, 1e-3)
    rejected = fusion.step(omega, accel, variance, dt)
    assert not rejected.accepted and not rejected.valid
    assert rejected == dataclasses.replace(held, accepted=False, valid=False)
    assert fusion.counters.rejected_samples == 1
    # The state is untouched: the next good sample continues from the held estimate.
    assert fusion.step(99.8, -0.2, 0.0025, 1e-3).accepted


def test_a_rejected_first_sample_has_no_estimate_yet():
    fusion = SpeedFusion(BELIEF, IDEAL_WHEEL)
    out = fusion.step(math.nan, 0.0, 0.0025, 0.0)
    assert not out.accepted and not out.valid
    assert out.vehicle_speed_std_m_s == math.inf
    assert fusion.step(80.0, 0.0, 0.0025, 1e-3).vehicle_speed_hat_m_s == 80.0 * 0.25


def test_time_of_rejected_samples_is_bridged_and_long_gaps_restart():
    fusion = SpeedFusion(BELIEF, IDEAL_WHEEL)
    fusion.step(100.0, 0.0, 0.0025, 0.0)
    fusion.step(math.nan, 0.0, 0.0025, 1e-3)
    fusion.step(100.0, 0.0, 0.0025, 1e-3)        # 2 ms: bridged, not learnt from
    assert fusion.counters.bridged_gaps == 1
    out = fusion.step(60.0, 0.0, 0.0025, 1.0)    # longer than max_bridge_s: from free rolling
    assert fusion.counters.gap_resets == 1
    assert out.vehicle_speed_hat_m_s == 60.0 * 0.25


def test_reset_forgets_and_the_next_sample_initialises():
    fusion = SpeedFusion(BELIEF, IDEAL_WHEEL)
    fusion.step(100.0, 0.0, 0.0025, 0.0)
    for _ in range(50):
        fusion.step(99.0, -3.0, 0.0025, 1e-3)
    fusion.reset()
    assert fusion.counters.resets == 1
    out = fusion.step(40.0, 0.0, 0.0025, 5e-3)
    assert out.vehicle_speed_hat_m_s == 40.0 * 0.25
    assert out.accelerometer_bias_m_s2 == 0.0
    assert out.theta_hat == pytest.approx(FusionSettings().theta_initial)


def probe_run(settings: FusionSettings, start_speed_m_s: float = 20.0,
              deceleration_m_s2: float = 5.0, end_speed_m_s: float = 2.0):
    """Free rolling at a constant deceleration with a useless accelerometer (variance 10^4: v's
    uncertainty grows fast); returns (v per sample, slip_scale per sample).
    """
    fusion = SpeedFusion(BELIEF, settings)
    speeds, scales = [], []
    speed, dt = start_speed_m_s, 0.0
    while speed > end_speed_m_s:
        out = fusion.step(speed / BELIEF.wheel_radius_m, -deceleration_m_s2, 1e4, dt)
        speeds.append(out.vehicle_speed_hat_m_s)
        scales.append(out.slip_scale)
        dt = PERIOD_S
        speed -= deceleration_m_s2 * PERIOD_S
    return np.array(speeds), np.array(scales), fusion


def test_probes_last_their_duration_keep_their_spacing_and_stop_below_the_speed_floor():
    settings = IDEAL_WHEEL
    speeds, scales, fusion = probe_run(settings)
    on = scales < 1.0
    assert set(np.unique(scales)) == {1.0, settings.probe_slip_scale}
    starts = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    ends = np.flatnonzero(~on[1:] & on[:-1]) + 1
    assert len(starts) == fusion.counters.probes >= 3
    assert np.all(ends - starts[:len(ends)] == round(settings.probe_duration_s / PERIOD_S))
    assert np.all(np.diff(starts) >= round(settings.probe_spacing_s / PERIOD_S))
    assert np.all(speeds[starts - 1] > settings.probe_speed_min_m_s)
    assert not on[speeds < settings.probe_speed_min_m_s - 1.0].any()


def test_no_probe_while_the_speed_is_observable():
    # Below the friction peak the measured mu gives the slip, hence v: std(v) stays small.
    _, estimates, fusion = tracked_run("wet", 0.1, BELIEF, time_limit_s=1.0)
    assert fusion.counters.probes == 0
    assert all(e.slip_scale == 1.0 for e in estimates)


def test_settings_name_the_bad_field():
    with pytest.raises(ValueError, match="probe_slip_scale"):
        FusionSettings(probe_slip_scale=0.0)
    with pytest.raises(ValueError, match="theta_initial"):
        FusionSettings(theta_initial=20.0)
    with pytest.raises(ValueError, match="estimator parameters: .*theta_min"):
        fusion_settings({"fusion.theta_min": 15.0})


def test_build_from_node_parameter_values():
    values = {"fusion.probe_spacing_s": 0.5, "fusion.substeps": 3, "wheel_radius_m": 0.3,
              "theta_min": 5.0, "controller_type": "pid"}   # others' names are ignored
    fusion = build_speed_fusion(values)
    assert fusion.settings.probe_spacing_s == 0.5 and fusion.settings.substeps == 3
    assert fusion.settings.theta_min == FusionSettings().theta_min
    assert fusion.vehicle.wheel_radius_m == 0.3
    assert build_speed_fusion({}).settings == FusionSettings()


def test_node_parameter_table_covers_every_setting_with_its_default_in_range():
    names = {f"fusion.{f.name}" for f in dataclasses.fields(FusionSettings)}
    assert {row[0] for row in FUSION_PARAMETERS} == names
    for name, default, description, (low, high) in FUSION_PARAMETERS:
        assert description and low <= default <= high, name
    assert fusion_settings({name: default for name, default, _, _ in FUSION_PARAMETERS}) \
        == FusionSettings()


@pytest.mark.parametrize("omega_rad_s, start_omega_rad_s", [(0.0, 40.0), (6.0, 6.0)])
def test_a_locked_wheel_or_a_slow_car_only_integrates_the_accelerometer(
        omega_rad_s, start_omega_rad_s):
    # A locked wheel (omega 0 at 10 m/s), or 1.5 m/s (below vehicle_speed_min_m_s): v_hat
    # follows a_x - b_a, the bias and theta stay where they were.
    fusion = SpeedFusion(BELIEF, IDEAL_WHEEL)
    start = fusion.step(start_omega_rad_s, 0.0, 0.0025, 0.0)
    out = start
    for _ in range(200):
        out = fusion.step(omega_rad_s, -3.0, 0.0025, PERIOD_S)
    assert out.vehicle_speed_hat_m_s == pytest.approx(
        start.vehicle_speed_hat_m_s - 3.0 * 200 * PERIOD_S, abs=1e-9)
    assert out.accelerometer_bias_m_s2 == start.accelerometer_bias_m_s2
    assert out.theta_hat == start.theta_hat
