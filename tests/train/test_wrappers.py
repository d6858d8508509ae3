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
