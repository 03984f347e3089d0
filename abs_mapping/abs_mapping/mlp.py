"""A small feedforward network with hand-written back-propagation and Adam (numpy only).

Layers: ``inputs -> tanh -> ... -> tanh -> linear output``.  Layer ``i`` maps a batch ``(n, a)``
to ``(n, b)`` as ``h @ weights[i] + biases[i]`` with ``weights[i]`` shaped ``(a, b)``.  tanh keeps
the learnt surface smooth (the slip reference feeds a controller that differentiates it in
effect through the loop lambda -> omega -> lambda_d).

Training is full-batch and deterministic: same seed, same data, same result on the same machine.

No ROS import.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class NetworkWeights:
    """Weights and biases of every layer (mutable: the optimiser updates them in place).

    Attributes:
        weights: list of arrays, ``weights[i]`` shaped (fan_in, fan_out).
        biases: list of arrays, ``biases[i]`` shaped (fan_out,).
    """

    weights: list
    biases: list

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        return (self.weights[0].shape[0],) + tuple(w.shape[1] for w in self.weights)

    def arrays(self) -> list:
        """Every parameter array, weights first (the order the optimiser state follows)."""
        return list(self.weights) + list(self.biases)


def initial_weights(layer_sizes, seed: int) -> NetworkWeights:
    """LeCun-normal weights (std 1/sqrt(fan_in), suited to tanh) and zero biases.

    Args:
        layer_sizes: e.g. (2, 16, 16, 1).
        seed: seed of numpy's default generator (PCG64): fixes the initial weights exactly.
    """
    sizes = tuple(int(n) for n in layer_sizes)
    if len(sizes) < 2 or min(sizes) < 1:
        raise ValueError(f"need at least an input and an output layer, got {layer_sizes}")
    rng = np.random.default_rng(seed)
    weights = [rng.normal(0.0, 1.0 / np.sqrt(fan_in), size=(fan_in, fan_out))
               for fan_in, fan_out in zip(sizes[:-1], sizes[1:])]
    biases = [np.zeros(fan_out) for fan_out in sizes[1:]]
    return NetworkWeights(weights=weights, biases=biases)


def forward(net: NetworkWeights, inputs: np.ndarray) -> list:
    """Activations of every layer for a batch.

    Args:
        inputs: array (n, layer_sizes[0]).

    Returns:
        list ``[inputs, hidden_1, ..., output]``; hidden layers are tanh outputs, the last is
        the linear output (n, layer_sizes[-1]).
    """
    activations = [np.asarray(inputs, dtype=float)]
    last = len(net.weights) - 1
    for i, (w, b) in enumerate(zip(net.weights, net.biases)):
        pre = activations[-1] @ w + b
        activations.append(pre if i == last else np.tanh(pre))
    return activations


def backward(net: NetworkWeights, activations: list, output_gradient: np.ndarray) -> NetworkWeights:
    """Gradients of a loss with respect to every weight and bias (back-propagation).

    Args:
        activations: the list returned by :func:`forward` for the batch.
        output_gradient: d loss / d output, shaped like the output (n, layer_sizes[-1]).

    Returns:
        NetworkWeights holding the gradients (same shapes as ``net``).
    """
    weight_grads = [None] * len(net.weights)
    bias_grads = [None] * len(net.biases)
    delta = output_gradient  # d loss / d pre-activation of the current layer
    for i in range(len(net.weights) - 1, -1, -1):
        weight_grads[i] = activations[i].T @ delta
        bias_grads[i] = delta.sum(axis=0)
        if i > 0:
            # tanh'(pre) = 1 - tanh(pre)^2, and activations[i] is tanh(pre) of layer i - 1.
            delta = (delta @ net.weights[i].T) * (1.0 - activations[i] ** 2)
    return NetworkWeights(weights=weight_grads, biases=bias_grads)


class Adam:
    """Adam optimiser (Kingma & Ba 2015) with bias correction, updating weights in place.

    Args:
        net: the weights it will update (its moment estimates start at zero).
        beta1, beta2: decay rates of the first and second moment estimates.
        epsilon: added to the root of the second moment (guards the division).
    """

    def __init__(self, net: NetworkWeights, beta1: float = 0.9, beta2: float = 0.999,
                 epsilon: float = 1e-8):
        self.beta1, self.beta2, self.epsilon = beta1, beta2, epsilon
        self.first_moment = [np.zeros_like(a) for a in net.arrays()]
        self.second_moment = [np.zeros_like(a) for a in net.arrays()]
        self.steps = 0

    def step(self, net: NetworkWeights, grads: NetworkWeights, learning_rate: float) -> None:
        self.steps += 1
        correction1 = 1.0 - self.beta1 ** self.steps
        correction2 = 1.0 - self.beta2 ** self.steps
        for param, grad, m, v in zip(net.arrays(), grads.arrays(), self.first_moment,
                                     self.second_moment):
            m *= self.beta1
            m += (1.0 - self.beta1) * grad
            v *= self.beta2
            v += (1.0 - self.beta2) * grad * grad
            param -= learning_rate * (m / correction1) / (np.sqrt(v / correction2) + self.epsilon)


def fit_least_squares(net: NetworkWeights, inputs: np.ndarray, targets: np.ndarray,
                      iterations: int, peak_learning_rate: float,
                      final_learning_rate: float) -> np.ndarray:
    """Full-batch Adam on the mean squared error, cosine-annealed learning rate.

    The learning rate falls from ``peak_learning_rate`` to ``final_learning_rate`` along half a
    cosine: large steps find the shape, small ones polish the fit.

    Args:
        inputs: (n, layer_sizes[0]) normalised inputs.
        targets: (n, layer_sizes[-1]) normalised targets.

    Returns:
        mean squared error before each update, shape (iterations,); ``net`` is updated in place.
    """
    inputs = np.asarray(inputs, dtype=float)
    targets = np.asarray(targets, dtype=float)
    if inputs.shape[0] != targets.shape[0] or inputs.shape[0] == 0:
        raise ValueError(f"inputs {inputs.shape} and targets {targets.shape} do not pair up")
    optimiser = Adam(net)
    losses = np.empty(iterations)
    count = inputs.shape[0]
    for k in range(iterations):
        activations = forward(net, inputs)
        error = activations[-1] - targets
        losses[k] = np.mean(error ** 2)
        grads = backward(net, activations, (2.0 / (count * targets.shape[1])) * error)
        anneal = 0.5 * (1.0 + np.cos(np.pi * k / iterations))
        rate = final_learning_rate + (peak_learning_rate - final_learning_rate) * anneal
        optimiser.step(net, grads, rate)
    return losses


class TwoInputEvaluator:
    """Fast single-sample forward pass of a 2 -> h -> h -> 1 tanh network (~10 us a call).

    Batch evaluation through :func:`forward` costs tens of microseconds of numpy overhead for
    one sample; this keeps the transposed weights contiguous and does one small matvec per
    layer.  It matches :func:`forward` to rounding (~1e-15).
    """

    def __init__(self, net: NetworkWeights):
        sizes = net.layer_sizes
        if len(sizes) != 4 or sizes[0] != 2 or sizes[-1] != 1:
            raise ValueError(f"needs a 2 -> h -> h -> 1 network, got {sizes}")
        first, second, last = net.weights
        self._first_column0 = first[0].copy()
        self._first_column1 = first[1].copy()
        self._first_bias = net.biases[0].copy()
        self._second = np.ascontiguousarray(second.T)
        self._second_bias = net.biases[1].copy()
        self._last = last[:, 0].copy()
        self._last_bias = float(net.biases[2][0])

    def __call__(self, input0: float, input1: float) -> float:
        hidden = np.tanh(self._first_column0 * input0 + self._first_column1 * input1
                         + self._first_bias)
        hidden = np.tanh(self._second @ hidden + self._second_bias)
        return float(self._last @ hidden) + self._last_bias
