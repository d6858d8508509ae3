"""The fast path into Stable-Baselines3: an SB3 ``VecEnv`` over obsgym's native vector env.

SB3 expects same-step autoreset (the observation returned with ``done=True`` is the
next episode's first) with the finished episode's last observation in
``info["terminal_observation"]`` and ``info["TimeLimit.truncated"]``. :class:`NativeVecEnv`
runs the native vector env in ``SAME_STEP`` mode and turns its batched info into SB3's
list of dicts, without ``DummyVecEnv``'s Python loop over sub-envs.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray
from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

import obsgym  # noqa: F401  (registers the ids)

__all__ = ["NativeVecEnv", "make_vec_env"]

#: Info keys copied into SB3's per-env info dicts (the rest stay in ``batch_info``).
SB3_INFO_KEYS = ("mse_ref", "error_sq")


class NativeVecEnv(VecEnv):
    """SB3 ``VecEnv`` backed by an obsgym native vector env.

    It answers as SB3's ``DummyVecEnv`` over ``gym.make`` of the id: the same
    observations, rewards, dones, ``terminal_observation``, ``TimeLimit.truncated`` and
    ``reset_infos`` (also after an autoreset), and the per-sub-env attributes and methods
    of :meth:`get_attr` / :meth:`env_method` (``spec``, ``horizon``, ``scenario``,
    ``baselines()``, ``gain_to_action(K)`` at each sub-env's current step, ...; see
    :mod:`obsgym.envs.vector`). :meth:`set_attr` stores new attributes per sub-env and
    refuses the ones the batched core shares (``horizon``, ``scenario``, ...). The seeds
    of SB3's :meth:`seed` go to the next :meth:`reset`; ``set_options`` is accepted and
    ignored, as by the single envs. :meth:`env_is_wrapped` is False for every class (no
    ``gym.Wrapper``; ``Monitor`` statistics come from ``VecMonitor``). With
    ``render_mode="rgb_array"``, :meth:`get_images` (SB3's ``render()``) gives each
    sub-env's frame.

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
        The batched info of the last step (physical units, one array per key
        over envs, without masks): for a sub-env that ended, its last step
        (not the reset info of its next episode). After :meth:`reset`, the
        reset info.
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
        if seed is not None:
            self._seeds = [seed + i for i in range(self.num_envs)]
        self._actions: np.ndarray | None = None
        self.batch_info: dict[str, Any] = {}

    @property
    def _native(self) -> Any:
        return self.venv.unwrapped

    @property
    def reset_infos(self) -> list[dict[str, Any]]:  # type: ignore[override]
        """Each sub-env's last reset info (after :meth:`reset` or an autoreset), as in SB3.

        A step only keeps the batched reset info of the rows that ended (training never
        reads it); reading this attribute builds the same dicts ``DummyVecEnv`` keeps.
        """
        for i, pending in enumerate(self._pending_reset):
            if pending is not None:
                src, j = pending
                self._reset_infos[i] = _row_infos(src, np.array([j]))[0]
                self._pending_reset[i] = None
        return self._reset_infos

    @reset_infos.setter
    def reset_infos(self, value: list[dict[str, Any]]) -> None:
        self._reset_infos = list(value)
        self._pending_reset: list[tuple[dict[str, Any], int] | None] = [None] * len(value)

    def reset(self) -> VecEnvObs:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        # A list of per-sub-env seeds, as SyncVectorEnv takes them.
        obs, info = self.venv.reset(seed=seeds)  # type: ignore[arg-type]
        self._reset_seeds()  # later resets continue the generators
        self._reset_options()
        self.batch_info = {key: val for key, val in info.items() if not key.startswith("_")}
        self.reset_infos = _row_infos(info, np.arange(self.num_envs))
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, -1)

    def step_wait(self) -> VecEnvStepReturn:
        assert self._actions is not None, "step_async() first"
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        ended = np.flatnonzero(dones)
        if len(ended):  # before _step_info puts the ended rows' last step back in place
            reset = {key: val[ended] for key, val in info.items() if not key.startswith("final")}
            for j, i in enumerate(ended.tolist()):
                self._pending_reset[i] = (reset, j)
        step_info = self.batch_info = _step_info(info, dones)
        # Every step info has both SB3_INFO_KEYS; a literal per row is the fastest build.
        mse_ref, error_sq = step_info["mse_ref"].tolist(), step_info["error_sq"].tolist()
        infos: list[dict[str, Any]] = [
            {"mse_ref": m, "error_sq": e} for m, e in zip(mse_ref, error_sq, strict=True)
        ]
        if len(ended):
            final_obs = info["final_obs"]
            for i in ended.tolist():
                infos[i]["terminal_observation"] = final_obs[i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute ``attr_name`` of the sub-envs ``indices`` (see :mod:`obsgym.envs.vector`)."""
        return list(self._native.get_attr(attr_name, rows=self._get_indices(indices)))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Give the sub-envs ``indices`` the attribute ``value`` (the same value for each)."""
        rows = list(self._get_indices(indices))
        self._native.set_attr(attr_name, [value] * len(rows), rows=rows)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call method ``method_name`` of the sub-envs ``indices`` (the encoders run batched)."""
        rows = self._get_indices(indices)
        return self._native.call_rows(method_name, rows, *method_args, **method_kwargs)

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One frame per sub-env (``render_mode="rgb_array"``), as ``DummyVecEnv.get_images``."""
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        frames: Sequence[np.ndarray] | None = self.venv.render()  # type: ignore[assignment]
        assert frames is not None
        return list(frames)

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """False for every sub-env: the native env holds no ``gym.Wrapper``."""
        return [False] * len(list(self._get_indices(indices)))


def _row_infos(info: dict[str, Any], rows: NDArray[np.int64]) -> list[dict[str, Any]]:
    """Sub-envs ``rows``' parts of a batched (reset) info, as their single envs give them.

    The keys each row's ``_key`` mask marks; scalars as Python scalars, arrays as rows of
    a fresh array (one gather per key, not per row).
    """
    columns: list[tuple[str, NDArray[np.bool_], list[Any]]] = []
    for key, val in info.items():
        if key.startswith(("_", "final")):
            continue
        has = info["_" + key][rows]
        if has.any():
            picked = val[rows]
            columns.append((key, has, picked.tolist() if picked.ndim == 1 else list(picked)))
    if all(has.all() for _, has, _ in columns):
        keys = [key for key, _, _ in columns]
        return [dict(zip(keys, row, strict=True)) for row in zip(*(c for _, _, c in columns))]
    return [{key: column[j] for key, has, column in columns if has[j]} for j in range(len(rows))]


def _step_info(info: dict[str, Any], dones: NDArray[np.bool_]) -> dict[str, Any]:
    """The batched info of the step itself for every row (SAME_STEP info, masks dropped).

    Rows that ended report their new episode's reset info at the top level; their step,
    in ``final_info``, is put back in its place (in ``info``'s own arrays: read the reset
    info first).
    """
    out = {key: val for key, val in info.items() if not key.startswith(("_", "final"))}
    if not dones.any():
        return out
    rows = np.flatnonzero(dones)
    for key, val in info["final_info"].items():
        if key.startswith("_"):
            continue
        if key in out:
            out[key][rows] = val[rows]
        else:  # a key only steps have, and every row ended
            out[key] = val
    return out


def make_vec_env(
    env_id: str,
    n_envs: int = 1,
    seed: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    native: bool = True,
) -> VecEnv:
    """An SB3 ``VecEnv`` of an obsgym id: native (default) or SB3's ``DummyVecEnv``.

    Both give the same episodes for the same seed: sub-env ``i`` is seeded ``seed + i``.
    """
    if native:
        return NativeVecEnv(env_id, n_envs, seed=seed, env_kwargs=env_kwargs)
    # SB3 asks for render_mode="rgb_array" unless told otherwise: frames only when asked for.
    kwargs = {"render_mode": None, **(env_kwargs or {})}
    return sb3_make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=kwargs)
