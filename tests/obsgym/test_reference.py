"""The estimators each scenario exposes: which apply, and that each runs on its episodes."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.metrics import episode_mse
from baselines.protocol import Estimator
from obsgym import presets
from obsgym.reference import available_estimators

EXPECTED = {
    "lti": {"kalman", "kalman_ss", "luenberger", "hinf"},
    "multirate": {"kalman", "kalman_periodic", "multirate_lmi"},
    "gps_wheel": {"kalman", "kalman_periodic", "multirate_lmi"},
    "robust": {"kalman", "kalman_ss", "luenberger", "hinf"},
    "outlier": {"kalman", "kalman_ss", "luenberger", "hinf", "robust_huber", "robust_chi2", "mcv"},
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_which_estimators_apply(name: str) -> None:
    assert set(available_estimators(presets.scenario(name))) == EXPECTED[name]


@pytest.mark.parametrize("name", ["lti", "multirate", "robust"])
def test_every_estimator_runs_and_none_beats_the_kalman_filter_under_gaussian_noise(
    name: str,
) -> None:
    sc = presets.scenario(name)
    ep = sc.generate(np.random.default_rng(0), n_episodes=40)
    mse = {}
    for key, spec in available_estimators(sc).items():
        runner = spec.build()
        assert isinstance(runner, Estimator) and runner.form == spec.form
        x_hat = runner.filter(ep.y, ep.u, ep.mask)
        assert x_hat.shape == ep.x.shape and np.isfinite(x_hat).all()
        mse[key] = float(np.mean(episode_mse(ep.x, x_hat)))
    if sc.gaussian:
        # The time-varying Kalman filter is the MMSE estimator: nobody is better
        # on the same 40 episodes than by Monte-Carlo noise (2%).
        assert min(mse.values()) >= 0.98 * mse["kalman"], mse


def test_outlier_baselines_beat_the_kalman_filter() -> None:
    sc = presets.scenario("outlier")
    ep = sc.generate(np.random.default_rng(1), n_episodes=10)
    specs = available_estimators(sc)
    mse = {
        key: float(np.mean(episode_mse(ep.x, specs[key].build().filter(ep.y, ep.u, ep.mask))))
        for key in ("kalman", "robust_chi2", "mcv")
    }
    assert mse["robust_chi2"] < mse["kalman"] / 100 and mse["mcv"] < mse["kalman"] / 10, mse


def _broken_windows(flags: np.ndarray, F1: int) -> float:
    """Mean count per episode of F1-windows where outliers hold a majority (plain loops)."""
    total = 0
    for row in flags:
        for start in range(len(row) - F1 + 1):
            total += int(row[start : start + F1].sum() > F1 // 2)
    return total / len(flags)


def test_mcv_window_leaves_the_median_a_clean_majority() -> None:
    from obsgym.outliers import BernoulliOutliers
    from obsgym.reference import MCV_MAX_BROKEN_WINDOWS, MCV_WINDOW_EPISODES, mcv_window

    sc = presets.scenario("outlier")
    assert mcv_window(sc) == 7
    flags = sc.generate(np.random.default_rng(0), MCV_WINDOW_EPISODES).outliers.any(axis=2)
    assert _broken_windows(flags, 7) <= MCV_MAX_BROKEN_WINDOWS < _broken_windows(flags, 5)
    rare = sc.replace(outliers=BernoulliOutliers(0.001, 50.0, mode="replace"))
    assert mcv_window(rare) == 3
    dense = sc.replace(outliers=BernoulliOutliers(0.3, 50.0, mode="replace"))
    assert mcv_window(dense) == 15  # none is safe: the longest window


def test_mcv_is_the_filter_form_observer_sized_for_the_scenario() -> None:
    spec = available_estimators(presets.scenario("outlier"))["mcv"]
    runner = spec.build()
    assert spec.form == runner.form == "filter" and runner.F1 == 7
    assert runner.selection == "gated" and runner.startup == "prior"
