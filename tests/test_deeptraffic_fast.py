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

from coursekit.cli import main
from coursekit.deeptraffic import evaluate, evaluate_many
from coursekit.deeptraffic.evaluate import PROTOCOLS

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


def test_the_2017_protocol_is_10_long_runs_scored_by_their_median():
    # The course's older protocol (reference deeptraffic.md, "Scores"): 10 runs of about
    # 30 simulated minutes, score = median of the run scores.
    assert PROTOCOLS["2017"] == (10, 30 * 60 * 30) and PROTOCOLS["2018"] == (500, 2000)
    short = evaluate(0, frames=600, mode="fast", protocol="2017")  # 10 runs, shorter
    assert short.runs == 10 and short.frames == 600 and short.protocol == "2017"
    assert short.score == np.median(short.per_run_scores)
    exact = evaluate(0, runs=4, frames=300, mode="exact", protocol="2017")
    assert exact.score == np.median(exact.per_run_scores)
    # The runs are the 2018 evaluation's runs; only the score rule differs.
    same_runs = evaluate(0, runs=4, frames=300, mode="exact")
    assert list(same_runs.per_run_scores) == list(exact.per_run_scores)
    with pytest.raises(ValueError, match="protocol"):
        evaluate(0, runs=1, frames=2, protocol="2016")


def test_cli_evaluates_with_the_2017_protocol(capsys):
    assert main(["deeptraffic", "evaluate", "0", "--protocol", "2017", "--frames", "90"]) == 0
    out = capsys.readouterr().out
    assert "10 runs x 90 frames" in out and "protocol 2017" in out
