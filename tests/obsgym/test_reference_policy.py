"""The reference actions in ``info`` belong to the step of the returned observation.

``info["K_ref"]`` (and ``info["x_hat_ref_next"]``) after ``reset()`` and after
``step()`` are the reference Kalman gain (estimate) for the *next* action, so
the README's loop ``action = gain_to_action(info["K_ref"])`` runs the
time-varying Kalman filter: it earns -1 per step under Gaussian noise and
reproduces the Kalman filter's estimate on every id.

Monte-Carlo tolerances: ``N_EPISODES`` seeded episodes; the per-episode mean
rewards give a standard error ``se``; the mean must be within ``4 se`` of -1
(and ``se`` itself small, so the check has teeth).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import obsgym
from tests.conftest import ESTIMATE_IDS, GAIN_IDS

GAUSSIAN_SCENARIOS = ("lti", "multirate", "gps_wheel")
GAUSSIAN_GAIN_IDS = tuple(
    s.id for s in obsgym.ENV_SPECS if s.kind == "gain" and s.scenario in GAUSSIAN_SCENARIOS
)
N_EPISODES = 40


def _readme_episode(env: gym.Env, seed: int) -> tuple[list[float], list[dict]]:
    """The README's quick-start loop, one episode."""
    _, info = env.reset(seed=seed)
    rewards, infos = [], []
    while True:
        action = env.unwrapped.gain_to_action(info["K_ref"])
        _, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            return rewards, infos


def _has_unknowns(env_id: str) -> bool:
    """Scenarios with per-episode plants: ``mse_ref`` is the clairvoyant filter's, and
    ``K_ref`` the nominal one's, so the README loop is the nominal filter (no -1 claim)."""
    return bool(getattr(gym.make(env_id).unwrapped.scenario, "theta_names", ()))


def test_gaussian_gain_ids_are_the_gaussian_gain_scenarios() -> None:
    for env_id in GAIN_IDS:
        scenario = gym.make(env_id).unwrapped.scenario
        if hasattr(scenario, "prior"):  # unknowns theta: K_ref is the nominal filter's, not
            continue  # the yardstick's (tests/obsgym/test_uncertain.py)
        assert scenario.gaussian == (env_id in GAUSSIAN_GAIN_IDS)


@pytest.mark.parametrize("env_id", GAUSSIAN_GAIN_IDS)
def test_readme_pattern_earns_minus_one(env_id: str, make_env) -> None:
    env = make_env(env_id)
    means = np.array([np.mean(_readme_episode(env, seed)[0]) for seed in range(N_EPISODES)])
    se = means.std(ddof=1) / np.sqrt(N_EPISODES)
    assert se < 0.05
    assert abs(means.mean() + 1.0) <= 4 * se, (means.mean(), se)


@pytest.mark.parametrize("env_id", GAIN_IDS)
def test_readme_pattern_is_the_kalman_filter(env_id: str, make_env) -> None:
    """On every id (Gaussian or not) the loop's estimate is the Kalman filter's, step by step."""
    env = make_env(env_id)
    _, infos = _readme_episode(env, seed=3)
    core = env.unwrapped.core
    kalman = core.problem.kalman.filter(core.ep.y[0], core.ep.u[0], core.ep.mask[0])
    assert len(infos) == core.horizon
    x_hat = np.array([info["x_hat"] for info in infos])
    np.testing.assert_allclose(x_hat, kalman, rtol=1e-5, atol=1e-6 * core.x_scale.max())
    uncertain = hasattr(env.unwrapped.scenario, "prior")  # x_hat_ref: the clairvoyant filter
    if env.unwrapped.scenario.reference == "kalman" and not uncertain:  # Outlier: Kalman ref
        x_ref = np.array([info["x_hat_ref"] for info in infos])
        np.testing.assert_allclose(x_hat, x_ref, rtol=1e-5, atol=1e-6 * core.x_scale.max())


@pytest.mark.parametrize("env_id", ["obsgym/MultirateGain-v0", "obsgym/LTIEstimate-v0"])
def test_reference_action_keys_are_those_of_the_next_step(env_id: str, make_env) -> None:
    env = make_env(env_id)
    _, info = env.reset(seed=1)
    refs, T = env.unwrapped.core.refs, env.unwrapped.horizon
    np.testing.assert_array_equal(info["K_ref"], refs.K[0, 0])
    np.testing.assert_array_equal(info["x_hat_ref_next"], refs.x_hat[0, 0])
    encode = getattr(env.unwrapped, "gain_to_action", None)
    key = "K_ref" if encode is not None else "x_hat_ref_next"
    encode = encode or env.unwrapped.estimate_to_action
    previous = None
    for k in range(T):
        _, _, _, truncated, info = env.step(encode(info[key]))
        nxt = min(k + 1, T - 1)  # after the last step: the last step's (its observation repeats)
        assert info["k"] == k
        np.testing.assert_array_equal(info["x_hat_ref"], refs.x_hat[0, k])
        np.testing.assert_array_equal(info["K_ref"], refs.K[0, nxt])
        np.testing.assert_array_equal(info["x_hat_ref_next"], refs.x_hat[0, nxt])
        if previous is not None:  # infos of different steps never share memory
            assert not np.shares_memory(previous["K_ref"], info["K_ref"])
            assert not np.shares_memory(previous["x_hat_ref"], info["x_hat_ref_next"])
        previous = info
    assert truncated


@pytest.mark.parametrize("env_id", ["obsgym/GPSWheelGain-v0", "obsgym/LTIEstimate-v0"])
def test_vector_env_reference_action_keys(env_id: str) -> None:
    venv = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point")
    _, info = venv.reset(seed=4)
    core = venv.unwrapped.core
    T = core.horizon
    np.testing.assert_array_equal(info["K_ref"], core.refs.K[:, 0])
    rewards = []
    for k in range(T):
        nxt = min(k + 1, T - 1)
        K_next, x_next = core.refs.K[:, nxt].copy(), core.refs.x_hat[:, nxt].copy()
        key = "K_ref" if env_id in GAIN_IDS else "x_hat_ref_next"
        action = core.encode(info[key])
        _, reward, _, truncated, info = venv.step(action)
        rewards.append(reward)
        if k < T - 1:
            np.testing.assert_array_equal(info["K_ref"], K_next)
            np.testing.assert_array_equal(info["x_hat_ref_next"], x_next)
    assert truncated.all()
    assert np.mean(rewards) == pytest.approx(-1.0, abs=0.3)  # 3 episodes: a coarse sanity check
    venv.close()


@pytest.mark.parametrize("env_id", ESTIMATE_IDS)
def test_estimate_env_reference_action_is_the_reference_estimate(env_id: str, make_env) -> None:
    env = make_env(env_id)
    _, info = env.reset(seed=6)
    for _ in range(env.unwrapped.horizon):
        action = env.unwrapped.estimate_to_action(info["x_hat_ref_next"])
        _, _, _, truncated, info = env.step(action)
        unit = env.unwrapped.core.action_unit
        clipped = np.clip(info["x_hat_ref"], -unit, unit)
        np.testing.assert_allclose(info["x_hat"], clipped, rtol=1e-6, atol=1e-9)
    assert truncated
