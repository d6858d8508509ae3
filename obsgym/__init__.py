"""obsgym: Gymnasium environments and analytic baselines for learned state estimators.

Importing the package registers the ``obsgym/...`` ids (idempotent):

>>> import gymnasium as gym
>>> import obsgym
>>> "obsgym/LTIGain-v0" in gym.registry
True
"""

from baselines.errors import (
    DimensionError,
    InfeasibleDesignError,
    NotDetectableError,
    NotObservableError,
    ObsGymError,
    UnknownNameError,
)
from obsgym.envs._memory import InsufficientMemoryError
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
