"""Probability of improvement and performance profiles against their closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from train.evaluation.improvement import (
    CLASSICAL_BETTER,
    LEARNED_BETTER,
    NO_DIFFERENCE,
    performance_profile,
    probability_of_improvement,
    verdict,
)


def test_probability_of_improvement_is_the_paired_win_rate_with_ties_counted_half() -> None:
    learned = np.array([[1.0, 3.0], [2.0, 2.0]])
    classical = np.array([2.0, 2.0])
    # wins: seed 0 [1, 0]; seed 1 two ties [1/2, 1/2] -> 2/4
    assert probability_of_improvement(learned, classical, reps=50).p == 0.5


def test_an_entry_better_on_every_episode_is_learned_better_and_a_copy_is_no_difference() -> None:
    rng = np.random.default_rng(1)
    classical = rng.uniform(0.5, 2.0, size=200)
    better = probability_of_improvement(np.stack([classical * 0.99] * 4), classical)
    assert (better.p, better.low, better.high, better.verdict) == (1.0, 1.0, 1.0, LEARNED_BETTER)
    same = probability_of_improvement(np.stack([classical] * 4), classical)
    assert (same.p, same.verdict) == (0.5, NO_DIFFERENCE)
    worse = probability_of_improvement(np.stack([classical * 1.5] * 3), classical)
    assert (worse.p, worse.verdict) == (0.0, CLASSICAL_BETTER)


def test_a_diverged_pair_is_a_tie_and_a_diverged_learned_episode_a_loss() -> None:
    classical = np.array([1.0, np.inf])
    assert probability_of_improvement([[np.inf, np.inf]], classical, reps=20).p == 0.25


def test_the_interval_covers_a_known_win_rate_monte_carlo() -> None:
    """Seeds beat the classical estimator on 70 % of 1000 episodes each, at random."""
    rng = np.random.default_rng(7)
    classical = rng.uniform(0.5, 2.0, size=1000)
    wins = rng.random((5, 1000)) < 0.7
    learned = np.where(wins, classical * 0.9, classical * 1.1)
    imp = probability_of_improvement(learned, classical)
    assert imp.p == pytest.approx(wins.mean())
    # binomial SE of 5000 independent draws is 0.0065; resampling the episodes (shared by
    # the seeds) and the seeds widens the interval to about +-0.02
    assert imp.low < wins.mean() < imp.high and imp.high - imp.low < 0.05
    assert imp.verdict == LEARNED_BETTER and (imp.n_seeds, imp.n_episodes) == (5, 1000)


def test_verdict_reads_the_interval_against_one_half() -> None:
    assert verdict(0.51, 0.6) == LEARNED_BETTER
    assert verdict(0.4, 0.49) == CLASSICAL_BETTER
    assert verdict(0.45, 0.55) == verdict(0.5, 0.5) == NO_DIFFERENCE


def test_bad_scores_are_named() -> None:
    with pytest.raises(ValueError, match=r"learned must have shape \(n_seeds, n_episodes\)"):
        probability_of_improvement([1.0, 2.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="same episodes; got 3 and 2"):
        probability_of_improvement([[1.0, 2.0, 3.0]], [1.0, 2.0])
    with pytest.raises(ValueError, match="classical must hold no NaN"):
        probability_of_improvement([[1.0, 2.0]], [1.0, np.nan])
    with pytest.raises(ValueError, match=r"tau must be a 1-D array"):
        performance_profile([[0.1]], [[0.1]])
    with pytest.raises(ValueError, match="at least one id"):
        performance_profile([], [0.1])


def test_performance_profile_averages_each_ids_fraction_within_tau() -> None:
    distances = [np.array([0.1, 0.5]), np.array([0.2, 0.3, np.inf])]
    profile = performance_profile(distances, [0.15, 0.4, 1.0], reps=500)
    expected = [(0.5 + 0) / 2, (0.5 + 2 / 3) / 2, (1 + 2 / 3) / 2]
    np.testing.assert_allclose(profile.fraction, expected)
    assert np.all(profile.low <= profile.fraction) and np.all(profile.fraction <= profile.high)
    assert np.all(np.diff(profile.fraction) >= 0)
