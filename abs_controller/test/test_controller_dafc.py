"""Unit behaviour of the DAFC core (abs_controller.dafc): gains, fuzzy basis, linear-law start,
observer discretisation, projection, adaptation freeze, input-gain scaling.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from abs_controller.dafc import DafcGains, DafcSlipLaw, FuzzyBasis, project_onto_ball
from abs_controller.slip_control import ActuatorLimits, VehicleConstants

pytestmark = pytest.mark.unit

UNLIMITED = ActuatorLimits(pressure_rate_max_bar_s=1e12, pressure_max_bar=1e12)


def test_default_gains_make_both_error_matrices_hurwitz():
    law = DafcSlipLaw()
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    c = np.array([[1.0], [0.0]])
    k_c = law.feedback_gain.reshape(1, 2)
    k_o = law.observer_gain.reshape(2, 1)
    assert np.all(np.linalg.eigvals(a - b @ k_c).real < 0.0)
    assert np.all(np.linalg.eigvals(a - k_o @ c.T).real < 0.0)


@pytest.mark.parametrize("field, value", [
    ("slip_error_gain_per_s2", 0.0), ("slip_rate_error_gain_per_s", -1.0),
    ("observer_gain_1_per_s", math.nan), ("observer_gain_2_per_s2", 0.0),
    ("boundary_layer", 0.0), ("adaptation_rate_per_s3", -1.0),
    ("adaptation_bound_ratio", 0.9), ("slip_error_centres", (0.0, 0.0, 0.1)),
    ("slip_rate_error_centres", (1.0,)),
])
def test_invalid_gains_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        DafcGains(**{field: value})


def test_fuzzy_basis_is_a_partition_of_unity_everywhere():
    basis = FuzzyBasis((-0.1, 0.0, 0.1), (-1.0, 0.0, 1.0), 0.7)
    for point in [(0.0, 0.0), (0.05, -0.3), (3.0, -50.0), (-1e9, 1e9)]:
        phi = basis(np.array(point))
        assert phi.shape == (9,)
        assert np.all(phi >= 0.0)
        assert phi.sum() == pytest.approx(1.0, abs=1e-12)


def test_fuzzy_basis_uses_product_inference_and_centre_average():
    """phi of rule (i, j) = mu_i*nu_j / sum of all products (eq. 21), rules row-major."""
    basis = FuzzyBasis((-0.1, 0.0, 0.1), (-1.0, 1.0), 1.0)
    e1, e2 = 0.03, 0.4
    mu = np.exp(-0.5 * ((e1 - np.array([-0.1, 0.0, 0.1])) / 0.1) ** 2)
    nu = np.exp(-0.5 * ((e2 - np.array([-1.0, 1.0])) / 2.0) ** 2)
    products = np.outer(mu, nu).ravel()
    np.testing.assert_allclose(basis(np.array([e1, e2])), products / products.sum(), rtol=1e-12)


def test_initial_consequents_reproduce_the_linear_law_inside_the_grid():
    """Consequents start at K_c^T e at the rule centres; the fuzzy output is then K_c^T e_hat
    within 1 % anywhere inside the grid, and stays at its edge value outside it.
    """
    law = DafcSlipLaw()
    np.testing.assert_allclose(law.initial_consequents,
                               law.basis.rule_centres() @ law.feedback_gain)
    rng = np.random.default_rng(1)
    e1_centres = law.basis.slip_error_centres
    e2_centres = law.basis.slip_rate_error_centres
    points = np.column_stack((rng.uniform(e1_centres[1], e1_centres[-2], 500),
                              rng.uniform(e2_centres[1], e2_centres[-2], 500)))
    fuzzy = np.array([law.consequents @ law.basis(p) for p in points])
    linear = points @ law.feedback_gain
    scale = float(np.max(np.abs(linear)))
    assert np.max(np.abs(fuzzy - linear)) <= 0.01 * scale
    far = law.consequents @ law.basis(np.array([10.0, 100.0]))
    edge = law.consequents @ law.basis(np.array([e1_centres[-1], e2_centres[-1]]))
    assert far == pytest.approx(edge)


def test_positive_slip_error_raises_pressure_and_negative_releases():
    """b(v) > 0: more pressure rate, more slip.  Slip below the reference -> brake harder."""
    for error, sign in ((0.05, 1.0), (-0.05, -1.0)):
        law = DafcSlipLaw()
        assert math.copysign(1.0, law.update(error, 20.0, 0.0, 50.0)) == sign


def test_command_scales_with_the_inverse_input_gain():
    """u = (1/b(v)) * (slip acceleration): for the same error history the command is
    proportional to I*v/(R*K_b), the only vehicle dependence of the law.
    """
    pinned = VehicleConstants()
    other = VehicleConstants(wheel_radius_m=0.31, brake_gain_nm_per_bar=15.0,
                             wheel_inertia_kg_m2=1.2)
    errors = 0.01 * np.sin(np.linspace(0.0, 6.0, 200))
    commands = {}
    for label, vehicle, speed in (("pinned", pinned, 20.0), ("pinned_slow", pinned, 5.0),
                                  ("other", other, 20.0)):
        law = DafcSlipLaw(vehicle=vehicle, limits=UNLIMITED)
        commands[label] = np.array([law.update(e, speed, 0.0 if k == 0 else 1e-3, math.nan)
                                    for k, e in enumerate(errors)])
    ratio_speed = pinned.pressure_rate_per_slip_acceleration(5.0) \
        / pinned.pressure_rate_per_slip_acceleration(20.0)
    ratio_vehicle = other.pressure_rate_per_slip_acceleration(20.0) \
        / pinned.pressure_rate_per_slip_acceleration(20.0)
    np.testing.assert_allclose(commands["pinned_slow"], ratio_speed * commands["pinned"],
                               rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(commands["other"], ratio_vehicle * commands["pinned"],
                               rtol=1e-9, atol=1e-9)
    # I/(R*K_b) of the other car over that of the pinned one.
    assert ratio_vehicle == pytest.approx((1.2 / (0.31 * 15.0)) / (12.891 / (0.25 * 25.0)))


def test_observer_update_is_exact_for_any_time_step():
    """Without adaptation the observer is linear with constant matrices, propagated exactly:
    ten 1 ms steps and one 10 ms step of a held error give the same estimate.
    """
    gains = DafcGains(adaptation_rate_per_s3=0.0, supervisory_gain_per_s2=0.0)
    fine = DafcSlipLaw(gains=gains, limits=UNLIMITED)
    coarse = DafcSlipLaw(gains=gains, limits=UNLIMITED)
    for law in (fine, coarse):
        law.update(0.0, 20.0, 0.0, math.nan)
        law.update(0.02, 20.0, 1e-3, math.nan)  # the error jumps and is then held
    for _ in range(10):
        fine.update(0.02, 20.0, 1e-3, math.nan)
    coarse.update(0.02, 20.0, 1e-3, math.nan)
    # coarse has advanced 1 ms, fine 10 ms: bring coarse to the same time in one step of 9 ms.
    coarse.update(0.02, 20.0, 9e-3, math.nan)
    np.testing.assert_allclose(coarse.error_estimate, fine.error_estimate, rtol=1e-9,
                               atol=1e-12)


def test_observer_error_converges_for_a_held_error():
    law = DafcSlipLaw(limits=UNLIMITED, gains=DafcGains(adaptation_rate_per_s3=0.0))
    law.update(0.0, 20.0, 0.0, math.nan)
    residuals = []
    for _ in range(200):
        law.update(0.01, 20.0, 1e-3, math.nan)
        residuals.append(abs(law.observer_error))
    # Steady state of the observer (its model expects e to decay, the held e does not):
    # e_tilde1 = k2*e / (ko2 + k1*ko1 + k2).
    g = law.gains
    expected = g.slip_error_gain_per_s2 * 0.01 / (
        g.observer_gain_2_per_s2 + g.slip_rate_error_gain_per_s * g.observer_gain_1_per_s
        + g.slip_error_gain_per_s2)
    assert residuals[-1] == pytest.approx(expected, rel=1e-3)
    assert max(residuals[:20]) > 10 * expected


def test_projection_leaves_inward_and_interior_rates_alone():
    theta = np.array([3.0, 4.0])
    rate = np.array([1.0, 1.0])
    np.testing.assert_array_equal(project_onto_ball(theta, rate, 6.0), rate)      # inside
    inward = np.array([-1.0, -1.0])
    np.testing.assert_array_equal(project_onto_ball(theta, inward, 5.0), inward)  # on, inward


def test_projection_removes_the_outward_component_on_the_boundary():
    theta = np.array([3.0, 4.0])
    projected = project_onto_ball(theta, np.array([1.0, 1.0]), 5.0)
    assert float(theta @ projected) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(projected, [1.0, 1.0] - 7.0 / 25.0 * theta)


def test_adaptation_pushed_outward_reaches_the_bound_and_never_exceeds_it():
    """A held error the model cannot explain (no plant: the error never decays) drives the
    consequents steadily; the norm climbs to M and stays on it, sample after sample.
    """
    law = DafcSlipLaw(limits=UNLIMITED, gains=DafcGains(adaptation_bound_ratio=1.02))
    law.update(0.06, 20.0, 0.0, math.nan)
    norms = []
    for _ in range(20000):
        law.update(0.06, 20.0, 1e-3, math.nan)
        norms.append(law.adaptation_norm)
    assert max(norms) <= law.adaptation_bound * (1.0 + 1e-12)
    assert norms[-1] >= law.adaptation_bound * (1.0 - 1e-9)
    assert not np.allclose(law.consequents, law.initial_consequents)


def test_adaptation_bounded_under_random_errors_on_the_boundary():
    law = DafcSlipLaw(limits=UNLIMITED, gains=DafcGains(adaptation_bound_ratio=1.0))
    rng = np.random.default_rng(7)
    law.update(0.0, 15.0, 0.0, math.nan)
    for error in rng.normal(0.0, 0.05, 5000):
        law.update(float(error), 15.0, 1e-3, math.nan)
        assert law.adaptation_norm <= law.adaptation_bound * (1.0 + 1e-12)
    assert not np.allclose(law.consequents, law.initial_consequents)


def test_adaptation_is_frozen_while_the_actuator_saturates():
    limits = ActuatorLimits(pressure_rate_max_bar_s=1.0, pressure_max_bar=200.0)
    law = DafcSlipLaw(limits=limits)
    law.update(0.05, 20.0, 0.0, 50.0)
    for _ in range(500):
        assert law.update(0.05, 20.0, 1e-3, 50.0) == 1.0
        assert law.saturated
    np.testing.assert_array_equal(law.consequents, law.initial_consequents)


def test_pressure_at_its_maximum_counts_as_saturation():
    law = DafcSlipLaw()
    for k in range(200):
        command = law.update(0.05 - 1e-4 * k, 20.0, 0.0 if k == 0 else 1e-3, 200.0)
        assert command > 0.0 and law.saturated
    assert law.observer_error != 0.0
    np.testing.assert_array_equal(law.consequents, law.initial_consequents)


def test_adaptation_moves_when_not_saturated():
    law = DafcSlipLaw(limits=UNLIMITED)
    law.update(0.0, 20.0, 0.0, math.nan)
    for _ in range(100):
        law.update(0.01, 20.0, 1e-3, math.nan)
    assert not np.allclose(law.consequents, law.initial_consequents)


def test_reset_restores_the_initial_consequents_and_restart_keeps_them():
    law = DafcSlipLaw(limits=UNLIMITED)
    law.update(0.0, 20.0, 0.0, math.nan)
    for _ in range(100):
        law.update(0.01, 20.0, 1e-3, math.nan)
    learned = law.consequents.copy()
    law.restart()
    np.testing.assert_array_equal(law.consequents, learned)
    assert law.error_estimate is None
    law.reset()
    np.testing.assert_array_equal(law.consequents, law.initial_consequents)


def _run(law, errors, dt_s=0.001):
    return [law.update(e, 20.0, 0.0 if k == 0 else dt_s, 50.0) for k, e in enumerate(errors)]


@pytest.mark.unit
def test_retune_keeps_the_learned_consequents_and_the_error_estimate_on_the_same_rules():
    errors = [0.02 * math.sin(0.3 * k) for k in range(60)]
    law = DafcSlipLaw(gains=DafcGains(adaptation_rate_per_s3=1e6))
    _run(law, errors)
    learned, estimate = law.consequents.copy(), law.error_estimate.copy()
    assert not np.allclose(learned, law.initial_consequents)  # it did learn
    law.retune(DafcGains(adaptation_rate_per_s3=1e6, supervisory_gain_per_s2=50.0))
    np.testing.assert_array_equal(law.consequents, learned)
    np.testing.assert_array_equal(law.error_estimate, estimate)
    assert law.gains.supervisory_gain_per_s2 == 50.0


@pytest.mark.unit
def test_retune_scales_the_consequents_into_a_smaller_bound():
    law = DafcSlipLaw(gains=DafcGains(adaptation_rate_per_s3=1e6))
    _run(law, [0.05] * 200)
    law.retune(DafcGains(adaptation_rate_per_s3=1e6, adaptation_bound_ratio=1.0,
                         slip_error_gain_per_s2=100.0))
    assert np.linalg.norm(law.consequents) == pytest.approx(law.adaptation_bound, rel=1e-12)


@pytest.mark.unit
def test_retune_to_another_rule_base_restarts_the_consequents_and_keeps_running():
    law = DafcSlipLaw(gains=DafcGains(adaptation_rate_per_s3=1e6))
    _run(law, [0.03] * 50)
    gains = DafcGains(slip_error_centres=(-0.1, 0.0, 0.1), slip_rate_error_centres=(-2.0, 2.0))
    law.retune(gains)
    assert law.consequents.shape == (6,)
    np.testing.assert_array_equal(law.consequents, law.initial_consequents)
    # The interval under way integrates without the old rules' basis vector.
    commands = [law.update(0.03, 20.0, 0.001, 50.0) for _ in range(5)]
    assert all(math.isfinite(c) for c in commands)


def _onset_until_handover(law: DafcSlipLaw, reference_at, slip_rate_per_s: float,
                          speed_m_s: float = 20.0, step_s: float = 1e-3) -> float:
    """Feed the onset samples (slip rising at slip_rate_per_s, lambda_d = reference_at(t),
    pressure rising) until the law hands over; returns the time of the hand-over, s.
    """
    for k in range(1000):
        t = k * step_s
        slip = slip_rate_per_s * t
        law.update(reference_at(t) - slip, speed_m_s, 0.0 if k == 0 else step_s, 2.0 * k, slip)
        if not law.onset:
            return t
    raise AssertionError("the onset never handed over")


def test_handover_error_rate_counts_the_rise_of_the_reference():
    """At the hand-over the observer restarts from e and e_dot = d(lambda_d)/dt - d(lambda)/dt:
    lambda_d rising at 1/s while the slip rises at 2/s is an error closing at 1/s, not 2/s.
    """
    law = DafcSlipLaw()
    t = _onset_until_handover(law, lambda t: 0.1 + 1.0 * t, 2.0)
    assert 2.0 * t >= 0.6 * 0.1  # handed over at 0.6*lambda_d (predicted slip), not before
    assert law.error_estimate[0] == pytest.approx(0.1 + t - 2.0 * t)
    assert law.error_estimate[1] == pytest.approx(1.0 - 2.0, rel=1e-6)


def test_the_references_rate_at_the_handover_is_a_rise_at_most_the_slips():
    """A step of lambda_d down inside the rate window (the road changed, theta_hat jumped) is
    no rate: e_dot = -d(lambda)/dt.  A reference rising faster than the slip counts at the
    slip's rate (e_dot = 0): the law is not told to brake harder than the onset did.
    """
    law = DafcSlipLaw()
    t = _onset_until_handover(law, lambda t: 0.3 if t < 0.02 else 0.04, 2.0)
    assert t == pytest.approx(0.02)
    assert law.error_estimate[1] == pytest.approx(-2.0, rel=1e-6)
    law = DafcSlipLaw()
    _onset_until_handover(law, lambda t: 0.01 + 3.0 * t, 2.0)
    assert law.error_estimate[1] == pytest.approx(0.0, abs=1e-9)


def _law_behind_a_slow_brake(slip_rate_per_s: float) -> tuple[DafcSlipLaw, dict]:
    """A tracking law (onset over) on an identified schedule with a 20 ms + 5 ms brake, its
    slip rate scripted: set ``rate["value"]`` (1/s) between updates.
    """
    from abs_controller.identification import SCHEDULE_IDENTIFIED, Schedule

    law = DafcSlipLaw()
    law.onset = False
    law.identifier.schedule = lambda *_: Schedule(law.identifier.starting_gain, 0.0, 0.02,
                                                  0.005, False, SCHEDULE_IDENTIFIED)
    rate = {"value": slip_rate_per_s}
    law.identifier.slip_rate_per_s = lambda: rate["value"]
    return law, rate


def test_a_predicted_excursion_below_the_reference_is_no_release():
    """The full release at a mu drop needs the slip above lambda_d: an omega jump (a toothed
    wheel's edge) that predicts an excursion from a slip below lambda_d leaves the law's own
    command; the same prediction from a slip above lambda_d releases at -U_max.
    """
    commands = {}
    for label, slip in (("below", 0.05), ("above", 0.12)):
        law, _ = _law_behind_a_slow_brake(20.0)  # +0.5 of slip over the 25 ms dead time
        commands[label] = law.update(0.1 - slip, 20.0, 0.0, 50.0, slip)
    limit = ActuatorLimits().pressure_rate_max_bar_s
    assert commands["above"] == -limit
    assert commands["below"] > 0.0  # the law's own command for a slip below lambda_d


def test_after_a_release_the_wheel_spins_up_with_the_caliper_empty_until_the_law_asks():
    """A mu drop's release runs at -U_max while the caliper holds pressure and sends 0 once it
    reads empty (-U_max would only wind the brake's lag down).  While the wheel then spins back
    with the slip still above lambda_d, the release holds and the observer follows the measured
    error and its rate (carried over, its rate estimate had the law brake again at a slip far
    above lambda_d); it ends at the first sample the law asks for pressure.
    """
    law, slip_rate = _law_behind_a_slow_brake(20.0)
    limit = ActuatorLimits().pressure_rate_max_bar_s
    reference = 0.1
    assert law.update(reference - 0.5, 20.0, 0.0, 50.0, 0.5) == -limit     # the mu drop
    slip_rate["value"] = -0.3                                                  # spinning back
    assert law.update(reference - 0.45, 20.0, 0.001, 0.0, 0.45) == 0.0      # caliper empty
    slip = 0.3   # predicted excursion 0.3 - 0.0075 - 0.1 < RELEASE_SLIP_MARGIN: the law's turn
    commands = []
    while slip > reference:
        commands.append(law.update(reference - slip, 20.0, 0.001, 0.0, slip))
        if law._releasing:
            np.testing.assert_allclose(law.error_estimate, [reference - slip, 0.3])
        else:
            break
        slip -= 0.001
    assert commands[:-1] and all(command == 0.0 for command in commands[:-1])
    assert commands[-1] > 0.0 and reference < slip < reference + 0.05


def test_the_spin_up_release_ends_only_inside_the_rule_grid():
    """Beyond the grid's edge (e < -0.1) the fuzzy output holds its edge value, so at a low
    bandwidth a fast spin-up alone makes it ask for pressure at a slip far above lambda_d:
    the release holds until the error is inside the grid.
    """
    law, slip_rate = _law_behind_a_slow_brake(20.0)
    reference, edge = 0.1, law.basis.slip_error_centres[0]
    law.update(reference - 0.5, 20.0, 0.0, 50.0, 0.5)      # the mu drop: -U_max
    slip_rate["value"] = -1.0
    slip, commands = 0.45, []
    while law._releasing or not commands:
        commands.append(law.update(reference - slip, 20.0, 0.001, 0.0, slip))
        slip -= 0.002
    slip += 0.002    # the slip of the sample that ended the release
    assert all(command == 0.0 for command in commands[:-1]) and commands[-1] > 0.0
    assert reference - slip >= edge > reference - (slip + 0.002)
