"""``obsgym bench``: how fast obsgym's envs step on this machine, against CartPole-v1.

Two measurements, each side by side with its yardstick in the same run:

``single``
    ``gym.make`` env of every obsgym id (or ``--ids``), random actions sampled in
    advance, reset when an episode ends; steps/s against Gymnasium's
    ``CartPole-v1`` driven the same way. Targets (:func:`single_target`): estimate
    envs >= 1, gain envs >= 0.5, the Outlier gain id >= 0.3.
``vector``
    The native vector env (``vectorization_mode="vector_entry_point"``) with 256
    sub-envs against ``gym.make_vec("CartPole-v1", 256,
    vectorization_mode="vector_entry_point")``. Target: ratio >= 1.

Each measurement is repeated (``--repeats``) with the yardstick measured right before it, and the
median is printed; every ratio line reads ``ratio <value> (target <target>: met|NOT met)``, followed
by where the time went: the share spent in resets, the ratio the steps alone would give, and the
*draw floor* (the random numbers of one episode drawn the cheapest way, :func:`draw_time`, per env
step, against CartPole's whole step: any implementation that builds whole episodes from the env's
generator pays that much). ``--quick`` shrinks the budgets to seconds (a smoke test, not figures).
The header names the machine and its load.

The benchmarks of the project's internals (the Kalman filter against filterpy, the steady-state
design against python-control, PPO's training throughput, memory) are in
``benchmarks/throughput.py`` of the repository.

Examples
--------
``obsgym bench --only single --ids obsgym/LTIGain-v0`` ; ``obsgym bench --quick``.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import platform
import statistics
import time
import timeit
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

import obsgym
from obsgym.draws import draw
from obsgym.envs import RESET_BATCH
from train.errors import ConfigError

__all__ = [
    "BENCHMARKS", "QUICK", "Budget", "EnvRate", "draw_time", "header", "median_pairs", "ratio_line",
    "run_benchmarks", "run_single", "run_vector", "single_env_rate", "single_target",
    "vector_env_rate",
]  # fmt: skip

BENCHMARKS = ("single", "vector")


@dataclass(frozen=True)
class Budget:
    """Sizes of one run (``--quick`` shrinks them)."""

    single_steps: int = 20_000
    vector_envs: int = 256
    vector_steps: int = 1_000
    repeats: int = 3


QUICK = Budget(single_steps=1_000, vector_envs=256, vector_steps=40, repeats=1)


@dataclass(frozen=True)
class EnvRate:
    """Throughput of an env under random actions, and where its time went.

    Attributes
    ----------
    steps_per_s : float
        Env steps per second, resets included (for a vector env: sub-env steps).
    mean_episode : float
        Env steps per finished episode (``nan`` if none finished).
    reset_share : float
        Fraction of the time spent in resets (single env: ``env.reset``; native
        vector env: building new episodes, ``core.reset_rows``); ``nan`` where
        it is not measured (CartPole's vector env).
    """

    steps_per_s: float
    mean_episode: float
    reset_share: float

    @property
    def steps_alone_per_s(self) -> float:
        """Steps per second of the time outside resets (``nan`` if not measured)."""
        return self.steps_per_s / (1.0 - self.reset_share)


def single_env_rate(env_id: str, steps: int, seed: int = 0) -> EnvRate:
    """Throughput of ``gym.make(env_id)`` under random actions.

    Actions are sampled before the clock starts; the env is reset when an episode ends (resets are
    part of the cost, and timed on their own too).
    """
    env = gym.make(env_id)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    env.reset(seed=seed)
    episodes, in_reset, clock = 0, 0.0, time.perf_counter
    start = clock()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            t0 = clock()
            env.reset()
            in_reset += clock() - t0
            episodes += 1
    elapsed = clock() - start
    env.close()
    return EnvRate(
        steps / elapsed, steps / episodes if episodes else float("nan"), in_reset / elapsed
    )


def vector_env_rate(env_id: str, num_envs: int, steps: int, seed: int = 0) -> EnvRate:
    """Throughput (``num_envs * steps / time``) of the native vector env under random actions.

    For obsgym ids the time spent building new episodes (``core.reset_rows``, the autoresets) is
    measured too.
    """
    venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point")
    venv.action_space.seed(seed)
    actions = [venv.action_space.sample() for _ in range(steps)]
    venv.reset(seed=seed)
    in_reset = [0.0]
    core = getattr(venv.unwrapped, "core", None)
    if core is not None:
        reset_rows = core.reset_rows

        def timed_reset_rows(*args: Any) -> None:
            t0 = time.perf_counter()
            reset_rows(*args)
            in_reset[0] += time.perf_counter() - t0

        core.reset_rows = timed_reset_rows
    episodes = 0
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = venv.step(action)
        episodes += int(np.count_nonzero(terminated | truncated))
    elapsed = time.perf_counter() - start
    venv.close()
    share = in_reset[0] / elapsed if core is not None else float("nan")
    total = num_envs * steps
    return EnvRate(total / elapsed, total / episodes if episodes else float("nan"), share)


def draw_time(env_id: str, episodes: int = RESET_BATCH, repeats: int = 5) -> float:
    """Seconds to draw the random numbers of one episode of ``env_id`` (best of ``repeats``).

    Times :func:`obsgym.draws.draw` of ``episodes`` episodes at once (two generator calls: the
    cheapest way to draw them, what a single env's batch of episodes does) and divides by
    ``episodes``. Every implementation that builds whole episodes from the env's ``np_random`` pays
    at least this per episode, whatever else it does.
    """
    env = gym.make(env_id)
    unwrapped: Any = env.unwrapped
    n_normal, n_uniform = unwrapped.scenario.n_draws()
    env.close()
    rng, number = np.random.default_rng(0), 50
    times = timeit.repeat(
        lambda: draw(rng, episodes, n_normal, n_uniform), number=number, repeat=repeats
    )
    return min(times) / (number * episodes)


def ratio_line(what: str, ratio: float, target: float, unit: str = "") -> str:
    """``<what>  ratio <ratio> (target >= <target>: met|NOT met)``."""
    verdict = "met" if ratio >= target else "NOT met"
    return f"{what}  ratio {ratio:.3f}{unit} (target >= {target:g}{unit}: {verdict})"


def median_pairs(
    measure: Callable[[], float], yardstick: Callable[[], float], repeats: int
) -> tuple[float, float, float]:
    """Medians of ``measure``, ``yardstick`` (measured right before it) and their ratio."""
    refs, ours = [], []
    for _ in range(repeats):
        refs.append(yardstick())
        ours.append(measure())
    med = statistics.median
    return med(ours), med(refs), med(o / r for o, r in zip(ours, refs))


def _analysis(env_id: str, ours: list[EnvRate], refs: list[EnvRate]) -> str:
    """Reset share, the ratio of the steps alone, and the draw floor (medians over runs)."""
    med = statistics.median
    share = med(r.reset_share for r in ours)
    alone = med(o.steps_alone_per_s / r.steps_per_s for o, r in zip(ours, refs))
    length = med(r.mean_episode for r in ours)
    ended = length == length  # not nan: some episode ended
    text = (
        f"  {f'mean episode {length:.0f} steps' if ended else 'no episode ended'}; "
        f"resets {100 * share:.0f}% of the time, steps alone ratio {alone:.2f}"
    )
    if ended:  # the floor: what the draws alone cost per env step, and the ratio they leave
        draw_s, cartpole_s = draw_time(env_id), 1.0 / med(r.steps_per_s for r in refs)
        per_step = draw_s / length
        text += (
            f"; draws alone {draw_s * 1e6:.2f} us per episode = {per_step * 1e6:.3f} us per step "
            f"vs CartPole's whole step {cartpole_s * 1e6:.3f} us: ratio <= "
            f"{cartpole_s / per_step:.2f}"
        )
    return text


def single_target(env_id: str) -> float:
    """Target ratio of a single env against CartPole-v1.

    Estimate envs >= 1; gain envs >= 0.5 (they run an observer and divergence tests per step), the
    Outlier gain id >= 0.3 (random gains diverge within a few steps there, so it is mostly resets).
    """
    if "Gain" not in env_id:
        return 1.0
    return 0.3 if "Outlier" in env_id else 0.5


def _run_rates(
    tag: str, ids: Sequence[str], rate: Callable[[str], EnvRate], budget: Budget,
    out: Callable[[str], None], unit: str = "steps/s",
    target: Callable[[str], float] = lambda _: 1.0,
) -> None:  # fmt: skip
    """One line per id: ``rate(id)`` against ``rate("CartPole-v1")``, ratio and time split."""
    for env_id in ids:
        ours: list[EnvRate] = []
        refs: list[EnvRate] = []
        for _ in range(budget.repeats):  # the yardstick right before each measurement
            refs.append(rate("CartPole-v1"))
            ours.append(rate(env_id))
        ratio = statistics.median(o.steps_per_s / r.steps_per_s for o, r in zip(ours, refs))
        mine = statistics.median(r.steps_per_s for r in ours)
        ref = statistics.median(r.steps_per_s for r in refs)
        what = f"[{tag}] {env_id:28s} {mine:12,.0f} steps/s vs CartPole-v1 {ref:12,.0f} {unit}"
        out(ratio_line(what, ratio, target(env_id)) + _analysis(env_id, ours, refs))


def header(repeats: int, quick: bool) -> str:
    """The first line of a benchmark run: versions, CPUs, load average and repeats."""
    load = " ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "n/a"
    return (
        f"obsgym bench: python {platform.python_version()}, numpy {np.__version__}, "
        f"gymnasium {gym.__version__}; {os.cpu_count()} CPUs, load average {load}; "
        f"repeats {repeats}{' (quick)' if quick else ''}"
    )


def run_single(ids: Sequence[str], budget: Budget, seed: int, out: Callable[[str], None]) -> None:
    """The ``single`` lines of ``ids``."""
    rate = functools.partial(single_env_rate, steps=budget.single_steps, seed=seed)
    _run_rates("single", ids, rate, budget, out, target=single_target)


def run_vector(ids: Sequence[str], budget: Budget, seed: int, out: Callable[[str], None]) -> None:
    """The ``vector`` lines of ``ids``."""
    rate = functools.partial(
        vector_env_rate, num_envs=budget.vector_envs, steps=budget.vector_steps, seed=seed
    )
    _run_rates("vector", ids, rate, budget, out, f"steps/s ({budget.vector_envs} envs)")


def run_benchmarks(
    chosen: Sequence[str], ids: Sequence[str] | None, budget: Budget, seed: int, quick: bool
) -> None:
    """Print the header, the lines of the ``chosen`` benchmarks on ``ids`` (None: every id).

    Raises
    ------
    ConfigError
        An unknown benchmark, an id that is not registered, a budget below 1.
    """
    unknown = [name for name in chosen if name not in BENCHMARKS]
    if unknown:
        raise ConfigError(
            f"--only must name benchmarks among {', '.join(BENCHMARKS)}; got {unknown}"
        )
    ids = list(ids) if ids else list(obsgym.env_ids())
    bad = [env_id for env_id in ids if env_id not in gym.registry]
    if bad:
        raise ConfigError(f"--ids must be registered ids; got {bad}")
    if min(dataclasses.astuple(budget)) < 1:
        raise ConfigError("--repeats and the step counts must be >= 1")

    def out(line: str) -> None:
        print(line, flush=True)

    out(header(budget.repeats, quick))
    start = time.perf_counter()
    if "single" in chosen:
        run_single(ids, budget, seed, out)
    if "vector" in chosen:
        run_vector(ids, budget, seed, out)
    out(f"done in {time.perf_counter() - start:.1f} s")
