"""Training-only transforms of the reward (evaluation always scores the env's own MSE).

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

__all__ = ["RewardTransform", "make_reward_transform"]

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
