"""The fast path into Stable-Baselines3: an SB3 ``VecEnv`` over obsgym's native vector env.

SB3 expects same-step autoreset (the observation returned with ``done=True`` is
already the first one of the next episode) and the last observation of the
finished episode in ``info["terminal_observation"]``, with
``info["TimeLimit.truncated"]`` for truncations. :class:`NativeVecEnv` runs the
native vector env in ``SAME_STEP`` mode and translates its batched info into
SB3's list of dicts, so training does not pay for ``DummyVecEnv``'s Python loop
over sub-envs.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

import obsgym  # noqa: F401  (registers the ids)

__all__ = ["NativeVecEnv", "make_vec_env"]

#: Info keys copied into SB3's per-env info dicts (the rest stay in ``batch_info``).
SB3_INFO_KEYS = ("mse_ref", "error_sq")


class NativeVecEnv(VecEnv):
    """SB3 ``VecEnv`` backed by an obsgym native vector env.

    Parameters
    ----------
    env_id : str
        A registered obsgym id.
    n_envs : int
        Number of parallel episodes.
    seed : int, optional
        Seed of the first reset (sub-env ``i`` gets ``seed + i``).
    env_kwargs : dict, optional
        Keyword arguments of the env (as for ``gym.make``).

    Attributes
    ----------
    venv : gymnasium.vector.VectorEnv
        The native vector env.
    batch_info : dict
        The batched info of the last step (physical units, arrays over envs).
    """

    def __init__(
        self,
        env_id: str,
        n_envs: int = 1,
        seed: int | None = None,
        env_kwargs: dict[str, Any] | None = None,
    ) -> None:
        kwargs = dict(env_kwargs or {})
        self.venv = gym.make_vec(
            env_id,
            num_envs=n_envs,
            vectorization_mode="vector_entry_point",
            autoreset_mode=AutoresetMode.SAME_STEP,
            **kwargs,
        )
        super().__init__(n_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self.env_id = env_id
        self._seed = seed
        self._actions: np.ndarray | None = None
        self.batch_info: dict[str, Any] = {}

    def reset(self) -> VecEnvObs:
        obs, info = self.venv.reset(seed=self._seed)
        self._seed = None  # later resets continue the generators
        self.batch_info = info
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, -1)

    def step_wait(self) -> VecEnvStepReturn:
        assert self._actions is not None, "step_async() first"
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        self.batch_info = info
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [
            {key: float(info[key][i]) for key in SB3_INFO_KEYS if key in info}
            for i in range(self.num_envs)
        ]
        if dones.any():
            final_obs = info["final_obs"]
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = final_obs[i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def seed(self, seed: int | None = None) -> Sequence[int | None]:  # type: ignore[override]
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    # The native env is one object: attribute access goes to it for every index.
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.venv.unwrapped, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.venv.unwrapped, attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        result = getattr(self.venv.unwrapped, method_name)(*method_args, **method_kwargs)
        return [result] * len(self._get_indices(indices))

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False] * len(self._get_indices(indices))


def make_vec_env(
    env_id: str,
    n_envs: int = 1,
    seed: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    native: bool = True,
) -> VecEnv:
    """An SB3 ``VecEnv`` of an obsgym id: native (default) or SB3's ``DummyVecEnv``.

    Both give the same episodes for the same seed: sub-env ``i`` is seeded
    ``seed + i``.
    """
    if native:
        return NativeVecEnv(env_id, n_envs, seed=seed, env_kwargs=env_kwargs)
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env

    # SB3 asks for render_mode="rgb_array" unless told otherwise; obsgym renders text only.
    kwargs = {"render_mode": None, **(env_kwargs or {})}
    return sb3_make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=kwargs)
