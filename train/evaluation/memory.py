"""How much memory a number of report episodes needs, checked before anything is allocated.

``obsgym evaluate`` and ``obsgym report`` hold every episode of an id at once (the
native vector env simulates them as one batch, and the rollout records them). The
bytes of one episode are measured on a one-episode env of the id (its episode and
reference arrays); the records of the rollout hold about as much again, so a request
needs at least twice that per episode. :func:`check_episode_memory` refuses a
request that does not fit in the memory the machine has available.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from obsgym import InsufficientMemoryError
from train.sb3.vec_env import NativeVecEnv

__all__ = ["available_memory", "check_episode_memory", "episode_bytes"]

#: The rollout's records of an episode hold about as much as the episode itself.
RECORD_FACTOR = 2


def episode_bytes(env_id: str) -> int:
    """Bytes of one episode of ``env_id``: its episode arrays and its reference arrays."""
    venv = NativeVecEnv(env_id, n_envs=1, seed=0)
    try:
        venv.reset()
        core = venv.venv.unwrapped.core  # type: ignore[attr-defined]
        total = 0
        for part in (core.ep, core.refs):
            dc = dataclasses.is_dataclass(part)
            names = [f.name for f in dataclasses.fields(part)] if dc else list(vars(part))
            values = [getattr(part, name) for name in names]
            total += sum(v.nbytes for v in values if isinstance(v, np.ndarray))
        return int(total)
    finally:
        venv.close()


def available_memory() -> int | None:
    """Bytes the machine has available (``MemAvailable`` of ``/proc/meminfo``), else None."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def _size(n: float) -> str:
    units = ["B", "KiB", "MiB", "GiB", "TiB", "PiB"]
    while n >= 1024 and len(units) > 1:
        n /= 1024
        units.pop(0)
    return f"{n:.1f} {units[0]}"


def check_episode_memory(env_id: str, n_episodes: int, flag: str = "--episodes") -> None:
    """Refuse ``n_episodes`` episodes of ``env_id`` if they do not fit in the available memory.

    Raises
    ------
    InsufficientMemoryError
        ``--episodes must fit in memory: 1000000000 episodes of obsgym/LTIGain-v0 need at
        least 29.8 TiB (32.0 KiB each); 5.1 GiB available``.
    """
    free = available_memory()
    if free is None:
        return
    per = RECORD_FACTOR * episode_bytes(env_id)
    need = per * n_episodes
    if need > free:
        raise InsufficientMemoryError(
            f"{flag} must fit in memory: {n_episodes} episodes of {env_id} need at least "
            f"{_size(need)} ({_size(per)} each); {_size(free)} available"
        )
