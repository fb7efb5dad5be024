"""From the perceptron to a neural network, in numpy: Nielsen, *Neural Networks and Deep
Learning* (2015), chapters 1 and 2, the bridge the MIT 6.S094 lecture builds before deep RL.

* :func:`perceptron`: output 0 or 1 by the sign of ``w . x + b`` (Nielsen eq. 2);
  :func:`nand` is the perceptron with weights (-2, -2) and bias 3, and every logic circuit can
  be built from it: :func:`half_adder` (sum ``x1 XOR x2``, carry ``x1 AND x2``) of five NAND
  perceptrons (Nielsen ch. 1, "Perceptrons").
* :func:`sigmoid` (eq. 3-4) and its derivative :func:`sigmoid_prime`: a sigmoid neuron's
  output changes smoothly with its weights, which is what makes learning by small steps work.
* A network with one hidden layer: :func:`init_network`, :func:`feedforward` (eq. 25,
  ``a' = sigma(w a + b)``), :func:`quadratic_cost` (eq. 6), :func:`backprop` (the four equations
  BP1-BP4 of ch. 2), :func:`sgd` (minibatch stochastic gradient descent, eq. 20-21, with the
  gradient of each minibatch from one vectorised backpropagation), :func:`accuracy`.
* :func:`load_digits_split`: real handwritten digits, scikit-learn's bundled 8x8 copy of the
  UCI digits (1,797 images, shipped inside the package: nothing is downloaded), as Nielsen
  uses MNIST's 28x28 ones.

Conventions: a batch holds one example per **row**: inputs ``X`` (N, n_in), one-hot targets
``Y`` (N, n_out). A layer's weights ``W`` are (n_out, n_in) and biases ``b`` (n_out,), as
Nielsen's ``w^l_jk`` (and torch's ``nn.Linear``), so a layer computes ``X @ W.T + b``. A
network is a tuple of parameters ``(W1, b1, W2, b2)``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

__all__ = ["NAND_BIAS", "NAND_WEIGHTS", "TrainingRun", "accuracy", "backprop", "feedforward",
           "half_adder", "init_network", "load_digits_split", "nand", "one_hot", "perceptron",
           "quadratic_cost", "sgd", "sigmoid", "sigmoid_prime", "step"]

#: Nielsen's NAND perceptron: weights -2, -2 and bias 3 (outputs 1, 1, 1, 0 on 00, 01, 10, 11).
NAND_WEIGHTS, NAND_BIAS = np.array([-2.0, -2.0]), 3.0


# ----------------------------------------------------------------------------------------------
# Perceptrons
# ----------------------------------------------------------------------------------------------
def step(z):
    """The perceptron's activation: 1 where ``z > 0``, else 0 (ints)."""
    return (np.asarray(z) > 0).astype(np.int64)


def perceptron(w, b, x):
    """A perceptron's output (Nielsen eq. 2): 1 if ``w . x + b > 0``, else 0.

    ``w`` (n,), ``b`` a number, ``x`` one input (n,) or a batch (N, n). Returns an int, or an
    int array (N,) for a batch.
    """
    out = step(np.asarray(x, dtype=np.float64) @ np.asarray(w, dtype=np.float64) + b)
    return int(out) if out.ndim == 0 else out


def nand(x1, x2):
    """NAND of two bits by one perceptron (weights -2, -2, bias 3)."""
    return perceptron(NAND_WEIGHTS, NAND_BIAS, np.stack(np.broadcast_arrays(x1, x2), axis=-1))


def half_adder(x1, x2):
    """``(sum, carry)`` of two bits, from NAND perceptrons only (Nielsen ch. 1's circuit):
    ``n = NAND(x1, x2)``, ``sum = NAND(NAND(x1, n), NAND(x2, n))`` (XOR), ``carry =
    NAND(n, n)`` (AND)."""
    n = nand(x1, x2)
    return nand(nand(x1, n), nand(x2, n)), nand(n, n)


# ----------------------------------------------------------------------------------------------
# Sigmoid neurons and a network of them
# ----------------------------------------------------------------------------------------------
def sigmoid(z):
    """The logistic function ``1 / (1 + exp(-z))`` (Nielsen eq. 3), elementwise; computed as
    ``exp(z) / (1 + exp(z))`` for negative z so that no exponential overflows."""
    z = np.asarray(z, dtype=np.float64)
    e = np.exp(-np.abs(z))
    return np.where(z >= 0, 1.0 / (1.0 + e), e / (1.0 + e))


def sigmoid_prime(z):
    """The sigmoid's derivative ``sigma(z) (1 - sigma(z))``."""
    s = sigmoid(z)
    return s * (1.0 - s)


def init_network(sizes, seed: int = 0):
    """Parameters ``(W1, b1, W2, ...)`` of a network with layer sizes ``sizes`` (e.g.
    ``(64, 15, 10)``), all drawn from a standard normal distribution as Nielsen's ``Network``
    does, from ``np.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    params = []
    for n_in, n_out in itertools.pairwise(sizes):
        params += [rng.standard_normal((n_out, n_in)), rng.standard_normal(n_out)]
    return tuple(params)


def feedforward(params, X):
    """The output activations (N, n_out) of the network ``params`` for the inputs X (N, n_in):
    ``a^l = sigma(W^l a^{l-1} + b^l)`` layer after layer (Nielsen eq. 25)."""
    a = np.asarray(X, dtype=np.float64)
    for W, b in zip(params[::2], params[1::2]):
        a = sigmoid(a @ W.T + b)
    return a


def quadratic_cost(params, X, Y) -> float:
    """``C = 1/(2N) sum_x ||y(x) - a(x)||^2`` (Nielsen eq. 6), the mean over the batch."""
    return float(0.5 * np.sum((feedforward(params, X) - Y) ** 2) / len(X))


def backprop(params, X, Y):
    """The gradient of :func:`quadratic_cost` with respect to every parameter, by
    backpropagation (Nielsen ch. 2), for a whole batch at once:

    * BP1 ``delta^L = (a^L - y) * sigma'(z^L)``, the output error;
    * BP2 ``delta^l = ((W^{l+1})^T delta^{l+1}) * sigma'(z^l)``, the error one layer back;
    * BP3 ``dC/db^l = delta^l`` and BP4 ``dC/dW^l_jk = a^{l-1}_k delta^l_j``,

    each averaged over the N examples (the cost is a mean). Returns ``(dW1, db1, dW2, ...)``,
    the shapes of ``params``.
    """
    activations, zs = [np.asarray(X, dtype=np.float64)], []
    for W, b in zip(params[::2], params[1::2]):  # forward, keeping z and a of every layer
        zs.append(activations[-1] @ W.T + b)
        activations.append(sigmoid(zs[-1]))
    n = len(activations[0])
    delta = (activations[-1] - Y) * sigmoid_prime(zs[-1])  # BP1
    grads = []
    for layer in range(len(zs) - 1, -1, -1):
        grads[:0] = [delta.T @ activations[layer] / n, delta.sum(axis=0) / n]  # BP4, BP3
        if layer:
            delta = (delta @ params[2 * layer]) * sigmoid_prime(zs[layer - 1])  # BP2
    return tuple(grads)


def one_hot(labels, n_classes: int = 10) -> np.ndarray:
    """Targets ``y`` (N, n_classes): 1 at each label, 0 elsewhere (Nielsen's ``vectorized_result``)."""
    labels = np.asarray(labels, dtype=np.int64)
    return (labels[:, None] == np.arange(n_classes)).astype(np.float64)


def accuracy(params, X, labels) -> float:
    """The fraction of inputs whose most active output neuron is the label."""
    return float(np.mean(np.argmax(feedforward(params, X), axis=1) == np.asarray(labels)))


@dataclass
class TrainingRun:
    """What :func:`sgd` returns: the trained parameters, the cost on the training data after
    every epoch, and the test accuracy after every epoch (if test data was given)."""

    params: tuple
    costs: list = field(default_factory=list)
    test_accuracy: list = field(default_factory=list)


def sgd(params, X, Y, epochs: int, batch_size: int, eta: float, seed: int = 0,
        test=None, callback=None) -> TrainingRun:
    """Minibatch stochastic gradient descent (Nielsen ch. 1, eq. 20-21):

    every epoch, shuffle the training data (``np.random.default_rng(seed)``) and cut it into
    minibatches of ``batch_size``; for each, ``w <- w - eta * dC/dw`` with the minibatch's mean
    gradient from :func:`backprop`. ``test = (X_test, labels_test)`` records the accuracy after
    every epoch; ``callback(epoch, run)`` (optional) is called after each one.
    Returns a :class:`TrainingRun`; the ``params`` passed in are not changed.
    """
    rng = np.random.default_rng(seed)
    params = tuple(np.array(p, dtype=np.float64) for p in params)
    run = TrainingRun(params)
    for epoch in range(epochs):
        order = rng.permutation(len(X))
        for start in range(0, len(X), batch_size):
            batch = order[start:start + batch_size]
            grads = backprop(params, X[batch], Y[batch])
            params = tuple(p - eta * g for p, g in zip(params, grads))
        run.params = params
        run.costs.append(quadratic_cost(params, X, Y))
        if test is not None:
            run.test_accuracy.append(accuracy(params, *test))
        if callback is not None:
            callback(epoch, run)
    return run


# ----------------------------------------------------------------------------------------------
# Real handwritten digits, offline
# ----------------------------------------------------------------------------------------------
def load_digits_split(n_test: int = 497, seed: int = 0):
    """scikit-learn's 8x8 handwritten digits (1,797 images of 64 pixels, shipped inside the
    package), pixels scaled from 0..16 to [0, 1], shuffled with ``default_rng(seed)`` and split:
    ``(X_train, labels_train, X_test, labels_test)``, the last ``n_test`` images for testing."""
    from sklearn.datasets import load_digits  # reads a file inside scikit-learn: no download

    digits = load_digits()
    X, labels = digits.data / 16.0, digits.target.astype(np.int64)
    order = np.random.default_rng(seed).permutation(len(X))
    train, test = order[:-n_test], order[-n_test:]
    return X[train], labels[train], X[test], labels[test]
