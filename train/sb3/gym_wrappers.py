"""obsgym's transforms as Gymnasium wrappers: any Gain env, any VecEnv, rl-zoo3's ``env_wrapper``.

The same transforms as :mod:`train.sb3.wrappers` (same arithmetic,
:mod:`train.sb3.gating`), as ``gym.Wrapper`` s of one env, reading it through
the public observer view :meth:`~obsgym.envs.gain.GainEnv.observer_step` /
:attr:`~obsgym.envs.gain.GainEnv.gain_layout`. A hyperparameter entry names them
with rl-zoo3's key, innermost first::

    env_wrapper:
      - train.sb3.gym_wrappers.Chi2GateWrapper: {baseline: robust_chi2, dead_zone: 0.2}
      - train.sb3.gym_wrappers.InnovationLogWrapper
      - train.sb3.gym_wrappers.RewardTransformWrapper: {kind: log}

rl-zoo3 applies them to every sub-env (``make_vec_env(wrapper_class=...)``);
``obsgym train`` runs each one's native counterpart (:attr:`NATIVE`) on its own
vector env. ``RewardTransformWrapper`` is training-only (obsgym's evaluations
skip it); the other two belong to the policy (training and evaluation).
"""

from __future__ import annotations

from typing import Any, ClassVar, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from train.config import CLIError
from train.sb3.gating import (
    Chi2GateFilter,
    check_reward_transform,
    innovation_log,
    innovation_scale,
    transform_rewards,
)

__all__ = [
    "GYM_WRAPPERS",
    "Chi2GateWrapper",
    "InnovationLogWrapper",
    "ObsgymWrapper",
    "RewardTransformWrapper",
]

ObsType = NDArray[np.float32]


def _gain_env(env: gym.Env[Any, Any], what: str) -> Any:
    base = env.unwrapped
    if not (hasattr(base, "observer_step") and hasattr(base, "gain_layout")):
        raise CLIError(f"{what} needs a Gain env; got {type(base).__name__}")
    return base


class ObsgymWrapper(gym.Wrapper[ObsType, Any, ObsType, Any]):
    """Base of obsgym's Gymnasium wrappers: what an entry names and how ``obsgym`` maps it.

    Attributes
    ----------
    native : str
        The :mod:`train.sb3.wrappers` spec this wrapper is on a native vector env
        (``"action_transform"``, ``"obs_transform"`` or ``"reward_transform"``).
    training_only : bool
        Evaluations leave it out (reward transforms).
    wrapper_kwargs : dict
        The keyword arguments it was built with.
    """

    native: ClassVar[str]
    training_only: ClassVar[bool] = False

    def __init__(self, env: gym.Env[Any, Any], **kwargs: Any) -> None:
        super().__init__(env)
        self.wrapper_kwargs = dict(kwargs)

    @classmethod
    def native_spec(cls, kwargs: dict[str, Any]) -> tuple[str, Any]:
        """``(slot, spec)`` of the native counterpart (:func:`train.sb3.wrappers.wrapper_chain`)."""
        import inspect

        params = inspect.signature(cls.__init__).parameters
        allowed = [name for name in params if name not in ("self", "env")]
        unknown = sorted(set(kwargs) - set(allowed))
        if unknown:
            raise CLIError(
                f"{cls.__qualname__} takes {', '.join(allowed) or 'no keyword arguments'}; "
                f"got {unknown}"
            )
        return cls._native_spec(kwargs)

    @classmethod
    def _native_spec(cls, kwargs: dict[str, Any]) -> tuple[str, Any]:
        raise NotImplementedError

    @property
    def obsgym_wrappers(self) -> list[dict[str, Any]]:
        """The obsgym wrappers from the innermost to this one, as ``env_wrapper`` entries."""
        inner: list[dict[str, Any]] = []
        env: Any = self.env
        while isinstance(env, gym.Wrapper):
            if isinstance(env, ObsgymWrapper):
                inner = env.obsgym_wrappers
                break
            env = env.env
        name = f"{type(self).__module__}.{type(self).__qualname__}"
        return [*inner, {name: dict(self.wrapper_kwargs)}]


class RewardTransformWrapper(ObsgymWrapper):
    """Training-only monotone reward transform (``log``, ``clip``, ``scale``; see wrappers.py).

    Parameters
    ----------
    env : gym.Env
        Any obsgym env (a Gain env's divergence lump is transformed per remaining step).
    kind : {"log", "clip", "scale"}
    value : float
    """

    native = "reward_transform"
    training_only = True

    @classmethod
    def _native_spec(cls, kwargs: dict[str, Any]) -> tuple[str, Any]:
        return cls.native, {"type": kwargs.get("kind", "log"), "value": kwargs.get("value", 1.0)}

    def __init__(self, env: gym.Env[Any, Any], kind: str = "log", value: float = 1.0) -> None:
        super().__init__(env, kind=kind, value=value)
        self.kind, self.value = check_reward_transform(kind, value)
        layout = getattr(env.unwrapped, "gain_layout", None)
        self._penalty = None if layout is None else layout.divergence_penalty

    def step(self, action: Any) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        out = transform_rewards(self.kind, self.value, [reward], [terminated], self._penalty)
        return obs, float(out[0]), terminated, truncated, info


class InnovationLogWrapper(ObsgymWrapper):
    """Gain envs: innovations whitened by their Kalman standard deviation, log-compressed.

    :class:`train.sb3.wrappers.InnovationLogTransform` as a Gymnasium wrapper.
    """

    native = "obs_transform"

    @classmethod
    def _native_spec(cls, kwargs: dict[str, Any]) -> tuple[str, Any]:
        return cls.native, "innovation_log"

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env)
        layout = _gain_env(env, "InnovationLogWrapper").gain_layout
        self.index = layout.innovation_index
        self.scale = innovation_scale(layout)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        return innovation_log(obs, self.index, self.scale), info

    def step(self, action: Any) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return innovation_log(obs, self.index, self.scale), reward, terminated, truncated, info


class Chi2GateWrapper(ObsgymWrapper):
    """Gain envs: the policy may only down-weight samples the chi-square gated filter accepts.

    :class:`train.sb3.wrappers.Chi2Gate` as a Gymnasium wrapper (same parameters):
    the action is ``p`` per-sensor weights in ``[-1, 1]``, the observation gets
    ``2 p`` gate statistics, ``reward="residual"`` adds ``robust_chi2``'s own
    normalised squared error on the episode (read from ``info``).
    """

    native = "action_transform"

    @classmethod
    def _native_spec(cls, kwargs: dict[str, Any]) -> tuple[str, Any]:
        return cls.native, {"type": "chi2_gate", **kwargs}

    def __init__(
        self,
        env: gym.Env[Any, Any],
        baseline: str = "robust_chi2",
        dead_zone: float = 0.0,
        reward: str = "env",
    ) -> None:
        super().__init__(env, baseline=baseline, dead_zone=dead_zone, reward=reward)
        self.base = _gain_env(env, "action_transform chi2_gate")
        self.gate_filter = Chi2GateFilter(self.base.scenario, 1, baseline, dead_zone, reward)
        p = self.base.gain_layout.p
        box = env.observation_space
        assert isinstance(box, spaces.Box)
        self.observation_space = spaces.Box(
            np.concatenate([box.low, np.full(2 * p, -np.inf, dtype=np.float32)]),
            np.concatenate([box.high, np.full(2 * p, np.inf, dtype=np.float32)]),
            dtype=np.float32,
        )
        self.action_space = spaces.Box(-1.0, 1.0, (p,), dtype=np.float32)
        self._p = p

    def _observe(self, obs: Any, done: bool = False) -> ObsType:
        if done:  # no sample follows the last step: its statistics are zero
            extra = np.zeros(2 * self._p, dtype=np.float32)
        else:
            extra = self.gate_filter.statistics(self.base.observer_step())[0].astype(np.float32)
        return np.concatenate([np.asarray(obs, dtype=np.float32), extra])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.gate_filter.reset_rows(np.array([0]), self.base.observer_step().x_prior)
        return self._observe(obs), info

    def step(self, action: Any) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        if self.gate_filter.residual_reward:
            self.gate_filter.shadow_update(self.base.observer_step())
        K = self.gate_filter.gains(np.asarray(action, dtype=np.float64)[None])
        obs, reward, terminated, truncated, info = self.env.step(self.base.gain_to_action(K[0]))
        if self.gate_filter.residual_reward:
            state = np.asarray(info["state"], dtype=np.float64)[None]
            shadow = self.gate_filter.shadow_reward(state, np.array([info["mse_ref"]]))
            # As on the native path: the env reward in float32 (SB3 VecEnvs), then the sum.
            reward = float(np.float32(float(np.float32(reward)) + float(shadow[0])))
        return self._observe(obs, terminated or truncated), reward, terminated, truncated, info


#: The wrappers ``obsgym train`` maps to its native vector env, by class.
GYM_WRAPPERS: dict[str, type[ObsgymWrapper]] = {
    f"{cls.__module__}.{cls.__qualname__}": cls
    for cls in (RewardTransformWrapper, InnovationLogWrapper, Chi2GateWrapper)
}
