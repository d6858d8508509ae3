"""A gym.make loop: the Kalman filter's own estimate, played as an action, earns about -1.

    python examples/gym_loop.py [--episodes N]

Each episode plays the reference estimator's estimate (``info["x_hat_ref_next"]``) on
``obsgym/LTIEstimate-v0`` and prints the mean reward per step.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import obsgym  # noqa: F401  (registers the ids)


def main(argv: list[str] | None = None) -> float:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args(argv)
    env = gym.make("obsgym/LTIEstimate-v0")
    means = []
    for episode in range(args.episodes):
        _, info = env.reset(seed=episode)
        rewards, done = [], False
        while not done:
            action = env.unwrapped.estimate_to_action(info["x_hat_ref_next"])
            _, reward, terminated, truncated, info = env.step(action)
            rewards.append(reward)
            done = terminated or truncated
        means.append(np.mean(rewards))
    print(f"{args.episodes} episodes, mean reward per step {np.mean(means):.3f}")  # about -1
    return float(np.mean(means))


if __name__ == "__main__":
    main()
