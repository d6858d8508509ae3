"""Analytic baselines behind SB3's policy interface, so one rollout code scores both.

:class:`BaselinePolicy` gives a runner of :mod:`baselines` (an
:class:`obsgym.reference.EstimatorSpec`) the ``predict(observation, state, episode_start,
deterministic)`` of SB3's ``evaluate_policy``, on an **Estimate** env. From each
observation's newest frame it decodes ``y = y_scale * obs[:p]``, the mask ``obs[p:2p]``
and ``u = u_scale * obs[2p:2p+m]``, steps the runner (``runner.step(y, u, mask) ->
x_hat[k|k]``) and encodes the estimate as the env's action (``core.encode``, clipped to
the action box). Each episode gets a runner at ``episode_start``, for the sampling phase
of the observation's phase one-hot.

The env so scores the baseline's own estimates, up to the float32 rounding of ``y`` and
``u`` (relative 1e-7) and the env's clipping of estimates at ``action_scale * x_scale``
(6 state scales by default; it only bites under outliers). On a **Gain** id a baseline
(an estimator, not a gain policy) is scored on the paired Estimate id (same scenario,
seeds and episodes: the estimate never changes the plant;
:func:`train.config.paired_estimate_id`).
"""

from __future__ import annotations

import copy
import time
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from obsgym.envs import EstimateCore, GainCore
from obsgym.reference import EstimatorSpec

__all__ = ["BaselinePolicy", "as_rows", "encode_rows", "env_cores"]


def as_rows(observation: Any) -> tuple[NDArray[np.float64], bool]:
    """``observation`` as rows (N, d) of float64, and whether it was one row (d,).

    SB3 passes one observation (a single env) or a batch (a vector env).
    """
    obs = np.asarray(observation, dtype=np.float64)
    single = obs.ndim == 1
    return (obs[None] if single else obs), single


def encode_rows(cores: list[EstimateCore | GainCore], values: Any) -> NDArray[np.float32]:
    """Actions for rows of ``values`` (estimates or gains), by the cores of their sub-envs.

    One core holding every row (a native vector env, a single env) encodes them at once;
    otherwise row ``i`` is the ``i``-th core's.
    """
    if len(cores) == 1 and cores[0].num_envs == len(values):
        return cores[0].encode(values)
    if len(cores) != len(values):
        raise ValueError(
            f"observation must hold one row per sub-env ({len(cores)}); got {len(values)} rows"
        )
    return np.concatenate([core.encode(values[i : i + 1]) for i, core in enumerate(cores)])


def env_cores(env: Any) -> list[EstimateCore | GainCore]:
    """The batched cores behind an env: one core with ``N`` rows, or ``N`` cores of one row.

    ``env`` is an obsgym ``gym.Env``, a native ``gym.vector.VectorEnv``, or an SB3
    ``VecEnv`` (possibly wrapped) over either.
    """
    if isinstance(env, VecEnv):
        inner = env.unwrapped
        if isinstance(inner, DummyVecEnv):
            return [sub.unwrapped.core for sub in inner.envs]  # type: ignore[attr-defined]
        venv = getattr(inner, "venv", None)
        if venv is not None and hasattr(venv.unwrapped, "core"):
            return [venv.unwrapped.core]
        raise TypeError(f"env must be an obsgym env; got the VecEnv {type(inner).__name__}")
    if isinstance(env, (gym.Env, gym.vector.VectorEnv)) and hasattr(env.unwrapped, "core"):
        return [env.unwrapped.core]
    raise TypeError(f"env must be an obsgym env; got {type(env).__name__}")


class BaselinePolicy:
    """SB3-style ``predict`` around an analytic estimator on an obsgym Estimate env.

    Parameters
    ----------
    spec : EstimatorSpec
        From :func:`obsgym.reference.available_estimators`; ``spec.build(phase)``
        designs the runner (once per phase; episodes get copies).
    env : gym.Env or VectorEnv or VecEnv
        The Estimate env the policy acts on (its scales decode observations and
        its core encodes actions).

    Attributes
    ----------
    name, form : str
        The estimator's name and gain form.
    design_time : float
        Seconds spent in ``spec.build`` (all phases built so far).
    """

    def __init__(self, spec: EstimatorSpec, env: Any) -> None:
        self.spec = spec
        self.name, self.form = spec.name, spec.form
        self.cores = env_cores(env)
        core = self.cores[0]
        if not isinstance(core, EstimateCore):
            raise TypeError(
                f"BaselinePolicy acts on an Estimate env (it outputs x_hat[k|k]); got a "
                f"{type(core).__name__}. Score baselines of a Gain id on its paired Estimate id "
                "(train.config.paired_estimate_id): same scenario, same seeds, same episodes."
            )
        self.p, self.m, self.period = core.p, core.m, core.period
        self.y_scale, self.u_scale = core.y_scale, core.u_scale
        self.frame_size, self.history = core.frame_size, core.history
        self.design_time = 0.0
        self._templates: dict[int, Any] = {}
        self._runners: list[Any] = []

    def new_runner(self, phase: int = 0) -> Any:
        """A fresh runner (reset) for an episode whose step 0 has sampling phase ``phase``."""
        if phase not in self._templates:
            t0 = time.perf_counter()
            self._templates[phase] = self.spec.build(phase=phase)
            self.design_time += time.perf_counter() - t0
        runner = copy.deepcopy(self._templates[phase])
        runner.reset()
        return runner

    def reset(self) -> None:
        """Forget every row's runner: the next :meth:`predict` starts new episodes."""
        self._runners = []

    def _phases(self, obs: NDArray[np.float64]) -> NDArray[np.int64]:
        if self.period == 1:
            return np.zeros(len(obs), dtype=np.int64)
        start = self.history * self.frame_size
        return np.argmax(obs[:, start : start + self.period], axis=1)

    def decode(
        self, obs: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """Physical ``y`` (N, p), ``u`` (N, m), ``mask`` (N, p) of the newest frames of ``obs``."""
        p, m = self.p, self.m
        y = obs[:, :p] * self.y_scale
        mask = obs[:, p : 2 * p] > 0.5
        u = obs[:, 2 * p : 2 * p + m] * self.u_scale
        return y, u, mask

    def encode(self, x_hat: NDArray[np.float64]) -> NDArray[np.float32]:
        """Actions (N, n) that make the env score the estimates ``x_hat`` (N, n)."""
        return encode_rows(self.cores, x_hat)

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """Step every row's runner on its observation; returns ``(actions, state)``.

        A row starts a new episode (fresh runner) where ``episode_start`` is True, on the
        first call and after :meth:`reset`; ``deterministic`` is accepted for SB3 (the
        estimators are deterministic).
        """
        obs, single = as_rows(observation)
        N = len(obs)
        if len(self._runners) != N:
            self._runners = [None] * N
        starts = np.asarray(False if episode_start is None else episode_start, dtype=bool)
        starts = np.broadcast_to(starts, (N,))
        phases = self._phases(obs)
        y, u, mask = self.decode(obs)
        x_hat = np.empty((N, self.cores[0].n))
        for i in range(N):
            if starts[i] or self._runners[i] is None:
                self._runners[i] = self.new_runner(int(phases[i]))
            x_hat[i] = self._runners[i].step(y[i], u[i], mask[i])
        actions = self.encode(x_hat)
        return (actions[0] if single else actions), state
