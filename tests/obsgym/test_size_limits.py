"""Huge sizes are refused before any O(size) work, and every accepted kwarg keeps rewards finite."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest

from obsgym import presets
from obsgym.envs._core import ACTION_SCALE_MAX
from obsgym.envs._problem import MAX_HORIZON, _largest_covariance
from obsgym.envs.estimate import EstimateEnv
from obsgym.plants import Plant
from tests.conftest import ESTIMATE_IDS, GAIN_IDS

#: Refusing a size is a check, not a computation: far below what O(size) work takes.
REFUSAL_SECONDS = 2.0


def _refused_quickly(make, match: str) -> None:
    start = time.perf_counter()
    with pytest.raises(ValueError, match=match):
        make()
    assert time.perf_counter() - start < REFUSAL_SECONDS


@pytest.mark.parametrize("horizon", [MAX_HORIZON + 1, 10**9, 10**30])
def test_huge_horizon_is_refused_at_once(env_id: str, horizon: int) -> None:
    match = rf"^horizon must be an integer in \[1, {MAX_HORIZON}\]; got {horizon}$"
    _refused_quickly(lambda: gym.make(env_id, horizon=horizon), match)
    _refused_quickly(
        lambda: gym.make_vec(
            env_id, num_envs=2, vectorization_mode="vector_entry_point", horizon=horizon
        ),
        match,
    )


def test_scenario_object_with_a_huge_horizon_is_refused() -> None:
    scenario = presets.scenario("mismatch").replace(horizon=10**9)
    _refused_quickly(lambda: gym.make("obsgym/MismatchEstimate-v0", scenario=scenario), "horizon")
    scenario = presets.scenario("lti").replace(horizon=10**9)
    _refused_quickly(lambda: EstimateEnv(scenario), "horizon must be an integer in")


def test_huge_history_is_refused_by_its_name(env_id: str) -> None:
    from obsgym.envs._memory import InsufficientMemoryError

    start = time.perf_counter()
    with pytest.raises(InsufficientMemoryError, match=r"^history must fit in memory: .* got 10+$"):
        gym.make(env_id, history=10**9)
    assert time.perf_counter() - start < REFUSAL_SECONDS


def _naive_largest_covariance(A, W, P0, T):
    """The loop over every step (the definition)."""
    P = P0.copy()
    Sigma = P.copy()
    for _ in range(T - 1):
        P = A @ P @ A.T + W
        if np.trace(P) > np.trace(Sigma):
            Sigma = P
    return Sigma


def _plant_args(plant: Plant) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return plant.A_cl, plant.process_cov, plant.P0


#: (A, W, P0): registered plants, a random walk (no fixed point), a slow pole, and a
#: non-normal A whose trace dips after step 0 and then exceeds it (the largest is late).
RECURSIONS = {
    "second_order": _plant_args(presets.plant("second_order")),
    "mass_spring_damper": _plant_args(presets.plant("mass_spring_damper")),
    "random_walk": _plant_args(
        Plant.from_arrays([[1.0, 1.0], [0.0, 1.0]], None, np.eye(2), Q=0.01 * np.eye(2), R=1.0)
    ),
    "slow": _plant_args(Plant.from_arrays([[0.999]], None, [[1.0]], Q=1.0, R=1.0)),
    "dip": (np.array([[0.5, 2.0], [0.0, 0.5]]), np.diag([0.0, 1.0]), np.diag([5.0, 0.0])),
}


@pytest.mark.parametrize("name", sorted(RECURSIONS))
@pytest.mark.parametrize("T", [1, 2, 50, 3000])
def test_largest_covariance_is_the_loop_over_every_step(name: str, T: int) -> None:
    """Stopping at an exact repeat changes nothing, bit for bit."""
    args = (*RECURSIONS[name], T)
    np.testing.assert_array_equal(_largest_covariance(*args), _naive_largest_covariance(*args))


@pytest.mark.parametrize("env_id", ESTIMATE_IDS)
def test_largest_action_scale_keeps_rewards_finite(env_id: str) -> None:
    with pytest.raises(ValueError, match=r"^action_scale must be at most 1e\+06; got 1e\+308$"):
        gym.make(env_id, action_scale=1e308)
    env = gym.make(env_id, action_scale=ACTION_SCALE_MAX)
    env.reset(seed=0)
    ones = np.ones(env.action_space.shape, dtype=np.float32)
    for sign in (1.0, -1.0) * 10:
        _, reward, *_ = env.step(sign * ones)
        assert np.isfinite(reward) and reward < 0
    venv = gym.make_vec(
        env_id, num_envs=2, vectorization_mode="vector_entry_point", action_scale=ACTION_SCALE_MAX
    )
    venv.reset(seed=0)
    _, rewards, *_ = venv.step(np.ones(venv.action_space.shape, dtype=np.float32))
    assert np.isfinite(rewards).all()


@pytest.mark.parametrize("env_id", GAIN_IDS)
def test_divergence_settings_keep_rewards_finite(env_id: str) -> None:
    horizon = 20
    with pytest.raises(ValueError, match=r"^divergence_penalty must be at most"):
        gym.make(env_id, horizon=horizon, divergence_penalty=1e308)
    with pytest.raises(ValueError, match=r"^divergence_threshold must be at most"):
        gym.make(env_id, horizon=horizon, divergence_threshold=1e308)
    largest = float(np.finfo(np.float64).max) / (2 * horizon)
    env = gym.make(env_id, horizon=horizon, divergence_penalty=largest, gain_scale=1e4)
    env.reset(seed=0)
    ones = np.ones(env.action_space.shape, dtype=np.float32)
    terminated = False
    rewards = []
    while not terminated:
        _, reward, terminated, truncated, _ = env.step(ones)
        rewards.append(reward)
        assert not truncated, "the gains of 1e4 must make the observer diverge"
    assert np.isfinite(rewards).all() and rewards[-1] < -1e290
