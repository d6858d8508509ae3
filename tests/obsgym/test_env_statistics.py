"""Monte-Carlo checks: the reference estimator earns -1 per step where the theory says so.

Under Gaussian noise, E||x[k] - x_hat_kf[k|k]||^2 = trace P[k|k] = mse_ref[k], so
the mean reward of the reference estimate is -1. Each check runs 64 seeded
episodes in the native vector env (12,800 to 15,360 steps); the spread of the
64-episode mean measured over 5 seed blocks was <= 0.036, so a tolerance of
0.1 is about 3 standard deviations.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import obsgym
from obsgym.reference import available_estimators

GAUSSIAN_SCENARIOS = ("lti", "multirate", "gps_wheel")
GAUSSIAN_IDS = tuple(s.id for s in obsgym.ENV_SPECS if s.scenario in GAUSSIAN_SCENARIOS)
TOL = 0.1
N_ENVS = 64


def _vector(env_id: str, seed: int):
    venv = gym.make_vec(env_id, num_envs=N_ENVS, vectorization_mode="vector_entry_point")
    venv.reset(seed=seed)
    return venv, venv.unwrapped.core


def test_gaussian_ids_are_the_gaussian_scenarios() -> None:
    for spec in obsgym.ENV_SPECS:
        scenario = gym.make(spec.id).unwrapped.scenario
        if getattr(scenario, "theta_names", ()):
            continue  # per-episode (clairvoyant) references: tests/obsgym/test_uncertain.py
        assert scenario.gaussian == (spec.id in GAUSSIAN_IDS)


@pytest.mark.parametrize("env_id", GAUSSIAN_IDS)
def test_reference_earns_minus_one(env_id: str) -> None:
    venv, core = _vector(env_id, seed=2024)
    rewards = []
    for _ in range(core.horizon):
        if env_id.endswith("Estimate-v0"):
            action = core.encode(core.refs.x_hat[core.rows, core.k])
        else:
            action = core.encode(core.refs.K[core.rows, core.k])
        _, reward, _, _, _ = venv.step(action)
        rewards.append(reward)
    assert np.mean(rewards) == pytest.approx(-1.0, abs=TOL)


@pytest.mark.parametrize("scenario", GAUSSIAN_SCENARIOS)
def test_reference_mse_matches_analytic_value(scenario: str) -> None:
    """Empirical sum ||e||^2 / sum mse_ref of the reference Kalman filter is 1."""
    env_id = next(s.id for s in obsgym.ENV_SPECS if s.scenario == scenario and s.kind == "estimate")
    _, core = _vector(env_id, seed=99)
    err = np.sum((core.ep.x - core.refs.x_hat) ** 2, axis=-1)
    assert err.sum() / core.refs.mse.sum() == pytest.approx(1.0, abs=TOL)


def test_constant_kalman_gain_earns_minus_one() -> None:
    """The steady-state Kalman gain, held constant, on obsgym/LTIGain-v0."""
    venv, core = _vector("obsgym/LTIGain-v0", seed=7)
    K = available_estimators(venv.unwrapped.scenario)["kalman_ss"].build().gain(0)
    action = core.encode(np.broadcast_to(K, (N_ENVS, *K.shape)))
    rewards = [venv.step(action)[1] for _ in range(core.horizon)]
    assert np.mean(rewards) == pytest.approx(-1.0, abs=TOL)


@pytest.mark.parametrize("env_id", ["obsgym/MultirateGain-v0", "obsgym/GPSWheelGain-v0"])
def test_periodic_kalman_gain_earns_minus_one_after_burn_in(env_id: str) -> None:
    """Periodic steady-state gains; the first half of the horizon is the transient.

    The periodic gains assume the periodic steady-state prior, not P0, so the
    first steps cost more (on the slow IEEE Access plant: about -1.25 over the
    whole horizon); after half the horizon the reward is -1 within TOL.
    """
    venv, core = _vector(env_id, seed=5)
    runner = available_estimators(venv.unwrapped.scenario)["kalman_periodic"].build()
    rewards = []
    for k in range(core.horizon):
        K = runner.gain(k)
        _, reward, _, _, _ = venv.step(core.encode(np.broadcast_to(K, (N_ENVS, *K.shape))))
        rewards.append(reward)
    assert np.mean(rewards[core.horizon // 2 :]) == pytest.approx(-1.0, abs=TOL)


def test_outliers_make_the_kalman_filter_far_worse_than_mse_ref() -> None:
    _, core = _vector("obsgym/OutlierEstimate-v0", seed=1)
    err = np.sum((core.ep.x - core.refs.x_hat) ** 2, axis=-1)
    assert err.sum() / core.refs.mse.sum() > 100.0
    assert core.ep.outliers.any()


def test_robust_reference_is_the_hinf_filter() -> None:
    venv, core = _vector("obsgym/RobustEstimate-v1", seed=3)
    hinf = available_estimators(venv.unwrapped.scenario)["hinf"].build()
    np.testing.assert_allclose(
        core.refs.x_hat, hinf.filter(core.ep.y, core.ep.u, core.ep.mask), rtol=1e-9, atol=1e-12
    )
    # Bounded disturbances: every channel is at most its uniform / sinusoid / step bound.
    d = core.ep.disturbance
    assert np.all(np.isfinite(d)) and np.max(np.abs(d)) < 10.0
