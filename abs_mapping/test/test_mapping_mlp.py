"""Hand-written back-propagation, Adam and the fast evaluator of abs_mapping.mlp."""

import numpy as np
import pytest

from abs_mapping.mlp import (Adam, NetworkWeights, TwoInputEvaluator, backward, fit_least_squares,
                             forward, initial_weights)

pytestmark = pytest.mark.unit


def _loss(net, inputs, targets):
    return 0.5 * np.sum((forward(net, inputs)[-1] - targets) ** 2)


def test_backward_matches_central_finite_differences():
    rng = np.random.default_rng(3)
    net = initial_weights((2, 5, 4, 1), seed=11)
    for b in net.biases:
        b += rng.normal(0.0, 0.3, b.shape)  # non-zero biases exercise their gradient too
    inputs = rng.normal(size=(7, 2))
    targets = rng.normal(size=(7, 1))
    activations = forward(net, inputs)
    grads = backward(net, activations, activations[-1] - targets)
    step = 1e-6
    for param, grad in zip(net.arrays(), grads.arrays()):
        numeric = np.empty_like(param)
        for index in np.ndindex(param.shape):
            saved = param[index]
            param[index] = saved + step
            up = _loss(net, inputs, targets)
            param[index] = saved - step
            down = _loss(net, inputs, targets)
            param[index] = saved
            numeric[index] = (up - down) / (2.0 * step)
        np.testing.assert_allclose(grad, numeric, rtol=1e-6, atol=1e-8)


def test_first_adam_step_moves_every_parameter_by_the_learning_rate():
    # With bias correction the first step is lr * g / (|g| + eps): lr * sign(g).
    net = initial_weights((2, 3, 1), seed=0)
    before = [a.copy() for a in net.arrays()]
    grads = NetworkWeights(weights=[np.full((2, 3), 0.5), np.full((3, 1), -2.0)],
                           biases=[np.full(3, 1e-3), np.full(1, -4.0)])
    Adam(net).step(net, grads, learning_rate=0.01)
    for new, old, grad in zip(net.arrays(), before, grads.arrays()):
        np.testing.assert_allclose(new - old, -0.01 * np.sign(grad), rtol=1e-4)


def test_fit_learns_a_smooth_function_and_is_deterministic():
    rng = np.random.default_rng(1)
    inputs = rng.uniform(-1.0, 1.0, size=(200, 2))
    targets = (np.sin(2.0 * inputs[:, 0]) * inputs[:, 1])[:, None]
    runs = []
    for _ in range(2):
        net = initial_weights((2, 16, 16, 1), seed=4)
        losses = fit_least_squares(net, inputs, targets, iterations=1500,
                                   peak_learning_rate=0.01, final_learning_rate=1e-4)
        runs.append((net, losses))
    (net_a, losses_a), (net_b, losses_b) = runs
    assert losses_a[-1] < 1e-3 * losses_a[0]
    np.testing.assert_array_equal(losses_a, losses_b)
    for a, b in zip(net_a.arrays(), net_b.arrays()):
        np.testing.assert_array_equal(a, b)


def test_seed_fixes_the_initial_weights():
    same = [initial_weights((2, 16, 16, 1), seed=5) for _ in range(2)]
    other = initial_weights((2, 16, 16, 1), seed=6)
    for a, b, c in zip(same[0].arrays(), same[1].arrays(), other.arrays()):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(same[0].weights[0], other.weights[0])
    assert same[0].layer_sizes == (2, 16, 16, 1)


def test_single_sample_evaluator_matches_batch_forward():
    net = initial_weights((2, 16, 16, 1), seed=9)
    for b in net.biases:
        b += 0.1
    evaluate = TwoInputEvaluator(net)
    points = np.random.default_rng(2).uniform(-1.5, 1.5, size=(50, 2))
    batch = forward(net, points)[-1][:, 0]
    single = np.array([evaluate(a, b) for a, b in points])
    np.testing.assert_allclose(single, batch, rtol=0, atol=1e-13)
    assert isinstance(evaluate(0.1, 0.2), float)


def test_bad_shapes_are_rejected():
    with pytest.raises(ValueError, match="input and an output"):
        initial_weights((2,), seed=0)
    with pytest.raises(ValueError, match="input and an output"):
        initial_weights((2, 0, 1), seed=0)
    with pytest.raises(ValueError, match="2 -> h -> h -> 1"):
        TwoInputEvaluator(initial_weights((3, 16, 16, 1), seed=0))
    with pytest.raises(ValueError, match="2 -> h -> h -> 1"):
        TwoInputEvaluator(initial_weights((2, 16, 1), seed=0))
    with pytest.raises(ValueError, match="do not pair up"):
        fit_least_squares(initial_weights((2, 4, 1), seed=0), np.zeros((5, 2)), np.zeros((4, 1)),
                          iterations=1, peak_learning_rate=0.01, final_learning_rate=0.01)
