"""The SB3 algorithms of ``obsgym train``: their classes and constructor arguments.

An algorithm is built from a hyperparameter entry alone (``config.yml`` when a run is
reloaded): :func:`algo_class` names the class, :func:`build_algo_kwargs` turns the entry's
plain values (``lin_<x>`` schedules, activation names, action-noise mappings,
``train_freq`` lists) into constructor arguments. Nothing here reads a folder or builds an env.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from sb3_contrib import RecurrentPPO
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.noise import NormalActionNoise

from train.config import ALGOS, TRAINER_KEYS
from train.errors import ConfigError

__all__ = ["LinearSchedule", "algo_class", "build_algo_kwargs", "schedule"]

_CLASSES: dict[str, Any] = {"ppo": PPO, "sac": SAC, "td3": TD3, "recurrent-ppo": RecurrentPPO}

_ACTIVATIONS = {
    "tanh": "Tanh",
    "relu": "ReLU",
    "elu": "ELU",
    "leaky_relu": "LeakyReLU",
    "gelu": "GELU",
    "silu": "SiLU",
}


def algo_class(algo: str) -> Any:
    """The SB3 / sb3-contrib class of an algorithm name (one of :data:`train.config.ALGOS`)."""
    if algo not in _CLASSES:
        raise ConfigError(f"algo must be one of {', '.join(ALGOS)}; got {algo!r}")
    return _CLASSES[algo]


class LinearSchedule:
    """``progress_remaining -> initial * progress_remaining`` (rl-zoo's ``lin_<x>``), picklable."""

    def __init__(self, initial: float) -> None:
        self.initial = float(initial)

    def __call__(self, progress_remaining: float) -> float:
        return self.initial * progress_remaining

    def __repr__(self) -> str:
        return f"lin_{self.initial:g}"


def schedule(name: str, value: Any) -> Any:
    """A hyperparameter that may be a schedule: ``lin_<x>`` -> :class:`LinearSchedule`.

    Numbers (and numeric strings) are returned as floats; ``name`` is used in the error.
    """
    if not isinstance(value, str):
        return value
    try:
        return LinearSchedule(float(value[4:])) if value.startswith("lin_") else float(value)
    except ValueError as err:
        raise ConfigError(f"{name} must be a number or lin_<number>; got {value!r}") from err


def build_algo_kwargs(algo: str, hyperparams: dict[str, Any], action_dim: int) -> dict[str, Any]:
    """Constructor keyword arguments of the algorithm from a hyperparameter entry.

    Converts ``policy_kwargs.activation_fn`` names to torch classes,
    ``lin_<x>`` learning rates / clip ranges to schedules, ``action_noise``
    mappings (or rl-zoo3's ``noise_type: normal`` and ``noise_std``) to SB3 action noise and
    ``train_freq`` lists to tuples.

    Parameters
    ----------
    algo : str
        Not used (the keys mean the same for every algorithm); names what they are for.
    hyperparams : dict
        A resolved entry; the trainer's own keys (:data:`train.config.TRAINER_KEYS`) are
        left out.
    action_dim : int
        Size of the action space (the action noise's dimension).
    """
    kwargs = {k: v for k, v in hyperparams.items() if k not in TRAINER_KEYS}
    for key in ("learning_rate", "clip_range", "clip_range_vf"):
        if key in kwargs:
            kwargs[key] = schedule(key, kwargs[key])
    policy_kwargs = dict(kwargs.get("policy_kwargs") or {})
    act = policy_kwargs.get("activation_fn")
    if isinstance(act, str):
        if act not in _ACTIVATIONS:
            raise ConfigError(
                f"policy_kwargs.activation_fn must be one of {', '.join(_ACTIVATIONS)}; got {act!r}"
            )
        policy_kwargs["activation_fn"] = getattr(torch.nn, _ACTIVATIONS[act])
    if policy_kwargs:
        kwargs["policy_kwargs"] = policy_kwargs
    noise = kwargs.get("action_noise")
    if "noise_type" in kwargs or "noise_std" in kwargs:  # rl-zoo3's spelling
        if noise is not None:
            raise ConfigError("give action_noise or noise_type/noise_std, not both")
        noise = {"type": kwargs.pop("noise_type", "normal"), "std": kwargs.pop("noise_std", 0.1)}
    if isinstance(noise, dict):
        if noise.get("type", "normal") != "normal":
            raise ConfigError(f"action_noise type must be 'normal'; got {noise.get('type')!r}")
        std = float(noise.get("std", 0.1))
        kwargs["action_noise"] = NormalActionNoise(np.zeros(action_dim), std * np.ones(action_dim))
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    return kwargs
