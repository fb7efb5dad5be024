"""Fast mode: 500 independent roads at once; the evaluation score matches the original's
within the run-to-run noise.

Tolerance: the fast and the original evaluations are two independent samples of 500 runs of
the same game (fast mode's white cars start at other speeds), so their scores (medians) differ
by noise with standard error about 1.2533 * sqrt(s1**2/n1 + s2**2/n2), s the run-to-run
standard deviation (about 4.5 mph for these policies, so the standard error is about 0.35
mph). We require |fast - original| <= 3 standard errors for the score and for the mean.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from coursekit.deeptraffic import evaluate, evaluate_many

FIXTURES = Path(__file__).parent / "fixtures" / "deeptraffic"
POLICIES = {"a0_other0.json": 0, "a2_other0.json": 2, "a3_other0.json": 3}


@pytest.fixture(scope="module")
def fast_results():
    return dict(zip(POLICIES, evaluate_many(list(POLICIES.values()), runs=500, mode="fast")))


@pytest.mark.parametrize("name", list(POLICIES))
def test_fast_score_is_within_the_run_to_run_noise_of_the_original(fast_results, name):
    original = json.loads((FIXTURES / name).read_text())
    orig_scores = np.array(original["per_run_scores"])
    fast = fast_results[name]
    se_mean = np.sqrt(fast.std**2 / fast.runs + orig_scores.std(ddof=1)**2 / len(orig_scores))
    se_median = 1.2533 * se_mean
    assert abs(fast.score - original["score"]) <= 3 * se_median, (fast.score, original["score"])
    assert abs(fast.mean - original["mean"]) <= 3 * se_mean, (fast.mean, original["mean"])
    # Same spread too (the standard deviations of 500 runs agree within about 10 %).
    assert fast.std == pytest.approx(orig_scores.std(ddof=1), rel=0.2)


def test_fast_mode_is_reproducible_and_its_seed_matters():
    a = evaluate(3, runs=20, frames=300, mode="fast", seed=5)
    b = evaluate(3, runs=20, frames=300, mode="fast", seed=5, batch_roads=7)
    c = evaluate(3, runs=20, frames=300, mode="fast", seed=6)
    assert np.array_equal(a.per_run_scores, b.per_run_scores)  # batching does not matter
    assert not np.array_equal(a.per_run_scores, c.per_run_scores)
