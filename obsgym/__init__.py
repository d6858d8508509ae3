"""obsgym: Gymnasium environments and analytic baselines for learned state estimators.

Importing the package registers the ``obsgym/...`` ids (idempotent):

>>> import gymnasium as gym
>>> import obsgym
>>> "obsgym/LTIGain-v0" in gym.registry
True

Registering builds nothing: the ids' entry points are strings, so the envs, the
scenarios and their designs load on the first ``gym.make``.
"""

from typing import TYPE_CHECKING

from baselines.errors import (
    DimensionError,
    InfeasibleDesignError,
    NotDetectableError,
    NotObservableError,
    ObsGymError,
    UnknownNameError,
)
from obsgym.registration import ENV_SPECS, env_ids, register_envs

__version__ = "0.1.0"

__all__ = [
    "ENV_SPECS",
    "DimensionError",
    "InfeasibleDesignError",
    "InsufficientMemoryError",
    "NotDetectableError",
    "NotObservableError",
    "ObsGymError",
    "UnknownNameError",
    "env_ids",
    "register_envs",
]

register_envs()


def __getattr__(name: str) -> object:
    """:class:`InsufficientMemoryError` on first use (it lives with the envs, which load lazily)."""
    if name == "InsufficientMemoryError":
        from obsgym.envs._memory import InsufficientMemoryError

        return InsufficientMemoryError
    raise AttributeError(f"module 'obsgym' has no attribute {name!r}")


if TYPE_CHECKING:
    from obsgym.envs._memory import InsufficientMemoryError
