"""The estimators each scenario exposes: which apply, and that each runs on its episodes."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.metrics import episode_mse
from baselines.protocol import Estimator
from obsgym import scenarios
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
    assert set(available_estimators(scenarios.get(name))) == EXPECTED[name]


@pytest.mark.parametrize("name", ["lti", "multirate", "robust"])
def test_every_estimator_runs_and_none_beats_the_kalman_filter_under_gaussian_noise(
    name: str,
) -> None:
    sc = scenarios.get(name)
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
    sc = scenarios.get("outlier")
    ep = sc.generate(np.random.default_rng(1), n_episodes=10)
    specs = available_estimators(sc)
    mse = {
        key: float(np.mean(episode_mse(ep.x, specs[key].build().filter(ep.y, ep.u, ep.mask))))
        for key in ("kalman", "robust_chi2", "mcv")
    }
    assert mse["robust_chi2"] < mse["kalman"] / 100 and mse["mcv"] < mse["kalman"] / 10, mse
