"""Interactive neural-network widgets for Lecture 0, each with a static fallback picture.

* :func:`perceptron_explorer`: sliders for a two-input perceptron's weights and bias over its
  decision line and truth table (:func:`perceptron_figure`).
* :func:`digit_training_player`: a 64-15-10 network learning the 8x8 digits, with sliders for
  its hidden neurons and learning rate and a play button over the epochs: the cost curve and a
  grid of test digits with the network's answers (:func:`digit_training_figure`).

All return an ipywidgets widget, live in Jupyter, with a static picture where no widget
frontend runs (see :mod:`coursekit.display`).
"""

from __future__ import annotations

import functools

import ipywidgets as widgets
import matplotlib.pyplot as plt
import numpy as np

from coursekit import neural
from coursekit.display import LiveFigure, float_slider

__all__ = ["digit_training", "digit_training_figure", "digit_training_player",
           "perceptron_explorer", "perceptron_figure"]


# ----------------------------------------------------------------------------------------------
# Lecture 0: a perceptron, and a network learning the digits
# ----------------------------------------------------------------------------------------------
_GATES = {(0, 0, 0, 1): "AND", (0, 1, 1, 1): "OR", (1, 1, 1, 0): "NAND", (1, 0, 0, 0): "NOR",
          (0, 1, 1, 0): "XOR", (1, 0, 0, 1): "XNOR"}


def perceptron_figure(w1=-2.0, w2=-2.0, b=3.0):
    """A two-input perceptron: its decision line ``w1 x1 + w2 x2 + b = 0`` over the plane, the
    side where it fires shaded, the four binary inputs coloured by its output (left), and its
    truth table, named when it is a logic gate (right)."""
    fig, (ax, table_ax) = plt.subplots(1, 2, figsize=(8, 3.8), width_ratios=[1.3, 1],
                                       layout="constrained")
    grid = np.linspace(-0.5, 1.5, 201)
    x1, x2 = np.meshgrid(grid, grid)
    fires = neural.perceptron([w1, w2], b, np.stack([x1.ravel(), x2.ravel()], axis=1)).reshape(x1.shape)
    ax.contourf(x1, x2, fires, levels=[-0.5, 0.5, 1.5], colors=["#f6d5d5", "#d5f0d5"])
    if w2 != 0:
        ax.plot(grid, -(w1 * grid + b) / w2, color="k")
    elif w1 != 0:
        ax.axvline(-b / w1, color="k")
    inputs = np.array([(0, 0), (0, 1), (1, 0), (1, 1)])
    outputs = neural.perceptron([w1, w2], b, inputs)
    for (a, c), out in zip(inputs, outputs):
        ax.scatter(a, c, s=160, color="tab:green" if out else "tab:red", edgecolor="k", zorder=3)
        ax.annotate(str(out), (a, c), xytext=(9, 7), textcoords="offset points", fontsize=12)
    ax.set(xlim=(-0.5, 1.5), ylim=(-0.5, 1.5), xlabel="$x_1$", ylabel="$x_2$", aspect="equal",
           title=f"${w1:+.1f}\\,x_1 {w2:+.1f}\\,x_2 {b:+.1f} > 0$: fires (green side)")
    gate = _GATES.get(tuple(int(o) for o in outputs), "")
    rows = [[str(a), str(c), str(o)] for (a, c), o in zip(inputs, outputs)]
    table_ax.axis("off")
    table = table_ax.table(cellText=rows, colLabels=["$x_1$", "$x_2$", "output"], loc="center",
                           cellLoc="center")
    table.scale(1, 2)
    table_ax.set_title(f"truth table{': ' + gate if gate else ''}", fontsize=12)
    return fig


def perceptron_explorer(w1=-2.0, w2=-2.0, b=3.0):
    """Sliders for a two-input perceptron's weights and bias over :func:`perceptron_figure`
    (the defaults are Nielsen's NAND perceptron)."""
    controls = {"w1": float_slider("weight w1", -4.0, 4.0, 0.1, w1, ".1f"),
                "w2": float_slider("weight w2", -4.0, 4.0, 0.1, w2, ".1f"),
                "b": float_slider("bias b", -5.0, 5.0, 0.1, b, ".1f")}
    return LiveFigure(perceptron_figure, controls)


def digit_training(data, hidden=15, eta=3.0, epochs=30, batch_size=10, seed=0):
    """Train a 64-hidden-10 sigmoid network on ``data = (X_train, labels_train, X_test,
    labels_test)`` by :func:`coursekit.neural.sgd`; returns the run and the parameters before
    training and after every epoch (``snapshots[k]``: after k epochs)."""
    X_train, labels_train, X_test, labels_test = data
    start = neural.init_network((X_train.shape[1], hidden, 10), seed=seed)
    snapshots = [start]
    run = neural.sgd(start, X_train, neural.one_hot(labels_train), epochs, batch_size, eta,
                     seed=seed, test=(X_test, labels_test),
                     callback=lambda epoch, run: snapshots.append(run.params))
    return run, snapshots


def digit_training_figure(data, run, snapshots, k, n_digits=24):
    """After ``k`` epochs: the cost and test accuracy per epoch (left, red line at k) and the
    first ``n_digits`` test digits with the network's answers, mistakes in red (right)."""
    X_train, labels_train, X_test, labels_test = data
    costs = [neural.quadratic_cost(snapshots[0], X_train, neural.one_hot(labels_train))] + list(run.costs)
    accs = [neural.accuracy(snapshots[0], X_test, labels_test)] + list(run.test_accuracy)
    fig = plt.figure(figsize=(12, 4.2), layout="constrained")
    left, right = fig.subfigures(1, 2, width_ratios=[1, 1.15])
    cost_ax = left.subplots()
    epochs = np.arange(len(costs))
    cost_ax.plot(epochs, costs, color="tab:blue", label="cost C on the training digits")
    cost_ax.set(xlabel="epoch", ylabel="quadratic cost C", ylim=(0, None))
    acc_ax = cost_ax.twinx()
    acc_ax.plot(epochs, accs, color="tab:green", label="accuracy on the test digits")
    acc_ax.set(ylabel="test accuracy", ylim=(0, 1))
    cost_ax.axvline(k, color="tab:red", linewidth=2, alpha=0.6)
    cost_ax.legend(handles=cost_ax.get_lines()[:1] + acc_ax.get_lines(), loc="center right",
                   fontsize="small")
    cost_ax.set_title(f"after {k} epochs: C = {costs[k]:.3f}, test accuracy "
                      f"{100 * accs[k]:.1f}%")
    predicted = np.argmax(neural.feedforward(snapshots[k], X_test[:n_digits]), axis=1)
    axes = right.subplots(3, int(np.ceil(n_digits / 3)))
    for ax, image, label, guess in zip(axes.flat, X_test, labels_test, predicted):
        ax.imshow(image.reshape(8, 8), cmap="gray_r")
        ax.set_title(str(guess), fontsize=10, color="black" if guess == label else "tab:red")
        ax.axis("off")
    right.suptitle("test digits and the network's answers (red: wrong)", fontsize=10)
    return fig


def digit_training_player(data, hidden=15, eta=3.0, epochs=30, batch_size=10, seed=0):
    """Sliders for the hidden neurons and the learning rate (each change trains a new network,
    about a second) and a slider with a play button over the epochs, drawing
    :func:`digit_training_figure`."""
    train = functools.lru_cache(maxsize=16)(
        lambda hidden, eta: digit_training(data, hidden, eta, epochs, batch_size, seed))
    k = widgets.IntSlider(value=epochs, min=0, max=epochs, description="epochs k",
                          continuous_update=False, layout={"width": "32em"})
    play = widgets.Play(value=0, min=0, max=epochs, interval=700)
    widgets.jslink((play, "value"), (k, "value"))
    controls = {"hidden": widgets.IntSlider(value=hidden, min=1, max=40, continuous_update=False,
                                            description="hidden neurons",
                                            style={"description_width": "8em"},
                                            layout={"width": "32em"}),
                "eta": float_slider("learning rate η", 0.1, 10.0, 0.1, eta, ".1f"), "k": k}
    header = widgets.VBox([controls["hidden"], controls["eta"], widgets.HBox([play, k])])
    return LiveFigure(lambda hidden, eta, k: digit_training_figure(data, *train(hidden, eta), k),
                      controls, header=header)
