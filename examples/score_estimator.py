"""Your own estimator, scored against every applicable baseline (the API and the CLI).

    python examples/score_estimator.py [--episodes N] [--out DIR]
    obsgym score --estimator examples/score_estimator.py:AlphaBeta --env obsgym/LTIEstimate-v0

``AlphaBeta`` is an object with ``filter(ys, us, masks)``: a fixed-gain observer whose
filter-form gain comes from the plant's steady-state Kalman design with inflated noise.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

import obsgym  # noqa: F401  (registers the ids)
from baselines import kalman_steady_state
from train.evaluation.score import score

ENV = "obsgym/LTIEstimate-v0"


class _AlphaBeta:
    """A fixed filter-form gain observer on the id's nominal model (batched ``filter``)."""

    def __init__(self, env_id: str = ENV, q_scale: float = 4.0) -> None:
        plant = gym.make(env_id).unwrapped.scenario.plant
        self.A, self.B, self.C, self.x0 = plant.A, plant.B, plant.C, plant.x0_mean
        design = kalman_steady_state(
            plant.A, plant.C, q_scale * plant.Q, plant.measurement_cov, G=plant.G
        )
        self.K = np.asarray(design.K)

    def filter(self, ys: np.ndarray, us: np.ndarray, masks: np.ndarray) -> np.ndarray:
        N, T, _ = ys.shape
        x_prior = np.broadcast_to(self.x0, (N, len(self.x0))).astype(float)
        out = np.empty((N, T, len(self.x0)))
        for k in range(T):
            innovation = np.where(masks[:, k], ys[:, k] - x_prior @ self.C.T, 0.0)
            out[:, k] = x_prior + innovation @ self.K.T
            x_prior = out[:, k] @ self.A.T + us[:, k] @ self.B.T
        return out


#: What ``obsgym score --estimator examples/score_estimator.py:AlphaBeta`` names.
AlphaBeta = _AlphaBeta()


def main(argv: list[str] | None = None) -> object:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--out", type=Path, help="also write score.csv and score.json here")
    args = parser.parse_args(argv)
    table = score(AlphaBeta, ENV, n_episodes=args.episodes, name="alpha_beta")
    print(table)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        table.to_csv(args.out / "score.csv")
        table.to_json(args.out / "score.json")
    return table


if __name__ == "__main__":
    main()
