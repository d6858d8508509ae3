"""Reward transforms (training only) and observation transforms (training and evaluation).

Evaluation always scores the env's own MSE from ``info``, never these rewards.

Under outliers (``obsgym/Outlier*``) the per-step reward
``-||e||^2 / mse_ref`` of an estimator that follows an outlier is of order
``-1e6`` while a good step earns about ``-1``: value targets span six decades
and PPO's value loss is dominated by a handful of samples. A hyperparameter
entry can ask for

``reward_transform: {type: log}``         ``r -> -log(1 - r)``  (monotone; -1 -> -0.69, -1e6 -> -13.8)
``reward_transform: {type: clip, value: c}``  ``r -> max(r, -c)``
``reward_transform: {type: scale, value: c}`` ``r -> c r``

or ``normalize: {norm_obs: false, norm_reward: true}`` (SB3's ``VecNormalize``:
rewards divided by the running standard deviation of the discounted return,
which keeps the objective, the MSE, unchanged up to scale).

A Gain env ends a diverged episode with the lump reward
``-divergence_penalty * (horizon - k)``; the transforms treat it as
``horizon - k`` steps of ``-divergence_penalty`` each, so compressing the
rewards never makes diverging cheaper than it was.
The reports and the evaluation callback read ``info`` (physical units), never
these rewards.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from train.config import CLIError

__all__ = ["InnovationLogTransform", "RewardTransform", "make_obs_transform", "make_reward_transform"]

KINDS = ("log", "clip", "scale")


class RewardTransform(VecEnvWrapper):
    """Apply a monotone transform to the rewards of a VecEnv.

    Parameters
    ----------
    venv : VecEnv
    kind : {"log", "clip", "scale"}
    value : float
        The clip level ``c`` (``r -> max(r, -c)``) or the factor (``r -> c r``).
    """

    def __init__(self, venv: VecEnv, kind: str, value: float = 1.0) -> None:
        super().__init__(venv)
        if kind not in KINDS:
            raise CLIError(f"reward_transform type must be one of {', '.join(KINDS)}; got {kind!r}")
        value = float(value)
        if not (np.isfinite(value) and value > 0):
            raise CLIError(f"reward_transform value must be a positive number; got {value!r}")
        self.kind, self.value = kind, value
        core = getattr(getattr(venv.unwrapped, "venv", None), "unwrapped", None)
        penalty = getattr(getattr(core, "core", None), "divergence_penalty", None)
        self._penalty: float | None = None if penalty is None else float(penalty)

    def transform(self, rewards: np.ndarray) -> np.ndarray:
        r = np.asarray(rewards, dtype=np.float64)
        if self.kind == "log":
            out = -np.log1p(np.maximum(-r, 0.0))
        elif self.kind == "clip":
            out = np.maximum(r, -self.value)
        else:
            out = self.value * r
        return out.astype(np.float32)

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        out = self.transform(rewards)
        if self._penalty is not None and np.any(dones):
            # A Gain env ends a diverged episode with one lump penalty
            # -divergence_penalty * (remaining steps): transform it per remaining step, or a
            # compressing transform (log, clip) would make diverging cheap.
            for i in np.flatnonzero(dones):
                if not infos[i].get("TimeLimit.truncated", False) and rewards[i] < 0:
                    remaining = -float(rewards[i]) / self._penalty
                    out[i] = remaining * self.transform(np.array([-self._penalty]))[0]
        return obs, out, dones, infos


def make_reward_transform(venv: VecEnv, spec: Any) -> VecEnv:
    """Wrap ``venv`` as a hyperparameter entry's ``reward_transform`` asks (None: unchanged)."""
    if spec is None or spec is False:
        return venv
    if isinstance(spec, str):
        spec = {"type": spec}
    if not isinstance(spec, dict) or "type" not in spec:
        raise CLIError(f"reward_transform must be a mapping with a 'type'; got {spec!r}")
    unknown = set(spec) - {"type", "value"}
    if unknown:
        raise CLIError(f"reward_transform takes the keys type and value; got {sorted(unknown)}")
    return RewardTransform(venv, spec["type"], spec.get("value", 1.0))


class InnovationLogTransform(VecEnvWrapper):
    """Gain envs: innovations in units of their Kalman standard deviation, log-compressed.

    A Gain env's observation holds the innovation ``nu = y - C x_hat[k|k-1]``
    divided by the output scale ``y_scale`` (the spread of ``y`` itself). On a
    precise sensor a normal innovation is then ~1e-3 and an outlier ~10: a
    policy network sees zeros on normal steps and needs enormous weights to
    gate outliers. This wrapper replaces each innovation entry (every history
    frame) by ``sign(z) log(1 + |z|)`` with ``z = nu / sqrt(S_ii)``, ``S = C P C^T + R``
    the steady-state Kalman innovation covariance (all channels sampled), so a
    normal innovation is O(1) and an outlier of 1e4 standard deviations ~9.
    The transform is part of the policy's input: training and evaluation both
    apply it (the run's config records it).
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        from baselines.kalman import kalman_steady_state
        from obsgym.envs._core import GainCore

        native = getattr(venv.unwrapped, "venv", None)
        core = getattr(getattr(native, "unwrapped", None), "core", None)
        if not isinstance(core, GainCore):
            raise CLIError("obs_transform innovation_log needs a Gain env (its observation holds innovations)")
        plant = core.scenario.plant
        design = kalman_steady_state(plant.A, plant.C, plant.Q, plant.measurement_cov, G=plant.G)
        S = plant.C @ design.P_prior @ plant.C.T + plant.measurement_cov
        self.sigma = np.sqrt(np.diag(S)) / core.y_scale  # innovation std in observation units
        p, f = core.p, core.frame_size
        self.index = (np.arange(core.history)[:, None] * f + np.arange(p)[None, :]).ravel()
        self.scale = np.tile(self.sigma, core.history)

    def transform(self, obs: np.ndarray) -> np.ndarray:
        out = np.array(obs, dtype=np.float32, copy=True)
        z = out[..., self.index] / self.scale
        out[..., self.index] = np.sign(z) * np.log1p(np.abs(z))
        return out

    def reset(self) -> Any:
        return self.transform(self.venv.reset())

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        for i in np.flatnonzero(dones):
            if "terminal_observation" in infos[i]:
                infos[i]["terminal_observation"] = self.transform(infos[i]["terminal_observation"])
        return self.transform(obs), rewards, dones, infos


OBS_TRANSFORMS = {"innovation_log": InnovationLogTransform}


def make_obs_transform(venv: VecEnv, spec: Any) -> VecEnv:
    """Wrap ``venv`` as a hyperparameter entry's ``obs_transform`` asks (None: unchanged)."""
    if spec is None or spec is False:
        return venv
    kind = spec.get("type") if isinstance(spec, dict) else spec
    if kind not in OBS_TRANSFORMS:
        raise CLIError(f"obs_transform must be one of {', '.join(OBS_TRANSFORMS)}; got {spec!r}")
    return OBS_TRANSFORMS[kind](venv)
