"""``paired_db``: the ratio of means of two estimators' per-episode ratios, against closed forms.

The paired difference is ``10 log10(mean a / mean b)`` (a ratio of means), not the
mean of the per-episode ratios ``a_i / b_i``; on ratios that vary together with
``b`` the two differ by far more than the tolerance. The interval is the delta-method
(ratio-estimator) interval ``R +- t_{N-1} s_d / (b_bar sqrt(N))`` with
``d_i = a_i - R b_i``.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from train.sb3.rollout import paired_db


def test_ratio_of_means_not_mean_of_ratios() -> None:
    b = np.array([1.0, 10.0])
    a = np.array([2.0, 10.0])  # a / b = 2, 1: mean of ratios 1.5; ratio of means 12 / 11
    got = paired_db(a, b)
    assert got["delta_db"] == pytest.approx(10 * np.log10(12 / 11), abs=1e-12)
    assert abs(got["delta_db"] - 10 * np.log10(1.5)) > 1.0


def test_interval_is_the_ratio_estimator_interval() -> None:
    # a = R b + d with sum(d) = 0, so mean a / mean b = R exactly and s_d = std(d)
    R, eps = 1.25, 0.1
    b = np.tile([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 16)
    d = eps * np.tile([5.0, -1.0, -1.0, -1.0, -1.0, -1.0], 16)  # large where b is small
    a = R * b + d
    N = len(b)
    half = scipy.stats.t.ppf(0.975, N - 1) * np.std(d, ddof=1) / (np.mean(b) * np.sqrt(N))
    got = paired_db(a, b)
    assert got["delta_db"] == pytest.approx(10 * np.log10(R), abs=1e-12)
    assert got["ci_low_db"] == pytest.approx(10 * np.log10(R - half), abs=1e-12)
    assert got["ci_high_db"] == pytest.approx(10 * np.log10(R + half), abs=1e-12)
    # the mean of the ratios a_i / b_i sits outside that interval
    mean_of_ratios_db = 10 * np.log10(np.mean(a / b))
    assert not got["ci_low_db"] <= mean_of_ratios_db <= got["ci_high_db"]


def test_a_common_factor_cancels_and_identical_ratios_give_zero() -> None:
    rng = np.random.default_rng(3)
    b = rng.gamma(2.0, 1.0, size=50)
    got = paired_db(0.8 * b, b)  # a constant ratio: no spread of d, a zero-width interval
    assert got["delta_db"] == pytest.approx(10 * np.log10(0.8), abs=1e-12)
    assert got["ci_low_db"] == pytest.approx(got["delta_db"], abs=1e-9)
    assert got["ci_high_db"] == pytest.approx(got["delta_db"], abs=1e-9)
    assert paired_db(b, b)["delta_db"] == pytest.approx(0.0, abs=1e-12)


def test_errors_and_diverged_episodes() -> None:
    with pytest.raises(ValueError, match="same episodes"):
        paired_db(np.ones(3), np.ones(4))
    assert paired_db(np.array([1.0, np.inf]), np.ones(2))["delta_db"] == np.inf
    one = paired_db(np.array([2.0]), np.array([1.0]))
    assert one["delta_db"] == pytest.approx(10 * np.log10(2.0)) and np.isnan(one["ci_low_db"])
