"""Steady-state step and reset costs of every obsgym id (run by hand, not a test).

Where ``obsgym bench`` measures throughput under random actions (resets included),
this separates the two costs, for the single env (through ``gym.make``'s wrappers)
and the native vector env with 256 sub-envs:

- step: whole episodes under the reference policy (the reference estimate or the
  reference Kalman gain, encoded before the clock starts), so no episode ends
  early; resets are not timed;
- reset: ``env.reset()`` of a single env, and a reset of all 256 rows.

CartPole-v1 is printed first as the yardstick. Usage, from the repository root
(``pip install -e .`` or ``PYTHONPATH=.``)::

    python benchmarks/step_costs.py [--ids obsgym/LTIGain-v0 ...]
"""

from __future__ import annotations

import argparse
import time
import timeit

import gymnasium as gym

import obsgym
from obsgym.threads import blas_threads, limit_blas_threads


def _best(fn, number: int, repeat: int = 5) -> float:
    """Best time per call (us) over ``repeat`` runs of ``number`` calls."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def cartpole() -> str:
    env = gym.make("CartPole-v1")
    env.reset(seed=0)

    def step() -> None:
        _, _, terminated, truncated, _ = env.step(1)
        if terminated or truncated:
            env.reset()

    venv = gym.make_vec("CartPole-v1", num_envs=256, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    action = venv.action_space.sample()
    return (
        f"{'CartPole-v1':28s} single step {_best(step, 20_000):6.2f} us  "
        f"reset {_best(env.reset, 2_000):6.1f} us | "
        f"vector step {_best(lambda: venv.step(action), 2_000):6.1f} us (256 envs)"
    )


def costs(env_id: str) -> str:
    env = gym.make(env_id)
    gain = env_id in {s.id for s in obsgym.ENV_SPECS if s.kind == "gain"}
    steps = []
    for seed in range(3):
        env.reset(seed=seed)
        core = env.unwrapped.core
        target = core.refs.K[0] if gain else core.refs.x_hat[0]
        actions = [core.encode(t[None])[0] for t in target]
        start = time.perf_counter()
        for action in actions:
            env.step(action)
        steps.append((time.perf_counter() - start) / len(actions) * 1e6)
    reset = _best(env.reset, 300)

    venv = gym.make_vec(env_id, num_envs=256, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    vcore = venv.unwrapped.core
    elapsed = 0.0
    for _ in range(vcore.horizon - 1):
        target = vcore.refs.K if gain else vcore.refs.x_hat
        action = vcore.encode(target[vcore.rows, vcore.k])
        start = time.perf_counter()
        venv.step(action)
        elapsed += time.perf_counter() - start
    rngs = venv.unwrapped._rngs
    wide = _best(lambda: vcore.reset_rows(vcore.rows, rngs), 2, 3) / 1e3
    return (
        f"{env_id:28s} single step {min(steps):6.2f} us  reset {reset:6.0f} us | "
        f"vector step {elapsed / (vcore.horizon - 1) * 1e6:6.1f} us  reset(256) {wide:6.1f} ms"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--ids", nargs="+", default=list(obsgym.env_ids()), help="obsgym ids")
    args = parser.parse_args(argv)
    print(cartpole(), flush=True)
    for env_id in args.ids:
        print(costs(env_id), flush=True)
    return 0


if __name__ == "__main__":
    with limit_blas_threads(blas_threads()):
        raise SystemExit(main())
