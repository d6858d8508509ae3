"""Stable-Baselines3's documented calls with their defaults work on every obsgym id.

SB3's ``make_vec_env(env_id)`` asks for ``render_mode="rgb_array"``, which every
obsgym id draws. A mode an env does not have (``"depth_array"``) raises
:class:`~baselines.errors.UnsupportedRenderModeError`, a ``TypeError`` (on which
SB3 builds the env without a render mode) and a ``ValueError``; Gymnasium's
``make`` warns about the mode first, which the tests catch explicitly (the suite
turns warnings into errors).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from baselines.errors import UnsupportedRenderModeError

MODE_WARNING = "render_mode='depth_array' that is not in the possible render_modes"


def test_unsupported_render_mode_is_a_type_error_and_a_value_error() -> None:
    with (
        pytest.warns(UserWarning, match=MODE_WARNING),
        pytest.raises(UnsupportedRenderModeError, match="render_mode must be one of") as err,
    ):
        gym.make("obsgym/LTIGain-v0", render_mode="depth_array")
    assert isinstance(err.value, TypeError)
    assert isinstance(err.value, ValueError)


def test_sb3_make_vec_env_with_defaults(env_id) -> None:
    venv = make_vec_env(env_id, n_envs=4)
    try:
        assert venv.num_envs == 4
        assert venv.get_attr("render_mode") == ["rgb_array"] * 4
        obs = venv.reset()
        assert venv.render().ndim == 3  # the sub-envs' frames, tiled
        assert obs.shape == (4, *venv.observation_space.shape)
        # Default seeding of make_vec_env: sub-envs draw different episodes.
        assert not np.allclose(obs[0], obs[1]) or venv.observation_space.shape == (0,)
        actions = np.stack([venv.action_space.sample() for _ in range(4)])
        obs, rewards, dones, _ = venv.step(actions)
        assert dones.shape == (4,)
        assert obs.shape[0] == 4 and rewards.shape == (4,) and np.all(np.isfinite(rewards))
        model = PPO("MlpPolicy", venv, n_steps=8, batch_size=32, n_epochs=1, device="cpu")
        # evaluate_policy with its defaults (10 episodes, deterministic) over make_vec_env.
        mean, std = evaluate_policy(model, venv)
        assert np.isfinite(mean) and np.isfinite(std)
    finally:
        venv.close()


def test_dummy_vec_env_over_gym_make_and_evaluate_policy_on_a_gym_env(env_id) -> None:
    venv = DummyVecEnv([lambda: Monitor(gym.make(env_id)) for _ in range(2)])
    try:
        model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, device="cpu")
        model.learn(16)
        env = Monitor(gym.make(env_id))
        rewards, lengths = evaluate_policy(
            model, env, n_eval_episodes=2, return_episode_rewards=True
        )
        horizon = env.unwrapped.horizon
        assert len(rewards) == 2 and all(0 < L <= horizon for L in lengths)
        env.close()
    finally:
        venv.close()


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["obsgym/LTIGain-v0", "obsgym/MultirateEstimate-v0"])
def test_subproc_vec_env(env_id) -> None:
    # SubprocVecEnv starts fresh interpreters (forkserver): Gymnasium's "module:id" form
    # imports obsgym there, which registers the ids (as for any third-party env).
    env_id = f"obsgym:{env_id}"
    venv = make_vec_env(env_id, n_envs=2, vec_env_cls=SubprocVecEnv)
    try:
        model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, device="cpu")
        mean, _ = evaluate_policy(model, venv, n_eval_episodes=2)
        assert np.isfinite(mean)
    finally:
        venv.close()
    venv = SubprocVecEnv([lambda: gym.make(env_id) for _ in range(2)])
    try:
        obs = venv.reset()
        assert obs.shape == (2, *venv.observation_space.shape)
    finally:
        venv.close()
