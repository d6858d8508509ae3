"""obsgym's transforms as Gymnasium wrappers: any Gain env, any VecEnv, rl-zoo3's ``env_wrapper``.

The transforms of :mod:`train.sb3.transforms` (the objects :mod:`train.sb3.wrappers` runs
on obsgym's vector env) as ``gym.Wrapper`` s of one env (:class:`TransformWrapper`: a
batch of one row, read through :meth:`~obsgym.envs.gain.GainEnv.observer_step` and
:attr:`~obsgym.envs.gain.GainEnv.gain_layout`). An entry names them with rl-zoo3's key,
innermost first::

    env_wrapper:
      - train.sb3.gym_wrappers.Chi2GateWrapper: {baseline: robust_chi2, dead_zone: 0.2}
      - train.sb3.gym_wrappers.InnovationLogWrapper
      - train.sb3.gym_wrappers.RewardTransformWrapper: {kind: log}

rl-zoo3 applies them to every sub-env (``make_vec_env(wrapper_class=...)``); ``obsgym
train`` runs the same transform on all rows of its vector env
(:meth:`ObsgymWrapper.native_spec`). ``RewardTransformWrapper`` is training-only
(obsgym's evaluations skip it); the other two belong to the policy.
"""

from __future__ import annotations

import inspect
from typing import Any, ClassVar, SupportsFloat

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from train.errors import ConfigError, RunFolderError
from train.sb3.transforms import Chi2GateT, GainRows, InnovationLogT, RewardTransformT, Transform

__all__ = [
    "GYM_WRAPPERS",
    "Chi2GateWrapper",
    "InnovationLogWrapper",
    "ObsgymWrapper",
    "RewardTransformWrapper",
    "TransformWrapper",
]

ObsType = NDArray[np.float32]


class ObsgymWrapper(gym.Wrapper[ObsType, Any, ObsType, Any]):
    """Base of obsgym's Gymnasium wrappers: what an entry names and how ``obsgym`` maps it.

    Attributes
    ----------
    native : str
        The :mod:`train.sb3.wrappers` slot of the native counterpart
        (``"action_transform"``, ``"obs_transform"`` or ``"reward_transform"``).
    native_type : str
        The counterpart's ``type`` in that slot (its spec: ``type`` and the kwargs).
    training_only : bool
        Evaluations leave it out (reward transforms).
    wrapper_kwargs : dict
        The keyword arguments it was built with.
    """

    native: ClassVar[str]
    native_type: ClassVar[str]
    training_only: ClassVar[bool] = False

    def __init__(self, env: gym.Env[Any, Any], **kwargs: Any) -> None:
        super().__init__(env)
        self.wrapper_kwargs = dict(kwargs)

    @classmethod
    def native_spec(cls, kwargs: dict[str, Any]) -> tuple[str, Any]:
        """``(slot, spec)`` of the native counterpart (:func:`train.sb3.wrappers.wrapper_chain`)."""
        params = inspect.signature(cls.__init__).parameters
        allowed = [name for name in params if name not in ("self", "env")]
        unknown = sorted(set(kwargs) - set(allowed))
        if unknown:
            raise ConfigError(
                f"{cls.__qualname__} takes {', '.join(allowed) or 'no keyword arguments'}; "
                f"got {unknown}"
            )
        return cls._native_spec(kwargs)

    @classmethod
    def _native_spec(cls, kwargs: dict[str, Any]) -> tuple[str, Any]:
        return cls.native, {"type": cls.native_type, **kwargs}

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


class TransformWrapper(ObsgymWrapper):
    """A :class:`~train.sb3.transforms.Transform` on one env (a batch of one row).

    Subclasses name the transform (:attr:`transform_class`) and its native slot.
    """

    transform_class: ClassVar[type[Transform]] = Transform

    def __init__(self, env: gym.Env[Any, Any], **kwargs: Any) -> None:
        super().__init__(env, **kwargs)
        base = env.unwrapped
        is_gain = hasattr(base, "observer_step") and hasattr(base, "gain_layout")
        rows = GainRows(base, single=True) if is_gain else None
        try:
            self.transform = self.transform_class(rows, 1, **kwargs)
        except (ConfigError, RunFolderError) as err:
            if rows is None:  # say which wrapper and which env
                raise ConfigError(
                    f"{type(self).__name__}: {err}; got {type(base).__name__}"
                ) from None
            raise
        self.observation_space = self.transform.observation_space(env.observation_space)
        self.action_space = self.transform.action_space(env.action_space)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.transform.reset_rows(np.array([0]))
        return self.transform.observe(np.asarray(obs)[None])[0], info

    def step(self, action: Any) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        env_action = self.transform.act(np.asarray(action)[None])[0]
        obs, reward, terminated, truncated, info = self.env.step(env_action)
        if self.transform_class.reward is not Transform.reward:
            batch = None
            if self.transform.needs_info:
                batch = {
                    "state": np.asarray(info["state"], dtype=np.float64)[None],
                    "mse_ref": np.array([info["mse_ref"]]),
                }
            out = self.transform.reward(np.array([reward]), np.array([terminated]), batch)
            reward = float(out[0])
        if terminated or truncated:
            return self.transform.terminal(obs), reward, terminated, truncated, info
        return self.transform.observe(np.asarray(obs)[None])[0], reward, terminated, truncated, info


class RewardTransformWrapper(TransformWrapper):
    """Training-only monotone reward transform (:class:`~train.sb3.transforms.RewardTransformT`).

    Parameters
    ----------
    env : gym.Env
        Any obsgym env (a Gain env's divergence lump is transformed per remaining step).
    kind : {"log", "clip", "scale"}
    value : float
    """

    native = "reward_transform"
    training_only = True
    transform_class = RewardTransformT

    @classmethod
    def _native_spec(cls, kwargs: dict[str, Any]) -> tuple[str, Any]:
        return cls.native, {"type": kwargs.get("kind", "log"), "value": kwargs.get("value", 1.0)}

    def __init__(self, env: gym.Env[Any, Any], kind: str = "log", value: float = 1.0) -> None:
        super().__init__(env, kind=kind, value=value)


class InnovationLogWrapper(TransformWrapper):
    """Gain envs: whitened, log-compressed innovations (:class:`.transforms.InnovationLogT`)."""

    native = "obs_transform"
    native_type = "innovation_log"
    transform_class = InnovationLogT

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env)


class Chi2GateWrapper(TransformWrapper):
    """Gain envs: the policy may only down-weight samples the chi-square gated filter accepts.

    :class:`~train.sb3.transforms.Chi2GateT` (same parameters): the action is
    ``p`` per-sensor weights in ``[-1, 1]``, the observation gets ``2 p`` gate
    statistics, ``reward="residual"`` adds ``robust_chi2``'s own normalised
    squared error on the episode (read from ``info``).
    """

    native = "action_transform"
    native_type = "chi2_gate"
    transform_class = Chi2GateT

    def __init__(
        self,
        env: gym.Env[Any, Any],
        baseline: str = "robust_chi2",
        dead_zone: float = 0.0,
        reward: str = "env",
    ) -> None:
        super().__init__(env, baseline=baseline, dead_zone=dead_zone, reward=reward)


#: The wrappers ``obsgym train`` maps to its native vector env, by class.
GYM_WRAPPERS: dict[str, type[ObsgymWrapper]] = {
    f"{cls.__module__}.{cls.__qualname__}": cls
    for cls in (RewardTransformWrapper, InnovationLogWrapper, Chi2GateWrapper)
}
