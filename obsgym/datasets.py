"""Whole episodes of any id or scenario as arrays, drawn exactly as the envs draw them.

Supervised estimators (KalmanNet, recurrent filters) train on simulated
sequences with the true states as labels. :func:`episodes` returns them for
any registered id (or a :class:`~obsgym.scenarios.Scenario`), batched:

- ``y``, ``u``, ``mask``: what an estimator sees (``y`` is 0 on unsampled channels);
- ``x``: the true states (the labels);
- ``x_hat_ref``, ``mse_ref``: the reference estimate and the reward normaliser
  ``trace(P[k|k])`` of the env (so ``-||x - x_hat||^2 / mse_ref`` is the env's reward);
- ``theta``: the per-episode unknown parameters, where the scenario has any
  (``None`` otherwise).

Episode ``i`` for seed ``seeds[i]`` is the episode ``reset(seed=seeds[i])``
draws on the id (``gym.make(env_id, **env_kwargs)``): Gymnasium seeds the
env's ``np_random`` with ``Generator(PCG64(SeedSequence(seed)))`` and the env
draws its episode from that generator through
:meth:`obsgym.scenarios.Scenario.generate_each` and its problem's references
(:meth:`obsgym.envs._problem.EstimationProblem.references`). Here every
episode gets that generator and the batch goes through the same two calls, so
the cost is one generator and two draws per episode plus the vectorised
simulation (``benchmarks/datasets.py``). ``tests/obsgym/test_datasets.py``
checks the equality on every registered id.

Examples
--------
>>> from obsgym import datasets
>>> data = datasets.episodes("obsgym/MultirateEstimate-v0", seed=10_000, n_episodes=4)
>>> data.y.shape, data.x.shape, data.mse_ref.shape, data.theta is None
((4, 240, 2), (4, 240, 3), (4, 240), True)
>>> data.seeds.tolist()
[10000, 10001, 10002, 10003]
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.errors import UnknownNameError
from baselines.validation import as_positive_int
from obsgym.envs._core import make_problem
from obsgym.envs._problem import EstimationProblem
from obsgym.registration import env_ids
from obsgym.scenarios import Scenario
from obsgym.threads import blas_threads, limit_blas_threads

__all__ = ["EpisodeData", "EpisodeSource", "episodes", "seed_generators"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class EpisodeData:
    """A batch of whole episodes (physical units).

    Attributes
    ----------
    y : ndarray, shape (N, T, p)
        Measurements (with outliers), exactly 0 on unsampled channels.
    u : ndarray, shape (N, T, m)
        Known applied inputs; ``u[k]`` drives ``x[k+1]``.
    mask : ndarray of bool, shape (N, T, p)
        Sampling masks (True = sampled).
    x : ndarray, shape (N, T, n)
        True states.
    x_hat_ref : ndarray, shape (N, T, n)
        The env's reference estimate ``x_hat[k|k]``.
    mse_ref : ndarray, shape (N, T)
        The env's reward normaliser (trace of the Kalman filter's ``P[k|k]``).
    seeds : ndarray of int, shape (N,)
        Episode ``i`` is ``reset(seed=seeds[i])`` (-1 when drawn from a generator).
    start : ndarray of int, shape (N,)
        Absolute time of step 0 (its sampling phase is ``start mod period``).
    outliers : ndarray of bool, shape (N, T, p)
        Which samples carry an outlier.
    theta : ndarray, shape (N, ...), or None
        Per-episode unknown parameters of the scenario; None if it has none.
    """

    y: FloatArray
    u: FloatArray
    mask: NDArray[np.bool_]
    x: FloatArray
    x_hat_ref: FloatArray
    mse_ref: FloatArray
    seeds: NDArray[np.int64]
    start: NDArray[np.int64]
    outliers: NDArray[np.bool_]
    theta: FloatArray | None = None

    @property
    def n_episodes(self) -> int:
        return int(self.x.shape[0])

    @property
    def horizon(self) -> int:
        return int(self.x.shape[1])

    def __len__(self) -> int:
        return self.n_episodes

    def take(self, rows: ArrayLike) -> EpisodeData:
        """The episodes ``rows`` (an index array or a slice), as a new batch."""
        idx = rows if isinstance(rows, slice) else np.asarray(rows, dtype=np.int64)
        return EpisodeData(
            y=self.y[idx],
            u=self.u[idx],
            mask=self.mask[idx],
            x=self.x[idx],
            x_hat_ref=self.x_hat_ref[idx],
            mse_ref=self.mse_ref[idx],
            seeds=self.seeds[idx],
            start=self.start[idx],
            outliers=self.outliers[idx],
            theta=None if self.theta is None else self.theta[idx],
        )


def seed_generators(seeds: ArrayLike) -> list[np.random.Generator]:
    """The generators ``reset(seed=s)`` gives an env, one per seed.

    Gymnasium's ``seeding.np_random(s)`` is ``Generator(PCG64(SeedSequence(s)))``.

    Raises
    ------
    ValueError
        If a seed is not a non-negative integer.
    """
    arr = np.asarray(seeds)
    if arr.ndim != 1 or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"seeds must be a 1-D sequence of integers; got {seeds!r}")
    if arr.size and int(arr.min()) < 0:
        raise ValueError(f"seeds must be non-negative integers; got minimum {int(arr.min())}")
    return [np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(s)))) for s in arr]


class EpisodeSource:
    """The episodes of one id (with env kwargs) or one scenario.

    Parameters
    ----------
    env : str or Scenario
        A registered id (``obsgym/`` may be left out) or a scenario.
    **env_kwargs
        Keyword arguments of ``gym.make(env, ...)`` (only for an id); those that
        only shape observations or actions do not change the episodes.

    Attributes
    ----------
    scenario : Scenario
    problem : EstimationProblem
        Scales and references (shared with the envs of the same scenario).
    env_id : str or None
    """

    def __init__(self, env: str | Scenario, **env_kwargs: Any) -> None:
        if isinstance(env, Scenario):
            if env_kwargs:
                raise TypeError(
                    f"env_kwargs only apply to an env id; got {sorted(env_kwargs)} with a Scenario"
                )
            self.env_id: str | None = None
            self.scenario = env
            self.problem: EstimationProblem = make_problem(env)
            return
        if not isinstance(env, str):
            raise TypeError(f"env must be an env id or a Scenario; got {type(env).__name__}")
        env_id = env if env in env_ids() or "/" in env else f"obsgym/{env}"
        if env_id not in env_ids():
            raise UnknownNameError(
                f"env must be a registered obsgym id; got {env!r} (`obsgym list` shows them)"
            )
        made = gym.make(env_id, disable_env_checker=True, **env_kwargs)
        try:
            inner: Any = made.unwrapped
            self.env_id = env_id
            self.scenario = inner.scenario
            self.problem = inner.problem
        finally:
            made.close()

    @property
    def n(self) -> int:
        return int(self.scenario.plant.n)

    @property
    def m(self) -> int:
        return int(self.scenario.plant.m)

    @property
    def p(self) -> int:
        return int(self.scenario.plant.p)

    @property
    def horizon(self) -> int:
        return int(self.scenario.horizon)

    def from_generators(
        self, rngs: Sequence[np.random.Generator], seeds: ArrayLike | None = None
    ) -> EpisodeData:
        """One episode per generator, as a single env draws it from that generator.

        Generation is thousands of small linear-algebra problems (a 3x3 ``expm`` per
        episode of a spring-damper prior), which a multi-threaded BLAS only slows
        down: it runs with :func:`obsgym.threads.blas_threads` threads (one unless
        ``OBSGYM_BLAS_THREADS`` says otherwise; ``0`` lifts the limit).
        """
        rngs = list(rngs)
        if not rngs:
            raise ValueError("rngs must hold at least one generator; got none")
        with limit_blas_threads(blas_threads()):
            ep = self.scenario.generate_each(rngs)
            refs = self.problem.references(ep)
        theta = getattr(ep, "theta", None)
        if theta is None:
            theta = getattr(refs, "theta", None)
        seed_arr = (
            np.full(len(rngs), -1, dtype=np.int64)
            if seeds is None
            else np.asarray(seeds, dtype=np.int64)
        )
        return EpisodeData(
            y=ep.y,
            u=ep.u,
            mask=ep.mask,
            x=ep.x,
            x_hat_ref=refs.x_hat,
            mse_ref=refs.mse,
            seeds=seed_arr,
            start=ep.start,
            outliers=ep.outliers,
            theta=None if theta is None else np.asarray(theta),
        )

    def episodes(self, seeds: ArrayLike) -> EpisodeData:
        """Episode ``i`` is what ``reset(seed=seeds[i])`` draws."""
        arr = np.asarray(seeds)
        return self.from_generators(seed_generators(arr), arr)

    def stream(self, rng: np.random.Generator, n_episodes: int) -> EpisodeData:
        """``n_episodes`` consecutive episodes of one generator.

        The same episodes a single env gives on consecutive resets after it was
        seeded with that generator (``reset(seed=s)``, then ``reset()`` ...).
        """
        N = as_positive_int("n_episodes", n_episodes)
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator; got {type(rng).__name__}")
        return self.from_generators([rng] * N)


def episodes(
    env: str | Scenario,
    seeds: ArrayLike | None = None,
    *,
    seed: int | None = None,
    n_episodes: int | None = None,
    **env_kwargs: Any,
) -> EpisodeData:
    """Whole episodes of an id or scenario, episode ``i`` being ``reset(seed=seeds[i])``.

    Parameters
    ----------
    env : str or Scenario
        A registered id or a scenario.
    seeds : array_like of int, shape (N,), optional
        One seed per episode.
    seed, n_episodes : int, optional
        Instead of ``seeds``: ``seeds = seed + arange(n_episodes)`` (the report's
        convention: episode ``i`` of a report seeded ``s`` is ``reset(seed=s + i)``).
    **env_kwargs
        Keyword arguments of ``gym.make`` (ids only).

    Returns
    -------
    EpisodeData
    """
    if seeds is None:
        if seed is None or n_episodes is None:
            raise TypeError("episodes needs seeds, or seed and n_episodes")
        N = as_positive_int("n_episodes", n_episodes)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer; got {seed!r}")
        seeds = int(seed) + np.arange(N, dtype=np.int64)
    elif seed is not None or n_episodes is not None:
        raise TypeError("episodes takes seeds or (seed, n_episodes), not both")
    return EpisodeSource(env, **env_kwargs).episodes(seeds)
