"""Training-only reward transforms."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.vec_env import VecEnvWrapper

from train.config import CLIError
from train.vec_env import NativeVecEnv
from train.wrappers import RewardTransform, make_reward_transform


class _Tap(VecEnvWrapper):
    """Keeps the rewards that pass through it."""

    def reset(self):
        self.rewards = []
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self.rewards.append(rewards.copy())
        return obs, rewards, dones, infos


@pytest.mark.parametrize(("kind", "value"), [("log", 1.0), ("clip", 50.0), ("scale", 0.1)])
def test_transforms_and_divergence_lump(kind, value):
    native = NativeVecEnv("obsgym/LTIGain-v0", 3, seed=0)
    tap = _Tap(native)
    env = make_reward_transform(tap, {"type": kind, "value": value})
    assert isinstance(env, RewardTransform)
    env.reset()
    f = {"log": lambda r: -np.log1p(-r), "clip": lambda r: np.maximum(r, -value), "scale": lambda r: value * r}[kind]
    penalty = native.venv.unwrapped.core.divergence_penalty
    seen_divergence = False
    for _ in range(200):  # a gain at the edge of the box makes the observer diverge
        _, rewards, dones, infos = env.step(np.ones((3, 2), dtype=np.float32))
        raw = tap.rewards[-1].astype(np.float64)
        for i in range(3):
            if dones[i] and not infos[i]["TimeLimit.truncated"]:
                seen_divergence = True
                remaining = -raw[i] / penalty
                assert rewards[i] == pytest.approx(remaining * f(-penalty), rel=1e-5)
            else:
                assert rewards[i] == pytest.approx(f(raw[i]), rel=1e-5)
    assert seen_divergence


def test_bad_transform_is_a_clear_error():
    native = NativeVecEnv("obsgym/LTIGain-v0", 1, seed=0)
    with pytest.raises(CLIError, match="type must be one of"):
        make_reward_transform(native, {"type": "sqrt"})
    with pytest.raises(CLIError, match="positive number"):
        make_reward_transform(native, {"type": "clip", "value": -1})
    with pytest.raises(CLIError, match="keys type and value"):
        make_reward_transform(native, {"type": "clip", "level": 1})
    assert make_reward_transform(native, None) is native


def test_innovation_log_transform_whitens_and_compresses_innovations():
    from baselines.kalman import kalman_steady_state
    from train.wrappers import InnovationLogTransform, make_obs_transform

    native = NativeVecEnv("obsgym/OutlierGain-v0", 4, seed=1, env_kwargs={"history": 2})
    env = make_obs_transform(native, "innovation_log")
    assert isinstance(env, InnovationLogTransform)
    core = native.venv.unwrapped.core
    plant = core.scenario.plant
    design = kalman_steady_state(plant.A, plant.C, plant.Q, plant.measurement_cov, G=plant.G)
    sigma = np.sqrt(np.diag(plant.C @ design.P_prior @ plant.C.T + plant.measurement_cov))
    obs = env.reset()
    previous = None
    for _ in range(5):
        innov = np.where(core.ep.mask[core.rows, core.k], core.ep.y[core.rows, core.k] - core.x_prior @ core.C.T, 0)
        z = innov / sigma
        np.testing.assert_allclose(obs[:, :2], np.sign(z) * np.log1p(np.abs(z)), rtol=1e-4, atol=1e-5)
        if previous is not None:  # the older frame holds the previous step's innovation
            np.testing.assert_allclose(obs[:, core.frame_size : core.frame_size + 2], previous, rtol=1e-6)
        # the rest of the frame is untouched
        np.testing.assert_array_equal(obs[:, 2:core.frame_size], core.observe()[:, 2:core.frame_size])
        previous = obs[:, :2].copy()
        obs, *_ = env.step(np.zeros((4, 6), dtype=np.float32))
    with pytest.raises(CLIError, match="needs a Gain env"):
        make_obs_transform(NativeVecEnv("obsgym/LTIEstimate-v0", 1), "innovation_log")
    with pytest.raises(CLIError, match="obs_transform must be one of"):
        make_obs_transform(native, "whiten")
