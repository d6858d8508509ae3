"""Your own plant: a discretised double integrator with a slow position sensor.

    python examples/own_plant.py [--episodes N]

Builds a :class:`obsgym.plants.Plant` from continuous-time matrices, a sensing schedule
(position every 5 steps, velocity every step), passes both to ``gym.make`` and plays the
reference Kalman filter's estimate; then runs the periodic Kalman filter of
:mod:`baselines` on the same episodes as arrays (:mod:`obsgym.datasets`).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import obsgym  # noqa: F401  (registers the ids)
from obsgym import datasets
from obsgym.plants import Plant
from obsgym.reference import available_estimators
from obsgym.sensing import SensingSchedule


def make_plant() -> Plant:
    """A double integrator, zero-order hold at 0.1 s, both states measured."""
    return Plant.from_continuous(
        [[0.0, 1.0], [0.0, 0.0]],
        [[0.0], [1.0]],
        np.eye(2),
        dt=0.1,
        Q=0.05,
        R=[0.01, 0.1],
        name="double_integrator",
    )


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args(argv)
    plant = make_plant()
    schedule = SensingSchedule(periods=(5, 1))
    kwargs = {"plant": plant, "schedule": schedule, "horizon": 150}
    env = gym.make("obsgym/LTIEstimate-v0", max_episode_steps=150, **kwargs)
    rewards = []
    for seed in range(args.episodes):
        _, info = env.reset(seed=seed)
        done = False
        while not done:
            action = env.unwrapped.estimate_to_action(info["x_hat_ref_next"])
            _, reward, terminated, truncated, info = env.step(action)
            rewards.append(reward)
            done = terminated or truncated
    print(f"reference Kalman filter: mean reward per step {np.mean(rewards):.3f}")  # about -1
    data = datasets.episodes("obsgym/LTIEstimate-v0", np.arange(args.episodes), **kwargs)
    specs = available_estimators(env.unwrapped.scenario)
    scores = {}
    for name, spec in specs.items():
        x_hat = spec.build(phase=0).filter(data.y, data.u, data.mask)
        ratio = ((data.x - x_hat) ** 2).sum(axis=(1, 2)) / data.mse_ref.sum(axis=1)
        scores[name] = float(10 * np.log10(ratio.mean()))
        print(f"{name:16s} {scores[name]:+.3f} dB vs mse_ref")
    return scores


if __name__ == "__main__":
    main()
