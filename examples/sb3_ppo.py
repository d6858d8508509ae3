"""Plain Stable-Baselines3 PPO on a Gain id, then scored next to the baselines.

    python examples/sb3_ppo.py [--timesteps N] [--episodes N]

Only SB3's documented calls: ``make_vec_env`` over ``gym.make`` of the registered id (a
callable, so SB3 asks for no render mode), ``PPO.learn``, ``evaluate_policy``.
``obsgym train --algo ppo`` adds the shipped hyperparameters, normalisation, the MSE-in-dB
evaluation callback and a run folder.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

import obsgym  # noqa: F401  (registers the ids)
from train.evaluation.score import score

ENV = "obsgym/LTIGain-v0"


def main(argv: list[str] | None = None) -> object:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=100_000)
    parser.add_argument("--episodes", type=int, default=1000, help="scored episodes")
    args = parser.parse_args(argv)
    venv = make_vec_env(lambda: gym.make(ENV), n_envs=4, seed=0)
    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=256, seed=0, device="cpu")
    model.learn(total_timesteps=args.timesteps)
    mean, std = evaluate_policy(
        model, make_vec_env(lambda: gym.make(ENV), n_envs=1, seed=1), n_eval_episodes=2
    )
    print(f"return per episode {mean:.1f} +- {std:.1f} (the Kalman gain earns about -200)")
    table = score(model, ENV, n_episodes=args.episodes, name="ppo")
    print(table)
    return table


if __name__ == "__main__":
    main()
