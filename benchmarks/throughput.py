"""The throughput benchmarks of obsgym's internals, each against its yardstick in one run.

Run from the repository root (``pip install -e '.[test]'``: filterpy and python-control
are in the test extra)::

    python benchmarks/throughput.py [--quick] [--only single,vector,kalman,design,ppo,memory]

``single``, ``vector``
    The env throughput of ``obsgym bench`` (:mod:`train.bench`) against CartPole-v1.
``kalman``
    :class:`baselines.kalman_filters.KalmanFilter` against filterpy's ``KalmanFilter``
    ``update``/``predict`` loop on the same data (n = 4, p = 2, m = 1; the
    estimates must agree, ``allclose``), three lines: ``filter`` on one fully
    sampled episode of 10,000 steps, building the filter included (target
    >= 1.5x); the ``step`` loop on the same episode (>= 1x); ``filter`` on
    256 episodes x 1,000 steps whose masks differ (30 % dropout, so every
    episode has its own covariances; filterpy on the first 8 of them, with the
    sampled rows of ``H`` and block of ``R`` per step), time per sample (>= 20x).
    Skipped with a note when filterpy is not installed.
``design``
    :func:`baselines.kalman_designs.kalman_steady_state` (its detectability and
    stabilisability checks included) against python-control's ``dlqe`` on the
    same 100 random observable plants (n = 4, p = 2), time per design; the
    designs must agree. Target >= 1x. Skipped with a note without python-control.
``ppo``
    PPO training throughput (``model.learn``) with the native SB3 path
    (:class:`train.sb3.vec_env.NativeVecEnv`) against SB3's ``DummyVecEnv`` of the
    same env, 8 sub-envs, ``torch.set_num_threads(1)``, same hyper-parameters,
    torch's distribution argument checks off on both sides as in ``obsgym train``
    (:func:`train.sb3.train.distribution_validation`). Target: >= 1.3x. Also
    microseconds per env step of ``learn``, of ``PPO.train`` and of the vec env
    (``step`` and ``reset``, timed inside ``learn``) on both sides, and the ratio
    a native env that cost nothing would give.
``memory``
    Resident memory at ten checkpoints of a 1,000,000-step single-env rollout.
    Target: flat (growth below 5 MB after the first checkpoint).

Each measurement is repeated (``--repeats``) with the yardstick measured right
before it, and the median is printed. BLAS threads are limited to
:func:`obsgym.threads.blas_threads` (one unless ``OBSGYM_BLAS_THREADS`` says
otherwise).
"""

from __future__ import annotations

import argparse
import gc
import importlib
import os
import resource
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

import obsgym
from obsgym import presets
from obsgym.threads import blas_threads, limit_blas_threads
from train import bench
from train.bench import median_pairs, ratio_line, run_single, run_vector

BENCHMARKS = ("single", "vector", "kalman", "design", "ppo", "memory")

#: PPO hyper-parameters (those of ``obsgym/LTIGain-v0`` in ``train/hyperparams/ppo.yml``,
#: the benchmark's default id, with 8 sub-envs instead of 4).
PPO_KWARGS: dict[str, Any] = {
    "n_steps": 512,
    "batch_size": 256,
    "n_epochs": 10,
    "gamma": 0.5,
    "gae_lambda": 0.9,
    "learning_rate": 3e-4,
    "ent_coef": 0.0,
    "policy_kwargs": {"log_std_init": -2.0, "net_arch": [64, 64]},
}


@dataclass(frozen=True)
class Budget:
    """Sizes of one run (``--quick`` shrinks them)."""

    single_steps: int = 20_000
    vector_envs: int = 256
    vector_steps: int = 1_000
    kalman_long_steps: int = 10_000
    kalman_episodes: int = 256
    kalman_steps: int = 1_000
    filterpy_episodes: int = 8
    design_plants: int = 100
    ppo_envs: int = 8
    ppo_steps: int = 32_768  # 8 PPO iterations: shorter runs are dominated by warm-up noise
    ppo_n_steps: int = 512
    memory_steps: int = 1_000_000
    repeats: int = 3


QUICK = Budget(
    single_steps=1_000,
    vector_envs=256,
    vector_steps=40,
    kalman_long_steps=500,
    kalman_episodes=32,
    kalman_steps=200,
    filterpy_episodes=1,
    design_plants=5,
    ppo_envs=8,
    ppo_steps=512,
    ppo_n_steps=32,
    memory_steps=5_000,
    repeats=1,
)


# ------------------------------------------------------------------------- measurements
def _kalman_plant(seed: int) -> Any:
    return presets.random_observable(n=4, p=2, m=1, seed=seed)


def _our_filter(plant: Any) -> Any:
    return plant.kalman_filter()


def _filterpy_filter(plant: Any) -> Any:
    from filterpy.kalman import KalmanFilter as FilterpyKalman

    fkf = FilterpyKalman(dim_x=plant.n, dim_z=plant.p, dim_u=plant.m)
    fkf.F, fkf.H, fkf.B = plant.A.copy(), plant.C.copy(), plant.B.copy()
    fkf.Q, fkf.R = plant.process_cov.copy(), plant.measurement_cov.copy()
    fkf.x, fkf.P = plant.x0_mean.copy(), plant.P0.copy()
    return fkf


def _filterpy_episode(plant: Any, y: Any, u: Any, mask: Any) -> Any:
    """filterpy's ``update``/``predict`` loop on one episode; a partly sampled step passes
    the sampled rows of ``H`` and the block of ``R`` (filterpy's per-call arguments)."""
    fkf = _filterpy_filter(plant)
    T = y.shape[0]
    out = np.empty((T, plant.n))
    C, R = plant.C, plant.measurement_cov
    full = bool(mask.all())
    for k in range(T):
        if full:
            fkf.update(y[k])
        else:
            active = np.flatnonzero(mask[k])
            if active.size == plant.p:
                fkf.update(y[k], R=R, H=C)
            elif active.size:
                fkf.update(y[k, active], R=R[np.ix_(active, active)], H=C[active])
            else:
                fkf.update(None)
        out[k] = fkf.x
        fkf.predict(u=u[k])
    return out


@dataclass(frozen=True)
class KalmanTimes:
    """Seconds of obsgym's Kalman filter and of filterpy's loop on the same data.

    Attributes
    ----------
    ours : float
        obsgym (``filter`` or the ``step`` loop), building the filter included.
    filterpy : float
        filterpy's ``update``/``predict`` loop, building the filter included.
    samples_ours, samples_filterpy : int
        Samples (episode steps) each side processed.
    agree : bool
        The estimates are ``allclose`` (rtol 1e-6, atol 1e-8) on the shared episodes.
    """

    ours: float
    filterpy: float
    samples_ours: int
    samples_filterpy: int
    agree: bool

    @property
    def ratio(self) -> float:
        """filterpy's time per sample over obsgym's (> 1: obsgym is faster)."""
        return (self.filterpy / self.samples_filterpy) / (self.ours / self.samples_ours)


def kalman_episode_times(steps: int, seed: int = 0, loop: bool = False) -> KalmanTimes:
    """One fully sampled episode (n = 4, p = 2, m = 1): ``filter`` (or the ``step`` loop).

    Both sides build their filter inside the timed region.
    """
    plant = _kalman_plant(seed)
    rng = np.random.default_rng(seed)
    y = rng.standard_normal((steps, plant.p))
    u = rng.standard_normal((steps, plant.m))
    mask = np.ones((steps, plant.p), dtype=bool)
    start = time.perf_counter()
    kf = _our_filter(plant)
    if loop:
        x_hat = np.empty((steps, plant.n))
        for k in range(steps):
            x_hat[k] = kf.step(y[k], u[k])
    else:
        x_hat = kf.filter(y, u)
    ours = time.perf_counter() - start
    start = time.perf_counter()
    ref = _filterpy_episode(plant, y, u, mask)
    theirs = time.perf_counter() - start
    agree = bool(np.allclose(x_hat, ref, rtol=1e-6, atol=1e-8))
    return KalmanTimes(ours, theirs, steps, steps, agree)


def kalman_batch_times(
    episodes: int, steps: int, filterpy_episodes: int, seed: int = 0, dropout: float = 0.3
) -> KalmanTimes:
    """A batch whose masks differ (each channel missing with probability ``dropout``).

    obsgym's ``filter`` runs the per-episode covariance path on all ``episodes``;
    filterpy's loop runs the first ``filterpy_episodes`` of the same data
    (its cost per sample does not depend on how many there are).
    """
    plant = _kalman_plant(seed)
    rng = np.random.default_rng(seed)
    y = rng.standard_normal((episodes, steps, plant.p))
    u = rng.standard_normal((episodes, steps, plant.m))
    mask = rng.random((episodes, steps, plant.p)) >= dropout
    start = time.perf_counter()
    x_hat = _our_filter(plant).filter(y, u, mask)
    ours = time.perf_counter() - start
    E = min(filterpy_episodes, episodes)
    start = time.perf_counter()
    ref = np.stack([_filterpy_episode(plant, y[i], u[i], mask[i]) for i in range(E)])
    theirs = time.perf_counter() - start
    agree = bool(np.allclose(x_hat[:E], ref, rtol=1e-6, atol=1e-8))
    return KalmanTimes(ours, theirs, episodes * steps, E * steps, agree)


def design_times(plants: int, seed: int = 0) -> tuple[float, float, bool]:
    """Seconds per design of ``kalman_steady_state`` and ``control.dlqe``; whether they agree.

    The same ``plants`` random observable plants (n = 4, p = 2; seeds
    ``seed, seed + 1, ...``) on both sides, designs compared by their
    predictor gains ``L`` and priors ``P`` (rtol 1e-8).
    """
    import control

    from baselines.kalman_designs import kalman_steady_state

    models = [_kalman_plant(seed + i) for i in range(plants)]
    data = []
    for plant in models:
        W = plant.G @ plant.Q @ plant.G.T
        data.append((plant.A, plant.C, 0.5 * (W + W.T), plant.measurement_cov))
    eye = np.eye(models[0].n)
    start = time.perf_counter()
    ours = [kalman_steady_state(A, C, W, R) for A, C, W, R in data]
    t_ours = (time.perf_counter() - start) / plants
    start = time.perf_counter()
    theirs = [control.dlqe(A, eye, C, W, R) for A, C, W, R in data]
    t_theirs = (time.perf_counter() - start) / plants
    agree = all(
        np.allclose(d.L, L, rtol=1e-8, atol=1e-10) and np.allclose(d.P_prior, P, rtol=1e-8)
        for d, (L, P, _) in zip(ours, theirs)
    )
    return t_ours, t_theirs, agree


@dataclass(frozen=True)
class PPORate:
    """Throughput of one ``PPO.learn`` and how its time splits.

    Attributes
    ----------
    seconds : float
        Wall time of ``learn``.
    timesteps : int
        Env steps collected.
    train_seconds : float
        Time in ``PPO.train`` (the gradient updates; they do not depend on the env).
    env_seconds : float
        Time in the vec env's ``step`` and ``reset`` calls (``VecMonitor`` included).
    """

    seconds: float
    timesteps: int
    train_seconds: float
    env_seconds: float

    @property
    def steps_per_s(self) -> float:
        """Env steps per second of the whole ``learn``."""
        return self.timesteps / self.seconds

    @property
    def rollout_steps_per_s(self) -> float:
        """Env steps per second of the rollout phase (``learn`` minus ``PPO.train``)."""
        return self.timesteps / (self.seconds - self.train_seconds)


def ppo_rate(
    env_id: str, native: bool, n_envs: int, total_steps: int, n_steps: int, seed: int = 0
) -> PPORate:
    """One ``PPO.learn`` on ``n_envs`` sub-envs (native SB3 path or ``DummyVecEnv``), timed.

    Both envs are wrapped in ``VecMonitor`` as ``obsgym train`` does; torch runs
    on one thread (restored afterwards). ``PPO.train`` and the vec env's
    ``step`` / ``reset`` are timed inside the run.
    """
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    from train.sb3.train import distribution_validation
    from train.sb3.vec_env import NativeVecEnv

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        if native:
            venv: Any = NativeVecEnv(env_id, n_envs, seed=seed)
        else:
            venv = DummyVecEnv([lambda: gym.make(env_id) for _ in range(n_envs)])
            venv.seed(seed)
        venv = VecMonitor(venv)
        kwargs = dict(PPO_KWARGS)
        kwargs["n_steps"] = n_steps
        kwargs["batch_size"] = min(int(kwargs["batch_size"]), n_steps * n_envs)
        model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **kwargs)
        spent = {"train": 0.0, "env": 0.0}

        def timed(fn: Callable[..., Any], key: str) -> Callable[..., Any]:
            def call(*args: Any, **kw: Any) -> Any:
                t0 = time.perf_counter()
                try:
                    return fn(*args, **kw)
                finally:
                    spent[key] += time.perf_counter() - t0

            return call

        model.train = timed(model.train, "train")  # type: ignore[method-assign]
        venv.step = timed(venv.step, "env")
        venv.reset = timed(venv.reset, "env")
        with distribution_validation(False):  # as `obsgym train` runs
            start = time.perf_counter()
            model.learn(total_timesteps=total_steps)
            elapsed = time.perf_counter() - start
        venv.close()
        return PPORate(elapsed, model.num_timesteps, spent["train"], spent["env"])
    finally:
        torch.set_num_threads(threads)


def _rss_mb() -> float:
    """Current resident set size in MB (``/proc/self/statm``; peak RSS elsewhere)."""
    try:
        with open("/proc/self/statm", encoding="ascii") as fh:
            pages = int(fh.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):  # pragma: no cover - not Linux
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def memory_checkpoints(
    env_id: str, steps: int, n_checkpoints: int = 10, seed: int = 0
) -> list[tuple[int, float]]:
    """Resident memory (MB) after each tenth of a ``steps``-step single-env rollout.

    Random actions come from one array sampled in advance (uniform in the box).
    """
    env = gym.make(env_id)
    low, high = env.action_space.low, env.action_space.high
    actions = np.random.default_rng(seed).uniform(low, high, (steps, *low.shape))
    actions = actions.astype(np.float32)
    env.reset(seed=seed)
    every = max(steps // n_checkpoints, 1)
    out = []
    gc.collect()
    for t in range(steps):
        _, _, terminated, truncated, _ = env.step(actions[t])
        if terminated or truncated:
            env.reset()
        if (t + 1) % every == 0:
            out.append((t + 1, _rss_mb()))
    env.close()
    return out


# ----------------------------------------------------------------------------- report
def _missing(module: str) -> str | None:
    """``None`` if ``module`` imports, else the note printed instead of its comparison."""
    try:
        importlib.import_module(module)
    except ImportError:
        return (
            f"skipped: {module} is not installed (it is in the test extra: "
            f"pip install -e '.[test]')"
        )
    return None


def run_kalman(budget: Budget, seed: int, out: Callable[[str], None]) -> None:
    note = _missing("filterpy")
    if note:
        out(f"[kalman] KalmanFilter vs filterpy {note}")
        return
    cases: list[tuple[str, float, Callable[[], KalmanTimes]]] = [
        (
            f"KalmanFilter(...).filter one episode of {budget.kalman_long_steps:,} steps "
            "(n=4, p=2, m=1, all sampled, building included)",
            1.5,
            lambda: kalman_episode_times(budget.kalman_long_steps, seed),
        ),
        (
            f"KalmanFilter.step loop on the same episode ({budget.kalman_long_steps:,} steps)",
            1.0,
            lambda: kalman_episode_times(budget.kalman_long_steps, seed, loop=True),
        ),
        (
            f"KalmanFilter.filter {budget.kalman_episodes} x {budget.kalman_steps} "
            "(n=4, p=2), masks differ (30% dropout: per-episode covariances)",
            20.0,
            lambda: kalman_batch_times(
                budget.kalman_episodes, budget.kalman_steps, budget.filterpy_episodes, seed
            ),
        ),
    ]
    for what, target, measure in cases:
        results = [measure() for _ in range(budget.repeats)]
        ours = statistics.median(r.ours / r.samples_ours for r in results)
        theirs = statistics.median(r.filterpy / r.samples_filterpy for r in results)
        ratio = statistics.median(r.ratio for r in results)
        agree = all(r.agree for r in results)
        out(
            ratio_line(
                f"[kalman] {what} {ours * 1e6:.3f} us/sample vs filterpy {theirs * 1e6:.2f} "
                "us/sample",
                ratio,
                target,
                "x",
            )
            + f"  allclose {agree}"
        )


def run_design(budget: Budget, seed: int, out: Callable[[str], None]) -> None:
    note = _missing("control")
    if note:
        out(f"[design] kalman_steady_state vs control.dlqe {note}")
        return
    results = [design_times(budget.design_plants, seed) for _ in range(budget.repeats)]
    ours = statistics.median(r[0] for r in results)
    theirs = statistics.median(r[1] for r in results)
    ratio = statistics.median(r[1] / r[0] for r in results)
    agree = all(r[2] for r in results)
    out(
        ratio_line(
            f"[design] kalman_steady_state on {budget.design_plants} random plants (n=4, p=2, "
            f"checks included) {ours * 1e3:.3f} ms vs control.dlqe {theirs * 1e3:.3f} ms "
            "per design",
            ratio,
            1.0,
            "x",
        )
        + f"  allclose {agree}"
    )


def run_ppo(env_id: str, budget: Budget, seed: int, out: Callable[[str], None]) -> None:
    args = (budget.ppo_envs, budget.ppo_steps, budget.ppo_n_steps, seed)
    runs: dict[bool, list[PPORate]] = {True: [], False: []}

    def learn(native: bool) -> float:
        runs[native].append(ppo_rate(env_id, native, *args))
        return runs[native][-1].steps_per_s

    rate, ref, ratio = median_pairs(lambda: learn(True), lambda: learn(False), budget.repeats)
    med = statistics.median
    pairs = list(zip(runs[True], runs[False]))
    collect = med(a.rollout_steps_per_s / b.rollout_steps_per_s for a, b in pairs)
    # The same learn with an env that costs nothing: the native run minus its env time.
    free_env = med(b.seconds / (a.seconds - a.env_seconds) for a, b in pairs)

    def per_step(key: str, native: bool) -> float:
        return med(getattr(r, key) / r.timesteps for r in runs[native]) * 1e6

    out(
        ratio_line(
            f"[ppo] {env_id} NativeVecEnv {rate:,.0f} steps/s vs DummyVecEnv {ref:,.0f} steps/s "
            f"({budget.ppo_envs} envs, {budget.ppo_steps} steps, learn)",
            ratio,
            1.3,
            "x",
        )
        + f"  rollout phase alone: {med(r.rollout_steps_per_s for r in runs[True]):,.0f} vs "
        f"{med(r.rollout_steps_per_s for r in runs[False]):,.0f} steps/s, {collect:.2f}x; "
        f"us per step native / DummyVecEnv: learn {per_step('seconds', True):.1f} / "
        f"{per_step('seconds', False):.1f}, PPO.train {per_step('train_seconds', True):.1f} / "
        f"{per_step('train_seconds', False):.1f}, env {per_step('env_seconds', True):.1f} / "
        f"{per_step('env_seconds', False):.1f}; a free native env would give {free_env:.2f}x"
    )


def run_memory(env_id: str, budget: Budget, seed: int, out: Callable[[str], None]) -> None:
    points = memory_checkpoints(env_id, budget.memory_steps, seed=seed)
    first = points[0][1]
    growth = max(mb for _, mb in points) - first
    text = ", ".join(f"{t:,}: {mb:.1f}" for t, mb in points)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    verdict = "met" if growth < 5.0 else "NOT met"
    out(
        f"[memory] {env_id} {budget.memory_steps:,}-step rollout, RSS MB at steps {text}; "
        f"growth {growth:.2f} MB after the first checkpoint (target: flat, < 5 MB: {verdict}); "
        f"process peak RSS {peak:.0f} MB"
    )


# ------------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="benchmarks/throughput.py",
        description=(__doc__ or "").split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--only",
        default=",".join(BENCHMARKS),
        help=f"comma-separated benchmarks to run, from {', '.join(BENCHMARKS)} (default: all)",
    )
    parser.add_argument(
        "--ids",
        nargs="+",
        default=None,
        help="obsgym ids of the single and vector benchmarks (default: every registered id)",
    )
    parser.add_argument("--quick", action="store_true", help="tiny budgets (seconds in total)")
    parser.add_argument(
        "--repeats", type=int, default=None, help="repetitions; the median is printed"
    )
    parser.add_argument("--steps", type=int, default=None, help="single-env steps per measurement")
    parser.add_argument(
        "--vector-steps", type=int, default=None, help="vector-env steps per measurement"
    )
    parser.add_argument("--ppo-env", default="obsgym/LTIGain-v0", help="id of the PPO benchmark")
    parser.add_argument("--ppo-steps", type=int, default=None, help="PPO timesteps per measurement")
    parser.add_argument(
        "--memory-env", default="obsgym/MultirateGain-v0", help="id of the memory benchmark"
    )
    parser.add_argument(
        "--memory-steps", type=int, default=None, help="steps of the memory rollout"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of envs and actions")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks selected by ``argv`` (``sys.argv[1:]`` by default); returns 0."""
    args = build_parser().parse_args(argv)
    with limit_blas_threads(blas_threads()):
        return _main(args)


def _main(args: argparse.Namespace) -> int:
    chosen = [name.strip() for name in args.only.split(",") if name.strip()]
    unknown = [name for name in chosen if name not in BENCHMARKS]
    if unknown:
        raise SystemExit(
            f"--only must name benchmarks among {', '.join(BENCHMARKS)}; got {unknown}"
        )
    ids = list(args.ids) if args.ids else list(obsgym.env_ids())
    bad = [env_id for env_id in ids if env_id not in gym.registry]
    if bad:
        raise SystemExit(f"--ids must be registered ids; got {bad}")
    base = QUICK if args.quick else Budget()
    changes = {
        key: val
        for key, val in (
            ("repeats", args.repeats),
            ("single_steps", args.steps),
            ("vector_steps", args.vector_steps),
            ("ppo_steps", args.ppo_steps),
            ("memory_steps", args.memory_steps),
        )
        if val is not None
    }
    budget = Budget(**{**base.__dict__, **changes})
    if min(budget.__dict__.values()) < 1:
        raise SystemExit("--repeats and the step counts must be >= 1")

    def out(line: str) -> None:
        print(line, flush=True)

    out(bench.header(budget.repeats, args.quick))
    start = time.perf_counter()
    if "single" in chosen:
        run_single(ids, budget, args.seed, out)
    if "vector" in chosen:
        run_vector(ids, budget, args.seed, out)
    if "kalman" in chosen:
        run_kalman(budget, args.seed, out)
    if "design" in chosen:
        run_design(budget, args.seed, out)
    if "ppo" in chosen:
        run_ppo(args.ppo_env, budget, args.seed, out)
    if "memory" in chosen:
        run_memory(args.memory_env, budget, args.seed, out)
    out(f"done in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
