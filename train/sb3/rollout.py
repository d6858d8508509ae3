"""One rollout code for every estimator: SB3's ``evaluate_policy`` on seeded episodes.

:func:`rollout` runs episodes ``i = 0 .. n_episodes - 1`` of an id, each the one
``gym.make(env_id).reset(seed=seed + i)`` draws, with anything that has SB3's
``predict(observation, state, episode_start, deterministic)`` (an SB3 model, a
:class:`train.sb3.policies.BaselinePolicy`). :class:`EpisodeRecorder` keeps the physical
``info`` of every step (true state, scored estimate, ``mse_ref``, disturbance ``[w, v]``,
outlier flags, masks): every number of a report comes from what the env scored.

Metrics (:func:`baselines.metrics.db_summary`): an episode's MSE is
``mean_{k, i} (x[k, i] - x_hat[k, i])^2``, its reference ``mean_k mse_ref[k] / n``, its
ratio ``sum_k ||e[k]||^2 / sum_k mse_ref[k]``; the summary is ``10 log10`` of the mean
ratio with a Student-t 95% interval (0 dB = the analytic Kalman MMSE), ``+inf`` if an
episode diverged (a Gain env ends it early with a penalty).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.stats
from numpy.typing import NDArray
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from baselines.metrics import db_summary, episode_mse, l2_gain, peak_error
from train.sb3.checkpoint import load_normalizer
from train.sb3.vec_env import NativeVecEnv
from train.sb3.wrappers import make_policy_io

__all__ = ["EpisodeRecorder", "Rollout", "paired_db", "rollout", "summarize"]

FloatArray = NDArray[np.float64]

#: Physical info keys recorded per step (and their fill value after an episode ends).
RECORDED = ("state", "x_hat", "mse_ref", "disturbance", "outlier", "mask")


class EpisodeRecorder(VecEnvWrapper):
    """Records the first episode of every sub-env of a :class:`~train.sb3.vec_env.NativeVecEnv`.

    Wrap the native env directly (rewards are then the env's own). :meth:`result` gives
    arrays ``(N, T, ...)`` (``T`` the horizon), NaN (False for flags) after an episode's end.
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        native = venv.unwrapped
        if not isinstance(native, NativeVecEnv):
            raise TypeError(
                f"EpisodeRecorder needs a NativeVecEnv underneath; got {type(native).__name__}"
            )
        self.native = native
        self._active = np.ones(self.num_envs, dtype=bool)
        self._steps: list[dict[str, Any]] = []

    def reset(self) -> Any:
        obs = self.venv.reset()
        self._active = np.ones(self.num_envs, dtype=bool)
        self._steps = []
        return obs

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        if self._active.any():
            info = self.native.batch_info
            rec = {key: np.array(info[key], copy=True) for key in RECORDED}
            rec["reward"] = np.asarray(rewards, dtype=np.float64).copy()
            rec["diverged"] = np.asarray(
                info.get("diverged", np.zeros(self.num_envs, bool)), dtype=bool
            )
            rec["active"] = self._active.copy()
            self._steps.append(rec)
            self._active &= ~np.asarray(dones, dtype=bool)
        return obs, rewards, dones, infos

    def result(self) -> dict[str, NDArray[Any]]:
        """Arrays ``(N, T, ...)`` of the recorded steps, ``length`` (N,) and ``diverged`` (N,)."""
        if not self._steps:
            raise RuntimeError("nothing recorded: run episodes first")
        # Pad to the horizon (every episode ended early when all of them diverged).
        env: Any = self.native.venv.unwrapped
        T = max(int(env.core.horizon), len(self._steps))
        pad = T - len(self._steps)
        steps = self._steps + [
            {key: np.zeros_like(val) for key, val in self._steps[-1].items()} for _ in range(pad)
        ]
        active = np.stack([s["active"] for s in steps], axis=1)  # (N, T)
        out: dict[str, NDArray[Any]] = {}
        for key in (*RECORDED, "reward"):
            arr = np.stack([s[key] for s in steps], axis=1)
            keep = active.reshape(active.shape + (1,) * (arr.ndim - 2))
            out[key] = arr & keep if arr.dtype == bool else np.where(keep, arr, np.nan)
        out["length"] = active.sum(axis=1)
        out["diverged"] = np.any(
            np.stack([s["diverged"] & s["active"] for s in steps], axis=1), axis=1
        )
        return out


@dataclass
class Rollout:
    """Seeded episodes of one estimator on one id, in physical units.

    Attributes
    ----------
    env_id : str
    env_kwargs : dict
    seeds : ndarray of int, shape (N,)
        Episode ``i`` is ``reset(seed=seeds[i])``.
    x, x_hat : ndarray, shape (N, T, n)
        True states and the estimates the env scored (NaN after an episode's end).
    mse_ref : ndarray, shape (N, T)
    disturbance : ndarray, shape (N, T, q + r)
        ``[w[k], v[k]]``.
    outlier, mask : ndarray of bool, shape (N, T, p)
    reward : ndarray, shape (N, T)
        The env's rewards.
    length : ndarray of int, shape (N,)
    diverged : ndarray of bool, shape (N,)
    wall_time : float
        Seconds of the rollout.
    """

    env_id: str
    env_kwargs: dict[str, Any]
    seeds: NDArray[np.int64]
    x: FloatArray
    x_hat: FloatArray
    mse_ref: FloatArray
    disturbance: FloatArray
    outlier: NDArray[np.bool_]
    mask: NDArray[np.bool_]
    reward: FloatArray
    length: NDArray[np.int64]
    diverged: NDArray[np.bool_]
    wall_time: float = 0.0

    @property
    def n_episodes(self) -> int:
        return len(self.seeds)

    @property
    def errors(self) -> FloatArray:
        """``x - x_hat``, shape (N, T, n) (NaN after an episode's end)."""
        return self.x - self.x_hat

    @property
    def complete(self) -> bool:
        """Every episode ran to the horizon (none diverged)."""
        return bool(np.all(self.length == self.x.shape[1]))

    def episode_mse(self) -> FloatArray:
        """Per-episode MSE ``mean_{k, i} e[k, i]^2`` over the steps the episode ran, shape (N,)."""
        if self.complete:
            return np.asarray(episode_mse(self.x, self.x_hat), dtype=np.float64)
        return np.array([np.mean(e[:L] ** 2) for e, L in zip(self.errors, self.length)])

    def episode_ref(self) -> FloatArray:
        """Per-episode reference ``mean_k mse_ref[k] / n``, shape (N,)."""
        n = self.x.shape[2]
        return np.array([np.mean(m[:L]) / n for m, L in zip(self.mse_ref, self.length)])

    def ratios(self) -> FloatArray:
        """Per-episode ``sum_k ||e[k]||^2 / sum_k mse_ref[k]`` (inf for a diverged episode)."""
        r = self.episode_mse() / self.episode_ref()
        return np.where(self.diverged, np.inf, r)

    def l2_gains(self) -> FloatArray:
        """Per-episode ``sqrt(sum_k ||e[k]||^2 / sum_k ||[w[k], v[k]]||^2)`` (inf if diverged)."""
        if self.complete:
            return np.asarray(l2_gain(self.errors, self.disturbance), dtype=np.float64)
        return np.array(
            [
                np.inf if d else float(l2_gain(e[:L], w[:L]))
                for e, w, L, d in zip(self.errors, self.disturbance, self.length, self.diverged)
            ]
        )

    def peak_errors(self) -> FloatArray:
        """Per-episode ``max_k ||e[k]||`` (inf if diverged)."""
        if self.complete:
            return np.asarray(peak_error(self.errors), dtype=np.float64)
        return np.array(
            [
                np.inf if d else float(peak_error(e[:L]))
                for e, L, d in zip(self.errors, self.length, self.diverged)
            ]
        )

    def returns(self) -> FloatArray:
        """Per-episode sum of rewards."""
        return np.nansum(self.reward, axis=1)


def summarize(r: Rollout, confidence: float = 0.95) -> dict[str, float]:
    """MSE dB vs ``mse_ref`` with its confidence interval, and the other report metrics."""
    ratios = r.ratios()
    n_div = int(np.sum(r.diverged))
    if n_div:
        mean_db = lo = hi = float("inf")
        mean_ratio = float("inf")
    else:
        s = db_summary(r.episode_mse(), r.episode_ref(), confidence=confidence)
        mean_db, lo, hi, mean_ratio = s.mean_db, s.ci_low_db, s.ci_high_db, s.mean_ratio
    l2 = r.l2_gains()
    peaks = r.peak_errors()
    return {
        "n_episodes": r.n_episodes,
        "mse_db": mean_db,
        "ci_low_db": lo,
        "ci_high_db": hi,
        "mean_ratio": mean_ratio,
        "median_db": float(10 * np.log10(np.median(ratios))),
        "l2_gain_max": float(np.max(l2)),
        "l2_gain_mean": float(np.mean(l2)),
        "peak_error_max": float(np.max(peaks)),
        "peak_error_mean": float(np.mean(peaks)),
        "mean_return": float(np.mean(r.returns())),
        "diverged": n_div,
        "wall_time_s": r.wall_time,
    }


def paired_db(a: FloatArray, b: FloatArray, confidence: float = 0.95) -> dict[str, float]:
    """``10 log10(mean a / mean b)`` for per-episode ratios on the *same* episodes, with a CI.

    The delta-method (ratio estimator) interval ``R +- t s_d / (b_bar sqrt(N))``,
    ``d_i = a_i - R b_i``, in dB. Pairing removes the episode-to-episode variation both
    estimators share: it resolves differences far smaller than either absolute interval.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(
            f"a and b must be per-episode ratios of the same episodes; got {a.shape} and {b.shape}"
        )
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return {"delta_db": float("inf"), "ci_low_db": float("inf"), "ci_high_db": float("inf")}
    N = len(a)
    R = float(np.mean(a) / np.mean(b))
    if N < 2:
        return {
            "delta_db": float(10 * np.log10(R)),
            "ci_low_db": float("nan"),
            "ci_high_db": float("nan"),
        }
    half = (
        float(scipy.stats.t.ppf(0.5 + confidence / 2, N - 1))
        * float(np.std(a - R * b, ddof=1))
        / (float(np.mean(b)) * np.sqrt(N))
    )

    def db(v: float) -> float:
        return float("-inf") if v <= 0 else float(10 * np.log10(v))

    return {"delta_db": db(R), "ci_low_db": db(R - half), "ci_high_db": db(R + half)}


def rollout(
    policy: Any,
    env_id: str,
    n_episodes: int,
    seed: int,
    env_kwargs: dict[str, Any] | None = None,
    *,
    normalizer: VecNormalize | str | Callable[[VecEnv], VecEnv] | None = None,
    policy_io: dict[str, Any] | None = None,
    deterministic: bool = True,
) -> Rollout:
    """Run ``n_episodes`` seeded episodes of ``env_id`` with ``policy`` through ``evaluate_policy``.

    Parameters
    ----------
    policy : object with ``predict``, or callable
        An SB3 model or a baseline adapter; a callable without ``predict`` is called with
        the VecEnv and returns one (a baseline adapter needs the env it acts on).
    env_id : str
    n_episodes : int
        Episode ``i`` is seeded ``seed + i``.
    seed : int
    env_kwargs : dict, optional
    normalizer : VecNormalize, str or callable, optional
        Observation normalisation of a model trained under ``VecNormalize`` (the object,
        a ``vecnormalize.npz`` or ``env -> VecNormalize``); frozen, rewards untouched.
    policy_io : dict, optional
        The hyperparameters naming the model's wrappers
        (:func:`train.sb3.wrappers.make_policy_io`), applied inside ``normalizer``.
    deterministic : bool
        Deterministic actions (the mean of a stochastic policy).
    """
    kwargs = dict(env_kwargs or {})
    native = NativeVecEnv(env_id, n_envs=n_episodes, seed=seed, env_kwargs=kwargs)
    recorder = EpisodeRecorder(native)
    env: VecEnv = make_policy_io(VecMonitor(recorder), policy_io)
    if isinstance(normalizer, str):
        env = load_normalizer(normalizer, env)  # an .npz of arrays; never a pickle
    elif isinstance(normalizer, VecNormalize):
        src = normalizer
        frozen = VecNormalize(
            env,
            training=False,
            norm_obs=src.norm_obs,
            norm_reward=False,
            clip_obs=src.clip_obs,
            gamma=src.gamma,
            epsilon=src.epsilon,
        )
        if src.norm_obs:
            frozen.obs_rms = src.obs_rms.copy()
        env = frozen
    elif callable(normalizer):
        env = normalizer(env)
    actor = policy(env) if callable(policy) and not hasattr(policy, "predict") else policy
    t0 = time.perf_counter()
    try:
        evaluate_policy(
            actor,
            env,
            n_eval_episodes=n_episodes,
            deterministic=deterministic,
            return_episode_rewards=True,
        )
    finally:
        wall = time.perf_counter() - t0
        env.close()
    rec = recorder.result()
    return Rollout(
        env_id=env_id,
        env_kwargs=kwargs,
        seeds=seed + np.arange(n_episodes, dtype=np.int64),
        x=rec["state"],
        x_hat=rec["x_hat"],
        mse_ref=rec["mse_ref"],
        disturbance=rec["disturbance"],
        outlier=rec["outlier"],
        mask=rec["mask"],
        reward=rec["reward"],
        length=rec["length"].astype(np.int64),
        diverged=rec["diverged"],
        wall_time=wall,
    )
