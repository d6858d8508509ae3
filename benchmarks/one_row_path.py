"""The single envs' one-row path against the batched core with one row (run by hand).

Usage, from the repository root (``PYTHONPATH=.`` or the package installed)::

    python benchmarks/one_row_path.py [--episodes 200] [--repeats 3]

A single env (``gym.make``) runs its core through the one-row path
(:class:`obsgym.envs._core.OneRowPath`: episodes drawn in batches, prefixes,
Python scalars). Without it a single env would run the batched core with one row:
``reset_rows`` per episode, ``step`` on a (1, act_dim) batch, the info unbatched
(:func:`obsgym.envs._base.unbatch_info`). Both run the same episodes from the
same seed with the same pre-drawn actions here; the script prints each one's
time per step (resets included) and the ratio batched / one-row, per id, with
BLAS limited to one thread (``obsgym.threads.limit_blas_threads``), best of
``--repeats``.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import gymnasium as gym
import numpy as np

import obsgym  # noqa: F401  (registers the ids)
from obsgym.envs._base import unbatch_info
from obsgym.threads import limit_blas_threads

IDS = (
    "obsgym/LTIEstimate-v0",
    "obsgym/LTIGain-v0",
    "obsgym/MultirateGain-v0",
    "obsgym/OutlierGain-v0",
    "obsgym/MismatchEstimate-v0",
)


def _one_row(env_id: str, actions: np.ndarray, episodes: int) -> tuple[float, int]:
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    steps = 0
    t0 = time.perf_counter()
    for e in range(episodes):
        env.reset(seed=None if e else 0)
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            steps += 1
            if terminated or truncated:
                break
    return time.perf_counter() - t0, steps


def _batched(env_id: str, actions: np.ndarray, episodes: int) -> tuple[float, int]:
    single: Any = gym.make(env_id).unwrapped
    core = type(single.core)(single.scenario, 1, **single.core._init_kwargs)
    rng = np.random.default_rng(0)
    steps = 0
    t0 = time.perf_counter()
    for _ in range(episodes):
        core.reset_rows(core.rows, [rng])
        core.observe()
        unbatch_info(core.info())
        for a in actions:
            _, terminated, truncated, info = core.step(a[None].astype(np.float64))
            core.observe()
            unbatch_info(info)
            steps += 1
            if terminated[0] or truncated[0]:
                break
    return time.perf_counter() - t0, steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    print(f"one-row path vs batched core with one row (cpu count {os.cpu_count()}, 1 BLAS thread)")
    with limit_blas_threads(1):
        for env_id in IDS:
            env = gym.make(env_id)
            horizon = env.unwrapped.horizon
            rng = np.random.default_rng(1)
            actions = rng.uniform(-0.05, 0.05, (horizon, *env.action_space.shape))
            actions = actions.astype(np.float32)
            fast = min(_one_row(env_id, actions, args.episodes)[0] for _ in range(args.repeats))
            slow = min(_batched(env_id, actions, args.episodes)[0] for _ in range(args.repeats))
            per = args.episodes * horizon
            print(
                f"  {env_id:30s} one-row {1e6 * fast / per:6.2f} us/step   batched "
                f"{1e6 * slow / per:6.2f} us/step   ratio {slow / fast:5.2f}x"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
