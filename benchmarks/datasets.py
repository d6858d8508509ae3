"""Dataset generation benchmark (run by hand, not a test): ``obsgym.datasets.episodes``.

Usage, from the repository root (``PYTHONPATH=.`` or the package installed)::

    python benchmarks/datasets.py [--episodes 10000] [--env obsgym/LTIEstimate-v0] [--repeat 3]

Prints, for ``N`` episodes seeded ``0 .. N-1`` (best of ``--repeat``):

- the floor: one generator per seed and its two raw draws (what any exact
  per-seed generation must pay);
- the whole :func:`obsgym.datasets.episodes` call (draws, simulation, masks,
  reference estimate and ``mse_ref``), and its ratio to the floor;
- for comparison, ``N`` single-env ``reset(seed=s)`` calls (measured on a
  tenth of the episodes and scaled).

The target: 10,000 episodes of LTIEstimate-v0 in at most 2 s.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from obsgym.threads import blas_threads, limit_blas_threads


def _best(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10_000)
    parser.add_argument("--env", default="obsgym/LTIEstimate-v0")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)

    import gymnasium as gym

    from obsgym import datasets
    from obsgym.scenarios import _layout

    N = args.episodes
    seeds = np.arange(N)
    source = datasets.EpisodeSource(args.env)
    lay = _layout(source.scenario, source.horizon)

    def floor() -> None:
        z = np.empty((N, lay.n_normal))
        u = np.empty((N, lay.n_uniform))
        for i, gen in enumerate(datasets.seed_generators(seeds)):
            gen.standard_normal(out=z[i])
            gen.random(out=u[i])

    source.episodes(seeds[:64])  # warm the caches (schedule, scans, covariances)
    t_floor = _best(floor, args.repeat)
    t_data = _best(lambda: source.episodes(seeds), args.repeat)
    env = gym.make(args.env)
    n_env = max(N // 10, 1)
    t0 = time.perf_counter()
    for s in range(n_env):
        env.reset(seed=int(s))
    t_env = (time.perf_counter() - t0) * N / n_env
    env.close()
    T = source.horizon
    print(
        f"{args.env}: {N} episodes x {T} steps (cpu count {os.cpu_count()}, best of {args.repeat})"
    )
    print(f"  floor (generators + raw draws) {t_floor:8.3f} s")
    print(
        f"  datasets.episodes              {t_data:8.3f} s  ({t_data / t_floor:.2f} x the floor; "
        f"{N * T / t_data / 1e6:.2f} M steps/s)"
    )
    print(
        f"  single-env reset(seed=s)       {t_env:8.3f} s  (scaled from {n_env} resets; "
        f"{t_env / t_data:.1f} x datasets.episodes)"
    )
    return 0


if __name__ == "__main__":
    with limit_blas_threads(blas_threads()):
        raise SystemExit(main())
