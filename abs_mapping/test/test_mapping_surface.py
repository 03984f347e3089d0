"""The optimal-slip surface lambda*(theta, omega) on the peak locus (abs_mapping.surface)."""

import numpy as np
import pytest

from abs_mapping.surface import (STEADY_STATE_MU, SurfaceDomain, mu_at_wheel_speed,
                                 optimal_slip_at_wheel_speed, peak_locus_samples, peak_on_locus,
                                 wheel_speed_range)
from abs_plant.quarter_car import VehicleParameters

pytestmark = pytest.mark.unit

PARAMS = VehicleParameters()
DOMAIN = SurfaceDomain()

# docs/design.md §3, lumped peaks lambda* / mu* (printed to 3 decimals).
LUMPED_PEAKS_TABLE = [
    (0.425, 33.33, 0.265, 2.075), (0.425, 15.0, 0.391, 2.478), (0.425, 5.0, 0.677, 2.982),
    (1.0, 33.33, 0.174, 1.025), (1.0, 15.0, 0.258, 1.167), (1.0, 5.0, 0.448, 1.326),
    (1.667, 33.33, 0.136, 0.665), (1.667, 15.0, 0.203, 0.738), (1.667, 5.0, 0.351, 0.817),
    (4.0, 33.33, 0.092, 0.309), (4.0, 15.0, 0.136, 0.332), (4.0, 5.0, 0.235, 0.355),
    (8.0, 33.33, 0.070, 0.166), (8.0, 15.0, 0.103, 0.174), (8.0, 5.0, 0.177, 0.182),
]


@pytest.mark.parametrize("theta, speed, slip, mu", LUMPED_PEAKS_TABLE)
def test_locus_matches_design_table_and_wheel_speed_definition(theta, speed, slip, mu):
    locus_slip, locus_mu, omega = peak_on_locus(theta, speed, PARAMS)
    assert locus_slip == pytest.approx(slip, abs=6e-4)
    assert locus_mu == pytest.approx(mu, abs=6e-4)
    assert omega == pytest.approx((1.0 - locus_slip) * speed / PARAMS.wheel_radius_m, rel=1e-12)


@pytest.mark.parametrize("theta, speed, slip, mu", LUMPED_PEAKS_TABLE)
def test_surface_in_wheel_speed_inverts_the_locus(theta, speed, slip, mu):
    _, _, omega = peak_on_locus(theta, speed, PARAMS)
    surface_slip, surface_mu, locus_speed = optimal_slip_at_wheel_speed(theta, omega, PARAMS,
                                                                        DOMAIN)
    assert locus_speed == pytest.approx(speed, abs=1e-5)
    assert surface_slip == pytest.approx(slip, abs=6e-4)
    assert surface_mu == pytest.approx(mu, abs=6e-4)


def test_locus_wheel_speed_rises_with_vehicle_speed_over_the_domain():
    samples = peak_locus_samples(PARAMS, DOMAIN, theta_count=60, speed_count=400)
    omega = samples.omega_rad_s.reshape(60, 400)
    slip = samples.slip_ratio.reshape(60, 400)
    steps = np.diff(omega, axis=1)
    interior = (slip[:, :-1] < 1.0) & (slip[:, 1:] < 1.0)
    assert np.all(steps[interior] > 0.0)
    # Where the peak sits at the locked edge (dry road near 3 m/s) the locus is at omega = 0.
    assert np.all(omega[slip == 1.0] == 0.0)
    # lambda* never grows with v: that is what makes omega*(v) monotone.
    assert np.all(np.diff(slip, axis=1) < 1e-6)


def test_round_trip_on_a_dense_grid():
    samples = peak_locus_samples(PARAMS, DOMAIN, theta_count=23, speed_count=37)
    slip, mu, speed = optimal_slip_at_wheel_speed(samples.theta, samples.omega_rad_s, PARAMS,
                                                  DOMAIN)
    np.testing.assert_allclose(slip, samples.slip_ratio, atol=1e-6)
    # On the locked-edge plateau (lambda* = 1, omega = 0: dry road near 3 m/s) lambda* is a
    # function of omega but mu* and v are not; the inversion reports the bottom speed there.
    interior = samples.slip_ratio < 1.0
    assert np.count_nonzero(~interior) > 0
    np.testing.assert_allclose(mu[interior], samples.mu[interior], atol=1e-6)
    np.testing.assert_allclose(speed[interior], samples.vehicle_speed_m_s[interior], atol=1e-5)


def test_wheel_speeds_above_and_below_the_locus_are_clamped_to_its_edges():
    thetas = np.array([0.425, 1.667, 8.0])
    low, high = wheel_speed_range(thetas, PARAMS, DOMAIN)
    # Free rolling at the start of a stop (omega0 = 133.33 rad/s) lies above the locus at
    # 33.33 m/s for every shipped road: the locus at the top speed is above it.
    _, _, omega_at_start = peak_on_locus(thetas, 33.33, PARAMS)
    assert np.all(omega_at_start < 133.33)
    edge_slip_high, _, _ = peak_on_locus(thetas, DOMAIN.speed_max_m_s, PARAMS)
    edge_slip_low, _, _ = peak_on_locus(thetas, DOMAIN.speed_min_m_s, PARAMS)
    edges = [(high + 30.0, edge_slip_high, DOMAIN.speed_max_m_s),
             (np.zeros(3), edge_slip_low, DOMAIN.speed_min_m_s),
             (low, edge_slip_low, DOMAIN.speed_min_m_s)]
    for omega, expected_slip, expected_speed in edges:
        slip, _, speed = optimal_slip_at_wheel_speed(thetas, omega, PARAMS, DOMAIN)
        np.testing.assert_allclose(slip, expected_slip, atol=1e-7)
        np.testing.assert_allclose(speed, expected_speed)


def test_theta_outside_the_domain_is_clamped():
    omega = 60.0
    inside_low, _, _ = optimal_slip_at_wheel_speed(DOMAIN.theta_min, omega, PARAMS, DOMAIN)
    inside_high, _, _ = optimal_slip_at_wheel_speed(DOMAIN.theta_max, omega, PARAMS, DOMAIN)
    below, _, _ = optimal_slip_at_wheel_speed(0.01, omega, PARAMS, DOMAIN)
    above, _, _ = optimal_slip_at_wheel_speed(100.0, omega, PARAMS, DOMAIN)
    assert below == inside_low
    assert above == inside_high
    assert inside_low > inside_high  # sanity: the dry edge wants more slip than the icy one


def test_interior_peak_on_slippery_road_at_top_speed_not_the_locked_end():
    # docs/design.md §3: at theta = 12 and 45 m/s the locked end is above the interior peak.
    slip, mu, _ = peak_on_locus(12.0, 45.0, PARAMS)
    locked_mu = STEADY_STATE_MU["lumped"](1.0, 45.0, 12.0, PARAMS.tire)
    assert locked_mu > mu
    assert 0.03 < slip < 0.1


@pytest.mark.parametrize("model", ["lumped", "distributed"])
def test_fixed_wheel_speed_curve_crosses_the_locus_at_its_peak_point(model):
    theta, speed = 1.0, 20.0
    slip, mu, omega = peak_on_locus(theta, speed, PARAMS, model)
    curve_mu, curve_speed = mu_at_wheel_speed(np.array([0.0, slip]), omega, theta, PARAMS, model)
    assert curve_mu[0] == 0.0
    assert curve_speed[1] == pytest.approx(speed, rel=1e-9)
    assert curve_mu[1] == pytest.approx(mu, rel=1e-9)


def test_distributed_and_lumped_peaks_are_close_with_the_fitted_kappa():
    # kappa = 1.44/L is the least-squares fit of lumped to distributed (docs/design.md §2 table).
    for theta, speed in [(0.425, 33.33), (1.0, 15.0), (8.0, 33.33)]:
        _, mu_lumped, _ = peak_on_locus(theta, speed, PARAMS, "lumped")
        _, mu_distributed, _ = peak_on_locus(theta, speed, PARAMS, "distributed")
        assert mu_distributed == pytest.approx(mu_lumped, rel=0.04)


def test_slip_outside_the_fixed_wheel_speed_curve_is_rejected():
    with pytest.raises(ValueError, match="slip_ratio"):
        mu_at_wheel_speed(np.array([0.5, 1.0]), 50.0, 1.0, PARAMS)
    with pytest.raises(ValueError, match="slip_ratio"):
        mu_at_wheel_speed(-0.1, 50.0, 1.0, PARAMS)


def test_non_monotone_locus_is_refused():
    # With 2.8x the viscous damping the interior peak of icy roads vanishes at speed, lambda*
    # jumps to the locked end and omega* falls back to 0: no function of omega any more.
    heavy_viscous = PARAMS.with_overrides(**{"tire.sigma2_s_per_m": 0.005})
    with pytest.raises(ValueError, match="decreases with v"):
        peak_locus_samples(heavy_viscous, DOMAIN, theta_count=10, speed_count=30)


def test_bad_domains_and_grids_are_rejected():
    with pytest.raises(ValueError, match="theta_min"):
        SurfaceDomain(theta_min=2.0, theta_max=1.0)
    with pytest.raises(ValueError, match="speed_min"):
        SurfaceDomain(speed_min_m_s=0.0)
    with pytest.raises(ValueError, match="at least 2"):
        peak_locus_samples(PARAMS, DOMAIN, theta_count=1, speed_count=10)


def test_holding_the_bottom_speed_slip_below_it_keeps_most_of_the_peak_friction():
    # The documented cost of the domain's 3 m/s floor (SurfaceDomain.speed_min_m_s).
    thetas = np.geomspace(DOMAIN.theta_min, DOMAIN.theta_max, 25)[:, None]
    speeds = np.linspace(0.6, DOMAIN.speed_min_m_s, 40)[None, :]
    held_slip, _, _ = peak_on_locus(thetas, DOMAIN.speed_min_m_s, PARAMS)
    _, peak_mu, _ = peak_on_locus(thetas, speeds, PARAMS)
    ratio = STEADY_STATE_MU["lumped"](held_slip, speeds, thetas, PARAMS.tire) / peak_mu
    assert ratio.min() >= 0.977
    assert ratio.min() < 0.99  # the floor is not free: it is a choice, documented
