"""What the golden-episode test records: env episodes, vector steps, baseline estimates.

Every entry is keyed ``"<id>|<part>|<name>"``. The recording only uses the public
surface: ``gym.make``, ``gym.make_vec``, ``obsgym.datasets.episodes`` and the
estimators the ids' scenarios list.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from obsgym import datasets, reference
from obsgym.registration import ENV_SPECS

SEED = 7
VECTOR_ENVS = 3
VECTOR_STEPS = 12
DATASET_SEED = 1234
DATASET_EPISODES = 4


def _actions(space: gym.spaces.Box, n: int, seed: int) -> np.ndarray:
    """A fixed action sequence: small Gaussian actions clipped to the box."""
    rng = np.random.default_rng(seed)
    a = 0.3 * rng.standard_normal((n, *space.shape))
    return np.clip(a, space.low, space.high).astype(space.dtype)


def _numeric(value: Any) -> np.ndarray | None:
    arr = np.asarray(value)
    if arr.dtype.kind in "biuf":
        return arr
    return None


def _stack(frames: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    keys = sorted({k for f in frames for k in f})
    out: dict[str, np.ndarray] = {}
    for key in keys:
        values = [_numeric(f.get(key)) for f in frames]
        if any(v is None for v in values):
            continue
        shapes = {v.shape for v in values}  # type: ignore[union-attr]
        if len(shapes) == 1:
            out[key] = np.stack(values)  # type: ignore[arg-type]
    return out


def record_episode(env_id: str) -> dict[str, np.ndarray]:
    """One whole episode of ``gym.make(env_id)`` seeded :data:`SEED`."""
    env = gym.make(env_id)
    obs, info = env.reset(seed=SEED)
    horizon = env.spec.max_episode_steps if env.spec is not None else 200
    actions = _actions(env.action_space, int(horizon), SEED)
    observations, rewards, flags, infos = [obs], [], [], [info]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        observations.append(obs)
        rewards.append(reward)
        flags.append((terminated, truncated))
        infos.append(info)
        if terminated or truncated:
            break
    env.close()
    out = {
        "obs": np.stack(observations),
        "reward": np.asarray(rewards, dtype=np.float64),
        "flags": np.asarray(flags, dtype=bool),
    }
    out.update({f"info.{k}": v for k, v in _stack(infos).items()})
    return out


def record_vector(env_id: str) -> dict[str, np.ndarray]:
    """:data:`VECTOR_STEPS` steps of the native vector env of ``env_id``."""
    venv = gym.make_vec(env_id, num_envs=VECTOR_ENVS, vectorization_mode="vector_entry_point")
    obs, info = venv.reset(seed=SEED)
    actions = _actions(venv.action_space, VECTOR_STEPS, SEED + 1)
    observations, rewards, flags = [obs], [], []
    frames = [info]
    for a in actions:
        obs, reward, terminated, truncated, info = venv.step(a)
        observations.append(obs)
        rewards.append(reward)
        flags.append(np.stack([terminated, truncated], axis=-1))
        frames.append(info)
    venv.close()
    out = {
        "obs": np.stack(observations),
        "reward": np.stack(rewards),
        "flags": np.stack(flags).astype(bool),
    }
    out.update({f"info.{k}": v for k, v in _stack(frames).items() if not k.startswith("_")})
    return out


def record_baselines(env_id: str) -> dict[str, np.ndarray]:
    """Every implementable baseline's ``x_hat[k|k]`` on four dataset episodes."""
    source = datasets.EpisodeSource(env_id)
    data = source.episodes(DATASET_SEED + np.arange(DATASET_EPISODES))
    out = {"x": np.asarray(data.x), "y": np.asarray(data.y), "mask": np.asarray(data.mask)}
    for name, spec in sorted(reference.available_estimators(source.scenario).items()):
        if not spec.implementable:
            continue
        runner = spec.build()
        out[f"x_hat.{name}"] = np.asarray(runner.filter(data.y, data.u, data.mask))
    return out


def record_all() -> dict[str, np.ndarray]:
    """Every part for every registered id, keyed ``"<id>|<part>|<name>"``."""
    arrays: dict[str, np.ndarray] = {}
    for env_id in sorted(spec.id for spec in ENV_SPECS):
        for part, fn in (
            ("episode", record_episode),
            ("vector", record_vector),
            ("baselines", record_baselines),
        ):
            for name, value in fn(env_id).items():
                arrays[f"{env_id}|{part}|{name}"] = value
    return arrays


def platform_fingerprint() -> str:
    """What the bits of a float result depend on besides the code: CPU kernel, libraries."""
    import platform

    import scipy
    from threadpoolctl import threadpool_info

    blas = sorted(
        f"{i.get('internal_api')}-{i.get('version')}-{i.get('architecture')}"
        for i in threadpool_info()
        if i.get("user_api") == "blas"
    )
    return "|".join(
        [platform.machine(), f"numpy-{np.__version__}", f"scipy-{scipy.__version__}", *blas]
    )
