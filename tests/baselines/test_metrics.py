"""Estimation metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats

from baselines.errors import DimensionError
from baselines.metrics import (
    DbSummary,
    db_summary,
    episode_mse,
    l2_gain,
    mse_db,
    outlier_move_fraction,
    peak_error,
)


def test_episode_mse_single_and_batch():
    rng = np.random.default_rng(0)
    x, x_hat = rng.normal(size=(3, 10, 2)), rng.normal(size=(3, 10, 2))
    per = episode_mse(x, x_hat)
    assert isinstance(per, np.ndarray) and per.shape == (3,)
    for i in range(3):
        value = episode_mse(x[i], x_hat[i])
        assert isinstance(value, float)
        assert value == pytest.approx(np.mean((x[i] - x_hat[i]) ** 2), rel=1e-14)
        assert per[i] == pytest.approx(value, rel=1e-14)


def test_episode_mse_burn_in():
    x = np.zeros((5, 1))
    x_hat = np.array([[10.0], [10.0], [1.0], [1.0], [3.0]])
    assert episode_mse(x, x_hat, burn_in=2) == pytest.approx((1 + 1 + 9) / 3)
    with pytest.raises(ValueError, match=r"burn_in must be in \[0, T\) = \[0, 5\); got 5"):
        episode_mse(x, x_hat, burn_in=5)
    with pytest.raises(TypeError, match=r"burn_in must be an integer"):
        episode_mse(x, x_hat, burn_in=1.5)  # type: ignore[arg-type]


def test_episode_mse_shape_mismatch():
    with pytest.raises(DimensionError, match=r"x_hat must have the shape of x"):
        episode_mse(np.zeros((5, 2)), np.zeros((5, 3)))
    with pytest.raises(DimensionError, match=r"x must have shape \(T, n\) or \(N, T, n\)"):
        episode_mse(np.zeros((1, 2, 3, 4)), np.zeros((1, 2, 3, 4)))


def test_mse_db():
    assert mse_db(10.0, 1.0) == pytest.approx(10.0)
    assert mse_db(1.0, 1.0) == 0.0
    np.testing.assert_allclose(mse_db([1.0, 100.0], 10.0), [-10.0, 10.0])
    assert mse_db(0.0, 1.0) == -math.inf
    with pytest.raises(ValueError, match=r"mse_ref must be > 0"):
        mse_db(1.0, 0.0)
    with pytest.raises(ValueError, match=r"mse must be >= 0"):
        mse_db(-1.0, 1.0)


def test_db_summary_against_hand_computation():
    rng = np.random.default_rng(1)
    mse = rng.uniform(0.5, 2.0, size=30)
    ref = rng.uniform(0.8, 1.2, size=30)
    s = db_summary(mse, ref)
    assert isinstance(s, DbSummary) and s.n_episodes == 30 and s.confidence == 0.95
    r = mse / ref
    half = scipy.stats.t.ppf(0.975, 29) * r.std(ddof=1) / np.sqrt(30)
    assert s.mean_ratio == pytest.approx(r.mean(), rel=1e-14)
    assert s.mean_db == pytest.approx(10 * np.log10(r.mean()), rel=1e-13)
    assert s.ci_low_db == pytest.approx(10 * np.log10(r.mean() - half), rel=1e-12)
    assert s.ci_high_db == pytest.approx(10 * np.log10(r.mean() + half), rel=1e-12)
    assert s.ci_low_db < s.mean_db < s.ci_high_db
    wider = db_summary(mse, ref, confidence=0.99)
    assert wider.ci_low_db < s.ci_low_db and wider.ci_high_db > s.ci_high_db


def test_db_summary_coverage():
    """The t interval covers the true mean ratio in about 95 % of repeated experiments."""
    rng = np.random.default_rng(2)
    trials, N = 2000, 20
    ratios = rng.chisquare(4, size=(trials, N)) / 4.0  # true mean 1, i.e. 0 dB
    covered = 0
    for row in ratios:
        s = db_summary(row, 1.0)
        covered += s.ci_low_db <= 0.0 <= s.ci_high_db
    # stated tolerance: binomial standard error is 0.5 %; skewed data lowers coverage a bit
    assert 0.92 <= covered / trials <= 0.97


def test_db_summary_edge_cases():
    one = db_summary([2.0], 1.0)
    assert one.mean_db == pytest.approx(10 * np.log10(2.0))
    assert math.isnan(one.ci_low_db) and math.isnan(one.ci_high_db)
    wide = db_summary([0.01, 0.01, 10.0], 1.0)
    assert wide.ci_low_db == -math.inf and np.isfinite(wide.ci_high_db)
    with pytest.raises(
        DimensionError, match=r"mse_ref_per_episode must be a scalar or have shape \(2,\)"
    ):
        db_summary([1.0, 2.0], [1.0, 2.0, 3.0])
    with pytest.raises(DimensionError, match=r"mse_per_episode must have shape \(N,\)"):
        db_summary([], 1.0)
    with pytest.raises(ValueError, match=r"mse_ref_per_episode must be > 0"):
        db_summary([1.0, 2.0], [1.0, 0.0])
    with pytest.raises(ValueError, match=r"confidence must be a probability"):
        db_summary([1.0, 2.0], 1.0, confidence=1.5)


def test_l2_gain():
    e = np.array([[3.0, 0.0], [0.0, 4.0]])
    w = np.array([[1.0], [0.0]])
    assert l2_gain(e, w) == pytest.approx(5.0)
    batch = l2_gain(np.stack([e, 2 * e]), np.stack([w, w]))
    np.testing.assert_allclose(batch, [5.0, 10.0])
    assert l2_gain(np.array([1.0, 1.0]), np.array([1.0, 0.0])) == pytest.approx(np.sqrt(2.0))
    with pytest.raises(ValueError, match=r"w must have nonzero energy"):
        l2_gain(e, np.zeros((2, 1)))
    with pytest.raises(DimensionError, match=r"w must have the same leading \(N, T\) axes as e"):
        l2_gain(e, np.zeros((3, 1)))


def test_peak_error():
    e = np.array([[1.0, -2.0], [0.5, 0.5], [-3.0, 0.0]])
    assert peak_error(e) == pytest.approx(3.0)
    assert peak_error(e, E=[1.0, 1.0]) == pytest.approx(3.0)
    assert peak_error(e, E=[1.0, 1.0], burn_in=1) == pytest.approx(3.0)
    assert peak_error(e[:2], E=[1.0, 1.0]) == pytest.approx(1.0)
    np.testing.assert_allclose(peak_error(np.stack([e, -2 * e]), E=[[0.0, 1.0]]), [2.0, 4.0])
    with pytest.raises(DimensionError, match=r"E must have shape \('any', 2\)"):
        peak_error(e, E=[1.0, 1.0, 1.0])


def test_outlier_move_fraction():
    x_hat = np.array([[0.0], [5.0], [0.2], [2.0]])
    clean = np.zeros((4, 1))
    hits = np.array([False, True, True, True])
    assert outlier_move_fraction(x_hat, clean, hits, 1.0) == pytest.approx(2 / 3)
    per_channel = np.array([[False, False], [True, False], [False, True], [True, True]])
    assert outlier_move_fraction(x_hat, clean, per_channel, 1.0) == pytest.approx(2 / 3)
    batch = outlier_move_fraction(
        np.stack([x_hat, clean]), np.stack([clean, clean]), np.stack([hits, hits]), 1.0
    )
    np.testing.assert_allclose(batch, [2 / 3, 0.0])
    none = outlier_move_fraction(x_hat, clean, np.zeros(4, dtype=bool), 1.0)
    assert math.isnan(none)
    with pytest.raises(DimensionError, match=r"outliers must have shape \(4,\)"):
        outlier_move_fraction(x_hat, clean, np.zeros(3, dtype=bool), 1.0)
    with pytest.raises(ValueError, match=r"threshold must be a finite number >= 0"):
        outlier_move_fraction(x_hat, clean, hits, -1.0)
