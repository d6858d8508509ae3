"""Constants of training runs, and env ids: resolution, kinds, keyword arguments.

The other modules of this layer, one job each: :mod:`train.entries` (the hyperparameter entries of
the SB3 algorithms: loading, ranges), :mod:`train.names` (the allowlist of importable names, the
closest names of a typo), :mod:`train.assignments` (``KEY=VALUE`` overrides) and :mod:`train.io`
(files).
"""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path
from typing import Any

import gymnasium as gym

import obsgym
from obsgym.envs import SCENARIO_KWARGS
from obsgym.registration import ENV_SPECS, EnvInfo
from train.errors import ConfigError, UnknownEnvError
from train.names import closest

__all__ = [
    "ALGOS", "DEFAULT_POLICY", "HYPERPARAMS_DIR", "N_EVAL_EPISODES", "REPORT_SEED", "TRAINER_KEYS",
    "VALIDATION_SEED", "ZOO_ALGOS", "check_env_kwargs", "env_info", "env_kwarg_names",
    "hyperparams_path", "paired_estimate_id", "resolve_env_id",
]  # fmt: skip

#: First seed of evaluation and report episodes (episode ``i`` is seeded ``REPORT_SEED + i``).
REPORT_SEED = 10_000

#: First seed of the evaluation callback's episodes (training uses ``seed .. seed + n_envs - 1``,
#: reports start at :data:`REPORT_SEED`).
VALIDATION_SEED = 5_000

#: Algorithm names of the command line.
ALGOS = ("ppo", "sac", "td3", "recurrent-ppo")

#: rl-zoo3's algorithm names where they differ from obsgym's (its run folders and files).
ZOO_ALGOS = {"recurrent-ppo": "ppo_lstm"}

#: The SB3 policy of each algorithm when the entry names none.
DEFAULT_POLICY = {
    "ppo": "MlpPolicy", "sac": "MlpPolicy", "td3": "MlpPolicy", "recurrent-ppo": "MlpLstmPolicy"
}

#: Keys of a hyperparameter entry that the trainer consumes (not passed to the algorithm;
#: :mod:`train.entries`).
TRAINER_KEYS = (
    "n_envs", "n_timesteps", "policy", "env_kwargs", "normalize", "env_wrapper",
    "vec_env_wrapper", "callback",
)  # fmt: skip

#: Default number of evaluation episodes of the MSE callback.
N_EVAL_EPISODES = 64

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"


def hyperparams_path(algo: str) -> Path:
    """The shipped hyperparameter file of ``algo``, named as rl-zoo3 names it (``ppo_lstm.yml``)."""
    return HYPERPARAMS_DIR / f"{ZOO_ALGOS.get(algo, algo)}.yml"


def resolve_env_id(name: str) -> str:
    """The registered obsgym id for ``name`` (the ``obsgym/`` namespace may be left out).

    Raises
    ------
    UnknownEnvError
        With the closest registered ids (difflib) in the message.

    Examples
    --------
    >>> resolve_env_id("LTIGain-v0")
    'obsgym/LTIGain-v0'
    >>> resolve_env_id("obsgym/LTIGian-v0")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    train.errors.UnknownEnvError: unknown env id 'obsgym/LTIGian-v0'; closest matches: ...
    """
    ids = obsgym.env_ids()
    if name in ids:
        return name
    if f"obsgym/{name}" in ids:
        return f"obsgym/{name}"
    folded = {i.lower(): i for i in ids}
    folded.update({i.split("/", 1)[1].lower(): i for i in ids})
    if name.lower() in folded:  # names are matched case-insensitively
        return folded[name.lower()]
    matches = closest(name, ids, strip="obsgym/") or closest(name, ids, strip="obsgym/", cutoff=0.0)
    raise UnknownEnvError(
        f"unknown env id {name!r}; closest matches: {', '.join(matches)} "
        f"(`obsgym list` shows every id)"
    )


def env_info(env_id: str) -> EnvInfo:
    """The :class:`~obsgym.registration.EnvInfo` of a registered id."""
    env_id = resolve_env_id(env_id)
    return next(spec for spec in ENV_SPECS if spec.id == env_id)


def paired_estimate_id(env_id: str) -> str:
    """The Estimate id with the scenario and defaults of ``env_id`` (itself for an Estimate id).

    Its episodes are the Gain id's episodes for the same seeds: the scenario draws them at reset and
    the estimator's outputs never change the plant.
    """
    info = env_info(env_id)
    if info.kind == "estimate":
        return info.id
    for spec in ENV_SPECS:
        if spec.kind == "estimate" and spec.scenario == info.scenario:
            return spec.id
    raise ConfigError(f"{env_id} has no Estimate id with scenario {info.scenario!r}")


def env_kwarg_names(env_id: str) -> list[str]:
    """The keyword arguments the env of ``env_id`` accepts (from its class signatures).

    Every named parameter of the env class's ``__init__`` methods up to Gymnasium's, and the
    keyword-only ones of its core class's (``core_class``).
    """
    spec = gym.spec(resolve_env_id(env_id))
    cls = spec.entry_point
    if isinstance(cls, str):
        module, _, attr = cls.partition(":")
        cls = getattr(importlib.import_module(module), attr)
    names: set[str] = set(spec.kwargs) | set(SCENARIO_KWARGS)
    for klass in getattr(cls, "__mro__", ()):
        init = klass.__dict__.get("__init__")
        if init is None or klass is object:
            continue
        for p in inspect.signature(init).parameters.values():
            if p.name != "self" and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
                names.add(p.name)
        if klass.__module__.startswith("gymnasium"):
            break
    for klass in getattr(getattr(cls, "core_class", None), "__mro__", ()):
        init = klass.__dict__.get("__init__")
        if init is not None and klass is not object:
            params = inspect.signature(init).parameters.values()
            names.update(p.name for p in params if p.kind == p.KEYWORD_ONLY)
    return sorted(names - {"num_envs", "render_mode"})


def check_env_kwargs(env_id: str, env_kwargs: dict[str, Any]) -> None:
    """``ConfigError`` naming the env and its valid keywords for an unknown one (``histroy=8``)."""
    valid = env_kwarg_names(env_id)
    for key in env_kwargs:
        if key not in valid:
            near = closest(key, valid)
            hint = f" (closest: {', '.join(near)})" if near else ""
            raise ConfigError(
                f"env_kwargs of {resolve_env_id(env_id)} must be among {', '.join(valid)}; "
                f"got {key!r}{hint}"
            )
