"""Lab 0, from the perceptron to a neural network: reference answers, public checks, judges.

Students import ``check`` from here (``check("q1", perceptron_output)``). The grader uses the same
questions plus the hidden cases of the solution notebook: random weights, inputs and networks
drawn at grading time, so the expected outputs and gradients are exact. The logic gates are
checked on their whole truth tables. The training loop (q7) cannot match a reference bit for
bit (every student shuffles their own way); it is judged by outcome, the accuracy of the
trained network on held-out digits it never saw.
"""

from __future__ import annotations

import functools
import itertools

import numpy as np

from coursekit import neural
from coursekit.checking import Case, Lab

lab = Lab("lab0_neural_networks")
check = lab.check

#: What the answers must not call: coursekit's own versions of them.
FORBID = [f"coursekit.neural.{name}" for name in (
    "step", "perceptron", "nand", "half_adder", "sigmoid", "sigmoid_prime", "feedforward",
    "backprop", "sgd", "quadratic_cost", "accuracy")]

TRUTH_TABLE = list(itertools.product((0, 1), repeat=2))


def _bit_judge(case, expected, got):
    if isinstance(got, bool) or not isinstance(got, (int, np.integer)) or got not in (0, 1):
        return f"expected a bit, the int 0 or 1, got {type(got).__name__} {got!r}"
    return None if got == expected else f"expected {expected}, got {got}"


# -- q1: a perceptron ------------------------------------------------------------------------------
@lab.question("q1", name="perceptron_output", points=1, forbid=FORBID, judge=_bit_judge,
              title="A perceptron's output (Nielsen eq. 2)")
def q1(w, b, x):
    return neural.perceptron(w, b, x)


@q1.public_cases
def _():
    nand_w, nand_b = neural.NAND_WEIGHTS, neural.NAND_BIAS
    cases = [Case(nand_w.copy(), nand_b, np.array(x, dtype=float),
                  description=f"w = (-2, -2), b = 3, x = {x}") for x in TRUTH_TABLE]
    return cases + [
        Case(np.array([1.0, 1.0]), -2.0, np.array([1.0, 1.0]),
             description="w . x + b = 0 exactly: the output is 0 (it must be > 0 to fire)"),
        Case(np.array([0.5, -1.0, 2.0]), -0.25, np.array([1.0, 0.3, 0.1]),
             description="three inputs, w . x + b = 0.15: fires"),
    ]


# -- q2, q3: NAND and the half adder ----------------------------------------------------------------
@lab.question("q2", name="nand_gate", points=1, judge=_bit_judge, forbid=FORBID,
              title="NAND by a perceptron")
def q2(x1, x2):
    return neural.nand(x1, x2)


@q2.public_cases
def _():
    return [Case(x1, x2, description=f"NAND({x1}, {x2})") for x1, x2 in TRUTH_TABLE]


def _adder_judge(case, expected, got):
    if not isinstance(got, (tuple, list)) or len(got) != 2:
        return f"expected a pair (sum, carry), got {type(got).__name__} {got!r}"
    for what, e, g in zip(("sum", "carry"), expected, got):
        message = _bit_judge(case, e, g)
        if message:
            return f"{what}: {message}"
    return None


@lab.question("q3", name="half_adder", points=2, judge=_adder_judge, forbid=FORBID,
              title="A half adder of NAND perceptrons")
def q3(x1, x2):
    return neural.half_adder(x1, x2)


@q3.public_cases
def _():
    return [Case(x1, x2, description=f"{x1} + {x2}: sum {x1 ^ x2}, carry {x1 & x2}")
            for x1, x2 in TRUTH_TABLE]


# -- q4: the sigmoid ---------------------------------------------------------------------------------
@lab.question("q4", name="sigmoid", points=1, forbid=FORBID, atol=1e-12,
              title="The sigmoid neuron's activation (Nielsen eq. 3)")
def q4(z):
    return neural.sigmoid(z)


@q4.public_cases
def _():
    return [Case(np.array([0.0]), description="sigma(0) = 0.5"),
            Case(np.linspace(-6, 6, 13), description="z from -6 to 6"),
            Case(np.array([[-50.0, 50.0], [-800.0, 800.0]]),
                 description="large |z|, a 2x2 array: 0 and 1, no NaN")]


# -- q5, q6: the forward pass and backpropagation ------------------------------------------------
def _random_network(rng, n_in, n_hidden, n_out, n):
    W1, b1, W2, b2 = neural.init_network((n_in, n_hidden, n_out), seed=int(rng.integers(2**31)))
    X = rng.random((n, n_in))
    Y = neural.one_hot(rng.integers(n_out, size=n), n_out)
    return W1, b1, W2, b2, X, Y


@lab.question("q5", name="feedforward", points=2, forbid=FORBID, atol=1e-9,
              title="The forward pass of a one-hidden-layer network (Nielsen eq. 25)")
def q5(W1, b1, W2, b2, X):
    return neural.feedforward((W1, b1, W2, b2), X)


@q5.public_cases
def _():
    W1 = np.array([[1.0, -1.0], [0.5, 0.5], [0.0, 2.0]])
    b1 = np.array([0.0, -0.5, 1.0])
    W2 = np.array([[1.0, 1.0, -1.0]])
    b2 = np.array([0.5])
    *net, X, _ = _random_network(np.random.default_rng(5), 64, 15, 10, 20)
    return [Case(W1, b1, W2, b2, np.array([[0.0, 0.0]]), description="a 2-3-1 network, x = (0, 0)"),
            Case(W1, b1, W2, b2, np.array([[1.0, 0.0], [0.3, -2.0]]),
                 description="a 2-3-1 network, a batch of two inputs"),
            Case(*net, X, description="a random 64-15-10 network, 20 random inputs")]


@lab.question("q6", name="backprop", points=3, forbid=FORBID, atol=1e-9,
              title="Backpropagation (Nielsen BP1-BP4)")
def q6(W1, b1, W2, b2, X, Y):
    return neural.backprop((W1, b1, W2, b2), X, Y)


@q6.public_cases
def _():
    rng = np.random.default_rng(6)
    return [Case(*_random_network(rng, 2, 3, 1, 1), description="a 2-3-1 network, one example"),
            Case(*_random_network(rng, 4, 5, 3, 7), description="a 4-5-3 network, 7 examples"),
            Case(*_random_network(rng, 64, 15, 10, 10),
                 description="a 64-15-10 network, a minibatch of 10")]


# -- q7: training on real digits, judged by outcome ---------------------------------------------
#: The net must classify at least this fraction of the held-out digits right. Nielsen's settings
#: (30 epochs, minibatches of 10, eta 3, weights drawn N(0, 1)) give 0.94-0.98 on them; but 2.5 %
#: of correct runs (10 of 400 hidden draws of the solution's own loop) end with one digit class
#: never learned (a saturated start), at 0.859-0.899. An honest student must not lose points to
#: that: 0.80 lies 0.059 below the lowest correct run measured, and still fails a loop that
#: trains one epoch (0.47-0.69) or not at all (about 0.1). tests/test_lab0.py has such a run.
ACCURACY_AT_LEAST = 0.80
SHAPES = ((15, 64), (15,), (10, 15), (10,))


@functools.cache
def digits():
    """The split of the notebook: ``(X_train, labels_train, X_test, labels_test)``, seed 0."""
    return neural.load_digits_split(seed=0)


def _trained_judge(case, expected, got):
    if not isinstance(got, (tuple, list)) or len(got) != 4:
        return "expected the trained parameters (W1, b1, W2, b2)"
    params = []
    for name, shape, p in zip(("W1", "b1", "W2", "b2"), SHAPES, got):
        p = np.asarray(p)
        if p.shape != shape or p.dtype.kind not in "iuf":
            return f"{name}: expected an array of numbers of shape {shape}, got shape {p.shape}"
        if not np.isfinite(p).all():
            return f"{name} contains NaN or infinite values"
        params.append(p.astype(np.float64))
    _, _, X_test, labels_test = digits()
    score = neural.accuracy(tuple(params), X_test, labels_test)
    if score < expected:
        return (f"the trained network classifies {100 * score:.1f}% of the {len(X_test)} "
                f"held-out test digits right; it should reach {100 * expected:.0f}%")
    return None


@lab.question("q7", name="train_network", points=2, forbid=FORBID, judge=_trained_judge,
              partial=True, title="Minibatch SGD on handwritten digits (Nielsen eq. 20-21)")
def q7(X_train, labels_train, epochs, batch_size, eta, seed):
    """The reference is the accuracy the student's network must reach on the test digits."""
    return ACCURACY_AT_LEAST


@q7.public_cases
def _():
    X_train, labels_train, _, _ = digits()
    return [Case(X_train, labels_train, 30, 10, 3.0, 0,
                 description=f"{len(X_train)} training digits, 30 epochs, minibatches of 10, "
                             f"eta = 3, seed 0: at least {100 * ACCURACY_AT_LEAST:.0f}% of the "
                             "test digits right")]


__all__ = ["ACCURACY_AT_LEAST", "FORBID", "TRUTH_TABLE", "check", "digits"]
