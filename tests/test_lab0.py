"""Lab 0 and coursekit.neural: the gates on their truth tables, backpropagation against finite
differences and torch autograd, training on the real digits, and the grading of the lab
(the blank lab scores 0, the solution full marks)."""

from pathlib import Path

import numpy as np
import pytest
import torch
from labharness import assert_blank_scores_zero, assert_full_marks, grade_solution_and_blank

from coursekit import neural
from coursekit.checking import Case
from coursekit.grading import load_lab
from coursekit.labs.lab0 import ACCURACY_AT_LEAST, TRUTH_TABLE, check, digits, lab

ROOT = Path(__file__).resolve().parents[1]
SOLUTION = ROOT / "solutions" / "lab0_neural_networks.ipynb"


def test_nand_perceptron_and_half_adder_truth_tables():
    assert [neural.nand(a, b) for a, b in TRUTH_TABLE] == [1, 1, 1, 0]
    assert [neural.half_adder(a, b) for a, b in TRUTH_TABLE] == [(0, 0), (1, 0), (1, 0), (0, 1)]
    x = np.array(TRUTH_TABLE)
    assert neural.nand(x[:, 0], x[:, 1]).tolist() == [1, 1, 1, 0]  # a batch at once
    assert neural.perceptron([1.0, 1.0], -2.0, [1.0, 1.0]) == 0  # on the line: does not fire


def test_sigmoid_is_stable_and_smooth():
    z = np.array([-800.0, -1.0, 0.0, 1.0, 800.0])
    s = neural.sigmoid(z)
    assert np.isfinite(s).all() and s[0] == 0.0 and s[-1] == 1.0 and s[2] == 0.5
    np.testing.assert_allclose(neural.sigmoid(z[1:4]), 1 / (1 + np.exp(-z[1:4])), rtol=1e-15)
    h = 1e-6
    np.testing.assert_allclose(neural.sigmoid_prime(z[1:4]),
                               (neural.sigmoid(z[1:4] + h) - neural.sigmoid(z[1:4] - h)) / (2 * h),
                               atol=1e-9)


def _finite_differences(params, X, Y, h=1e-6):
    grads = []
    for i, p in enumerate(params):
        g = np.zeros_like(p)
        for index in np.ndindex(p.shape):
            plus, minus = [q.copy() for q in params], [q.copy() for q in params]
            plus[i][index] += h
            minus[i][index] -= h
            g[index] = (neural.quadratic_cost(plus, X, Y) -
                        neural.quadratic_cost(minus, X, Y)) / (2 * h)
        grads.append(g)
    return grads


@pytest.mark.parametrize("sizes", [(64, 15, 10), (3, 4, 5, 2)])
def test_backprop_equals_finite_differences_and_torch_autograd(sizes):
    X_train, labels, _, _ = digits()
    rng = np.random.default_rng(1)
    params = neural.init_network(sizes, seed=1)
    X = X_train[:10] if sizes[0] == 64 else rng.random((6, sizes[0]))
    Y = neural.one_hot(labels[:10] if sizes[0] == 64 else rng.integers(sizes[-1], size=6),
                       sizes[-1])
    grads = neural.backprop(params, X, Y)
    assert [g.shape for g in grads] == [p.shape for p in params]
    fd = _finite_differences(params, X, Y)
    assert max(np.abs(g - f).max() for g, f in zip(grads, fd)) < 1e-6
    tensors = [torch.tensor(p, requires_grad=True) for p in params]
    a = torch.tensor(X)
    for W, b in zip(tensors[::2], tensors[1::2]):
        a = torch.sigmoid(a @ W.T + b)
    (0.5 * ((a - torch.tensor(Y)) ** 2).sum() / len(X)).backward()
    assert max(np.abs(t.grad.numpy() - g).max() for t, g in zip(tensors, grads)) < 1e-12


def test_sgd_learns_the_digits_over_seeds():
    """Nielsen's settings on the 8x8 digits: 96-98 % measured for seeds 0-4; the lab asks 80."""
    X_train, labels_train, X_test, labels_test = digits()
    assert (len(X_train), len(X_test)) == (1300, 497) and X_train.max() <= 1.0
    scores = []
    for seed in (0, 1, 2):
        run = neural.sgd(neural.init_network((64, 15, 10), seed), X_train,
                         neural.one_hot(labels_train), 30, 10, 3.0, seed=seed,
                         test=(X_test, labels_test))
        assert run.costs[-1] < run.costs[0]
        scores.append(run.test_accuracy[-1])
    assert min(scores) >= 0.95 > ACCURACY_AT_LEAST, scores


def test_checks_reject_wrong_answers():
    assert not check("q1", lambda w, b, x: int(np.dot(w, x) + b >= 0), quiet=True)  # fires on 0
    assert "expected a bit" in str(check("q1", lambda w, b, x: True, quiet=True))
    assert not check("q2", lambda x1, x2: int(not (x1 or x2)), quiet=True)  # NOR
    report = check("q3", lambda x1, x2: (x1 | x2, x1 & x2), quiet=True)  # OR for the sum
    assert not report and "sum: expected 0, got 1" in str(report)
    assert not check("q4", np.tanh, quiet=True)

    def no_sigma_prime(W1, b1, W2, b2, X, Y):  # BP1 without sigma'(z^L)
        grads = list(neural.backprop((W1, b1, W2, b2), X, Y))
        a = neural.feedforward((W1, b1, W2, b2), X)
        grads[3] = (a - Y).mean(axis=0)
        return tuple(grads)

    assert not check("q6", no_sigma_prime, quiet=True)
    untrained = lab["q7"].judge_answer(lab["q7"].cases()[0], neural.init_network((64, 15, 10)))
    assert not untrained.passed and "should reach 80%" in untrained.message
    assert "shape (15, 64)" in lab["q7"].judge_answer(
        lab["q7"].cases()[0], neural.init_network((64, 10, 10))).message


def _nielsen_loop(X, labels, epochs, batch_size, eta, seed, bug=None):
    """q7's loop as a student writes it (the solution's), or with a typical ``bug``."""
    rng = np.random.default_rng(seed)
    params = [rng.standard_normal((15, 64)), rng.standard_normal(15),
              rng.standard_normal((10, 15)), rng.standard_normal(10)]
    Y = np.eye(10)[labels]
    for _ in range(1 if bug == "one epoch" else epochs):
        order = rng.permutation(len(X))
        for start in range(0, len(X), batch_size):
            batch = order[start:start + batch_size]
            grads = neural.backprop(tuple(params), X[batch], Y[batch])
            if bug == "summed gradient":
                grads = [g * len(batch) for g in grads]
            elif bug == "gradient ascent":
                grads = [-g for g in grads]
            params = [p - eta * g for p, g in zip(params, grads)]
            if bug == "one minibatch per epoch":
                break
    return tuple(params)


@pytest.mark.parametrize("bug", ["one epoch", "summed gradient", "gradient ascent",
                                 "one minibatch per epoch"])
def test_buggy_training_loops_miss_the_mark(bug):
    """80 % (lowered from 90 so that unlucky honest runs pass) still fails the loops students
    get wrong: measured 0.47-0.69 (one epoch), 0.03-0.13 (summed, ascent), 0.20-0.33 (one
    minibatch an epoch) over seeds 0-3."""
    X_train, labels_train, _, _ = digits()
    case = lab["q7"].cases()[0]
    assert not lab["q7"].judge_answer(case, _nielsen_loop(X_train, labels_train, 30, 10, 3.0, 0,
                                                          bug)).passed


def test_an_honest_run_that_never_learns_one_digit_keeps_its_marks():
    """Nielsen's loop written as the solution writes it, on the hidden draw of seed 54: the
    start saturates and one digit class is never learned (86 %); correct code, full marks."""
    X_train, labels_train, X_test, labels_test = digits()
    rng = np.random.default_rng(54)  # as the solution's hidden cell draws a q7 case
    keep = np.sort(rng.choice(len(X_train), int(rng.integers(900, len(X_train) + 1)),
                              replace=False))
    seed = int(rng.integers(1000))
    params = _nielsen_loop(X_train[keep], labels_train[keep], 30, 10, 3.0, seed)
    assert neural.accuracy(params, X_test, labels_test) < 0.9  # the unlucky start
    case = Case(X_train[keep], labels_train[keep], 30, 10, 3.0, seed,
                description="a stuck honest run")
    assert lab["q7"].judge_answer(case, tuple(params)).passed


def test_hidden_cases_are_there_and_of_the_same_kinds():
    _, graded = load_lab(str(SOLUTION))
    rng = np.random.default_rng(7)
    for qid, q in graded.questions.items():
        public, every = q.cases(), q.cases(rng)
        assert len(every) > len(public), qid
        kinds = {tuple(type(a).__name__ for a in c.args) for c in every}
        assert kinds == {tuple(type(a).__name__ for a in c.args) for c in public} or \
            qid == "q1", (qid, kinds)  # q1's bias is a float or numpy float


def test_solution_gets_full_marks_and_blank_lab_zero(tmp_path):
    solution, blank = grade_solution_and_blank(SOLUTION, tmp_path, timeout=600)
    assert solution["total"] == solution["max"] == lab.max_points == 12
    assert_full_marks(solution, solution["questions"])
    assert_blank_scores_zero(blank, blank["questions"])


def test_perceptron_explorer_names_the_gate_it_draws():
    import matplotlib.pyplot as plt

    from coursekit import neural_widgets

    for (w1, w2, b), gate in [((-2.0, -2.0, 3.0), "NAND"), ((1.0, 1.0, -1.5), "AND"),
                              ((1.0, 1.0, -0.5), "OR"), ((1.0, 0.0, -0.5), "")]:
        fig = neural_widgets.perceptron_figure(w1, w2, b)
        title = fig.axes[1].get_title()
        assert title.endswith(f": {gate}") if gate else title == "truth table", title
        plt.close(fig)
    assert neural_widgets.perceptron_explorer().png.startswith(b"\x89PNG")
