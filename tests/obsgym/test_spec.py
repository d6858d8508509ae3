"""Every spec declares its episode length; wrappers that need it work (issue 13, item 6)."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.wrappers import (
    FrameStackObservation,
    NormalizeReward,
    TimeAwareObservation,
)


def _episode_length(env, seed: int = 0, limit: int = 10_000) -> int:
    env.reset(seed=seed)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    for step in range(1, limit):
        _, _, terminated, truncated, _ = env.step(action)
        assert not terminated
        if truncated:
            return step
    raise AssertionError("no truncation")


def test_every_spec_declares_its_horizon(env_id: str) -> None:
    spec = gym.spec(env_id)
    env = gym.make(env_id)
    assert spec.max_episode_steps == env.unwrapped.horizon == env.spec.max_episode_steps


def test_time_aware_observation(env_id: str) -> None:
    """It reads ``spec.max_episode_steps``; before the fix it raised at construction."""
    env = TimeAwareObservation(gym.make(env_id), normalize_time=True)
    obs, _ = env.reset(seed=3)
    horizon = env.unwrapped.horizon
    assert env.observation_space.contains(obs) and obs[-1] == 0.0
    for k in range(1, 4):
        obs, *_ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert obs[-1] == pytest.approx(k / horizon)


def test_a_wrapper_stack_pickles_and_its_spec_recreates_it(env_id: str) -> None:
    env = NormalizeReward(FrameStackObservation(gym.make(env_id), 2))
    env.reset(seed=3)
    for _ in range(3):
        env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    clone = pickle.loads(pickle.dumps(env))
    action = env.action_space.sample()
    data_equivalence(env.step(action), clone.step(action))
    assert env.spec.max_episode_steps == clone.spec.max_episode_steps == env.unwrapped.horizon
    remade = gym.make(env.spec)
    assert str(remade) == str(env)
    a, b = remade.reset(seed=9), gym.make(env.spec).reset(seed=9)
    data_equivalence(a, b)


ID = "obsgym/LTIGain-v0"  # horizon 200


@pytest.mark.parametrize(
    ("kwargs", "length"),
    [
        ({}, 200),
        ({"horizon": 50}, 50),  # the env truncates first
        ({"max_episode_steps": 30}, 30),  # TimeLimit truncates first
        ({"horizon": 300, "max_episode_steps": 300}, 300),
        ({"horizon": 300, "max_episode_steps": -1}, 300),  # no TimeLimit at all
        ({"horizon": 300}, 200),  # min(horizon, max_episode_steps), as TimeLimit does
    ],
)
def test_episode_length_is_min_of_horizon_and_max_episode_steps(kwargs, length) -> None:
    assert _episode_length(gym.make(ID, **kwargs)) == length


@pytest.mark.parametrize(
    ("kwargs", "length"),
    [({}, 200), ({"horizon": 50}, 50), ({"max_episode_steps": 30}, 30), ({"horizon": 300}, 200)],
)
@pytest.mark.parametrize("mode", ["sync", "vector_entry_point"])
def test_vector_modes_follow_the_same_rule(kwargs, length, mode: str) -> None:
    venv = gym.make_vec(ID, 2, vectorization_mode=mode, **kwargs)
    venv.reset(seed=0)
    action = np.zeros(venv.action_space.shape, dtype=np.float32)
    steps = 0
    while True:
        _, _, terminated, truncated, _ = venv.step(action)
        steps += 1
        assert not terminated.any()
        if truncated.any():
            assert truncated.all()
            break
    assert steps == length
    venv.close()
