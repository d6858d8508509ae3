"""rl-zoo-style hyperparameter entries of the SB3 algorithms: loading and valid ranges.

Hyperparameters live in ``train/hyperparams/<algo>.yml`` (``ppo_lstm.yml`` for ``recurrent-ppo``,
rl-zoo3's name), one entry per env id plus a ``default`` entry used for ids without their own
(rl-zoo semantics: an entry is complete, entries are not merged). An entry holds the algorithm's
constructor arguments plus these keys (:data:`train.config.TRAINER_KEYS`, every one a key rl-zoo3
reads), which the trainer consumes itself:

``n_envs``         parallel episodes of the training env (native vector env)
``n_timesteps``    training budget (``--timesteps`` overrides it)
``policy``         SB3 policy name (``MlpPolicy``, ``MlpLstmPolicy``)
``env_kwargs``     keyword arguments of the env (``--env-kwargs`` overrides them)
``normalize``      ``VecNormalize`` keyword arguments (or ``true``)
``env_wrapper``    Gymnasium wrappers, innermost first, each a dotted class name or a
                   one-key mapping ``{name: kwargs}``. ``obsgym train`` accepts obsgym's
                   own (:data:`train.sb3.gym_wrappers.GYM_WRAPPERS`) and runs their
                   native counterparts on its vector env
``vec_env_wrapper``  ``VecEnvWrapper`` classes (same forms), applied over the env's
                   wrappers in training and evaluation
``callback``       callbacks (same forms). The MSE evaluation callback,
                   ``train.sb3.zoo_callback.ZooMSEEvalCallback: {eval_freq, n_eval_episodes}``,
                   holds the evaluation settings (``eval_freq`` in total env steps; default
                   a tenth of the budget, at least 10k; 64 episodes); ``obsgym train``
                   builds its own MSE callback from them and instantiates the others

Names of classes resolve only from the allowlist of :mod:`train.names`.
``policy_kwargs.activation_fn`` is a name (``tanh``, ``relu``, ...); ``learning_rate: lin_3e-4`` is
a linear schedule from 3e-4 to 0 (rl-zoo); ``noise_type: normal`` with ``noise_std: 0.1`` (rl-zoo3's
keys) or ``action_noise: {type: normal, std: 0.1}`` gives SAC/TD3 Gaussian action noise.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

from train.assignments import numbers
from train.config import ALGOS, N_EVAL_EPISODES, hyperparams_path
from train.errors import ConfigError
from train.names import MSE_CALLBACK, zoo_entries

__all__ = ["as_integer", "eval_settings", "load_hyperparams", "validate_hyperparams"]

#: Integer hyperparameters and their smallest valid value (SB3 asserts or misbehaves below).
_MIN_INT = {"n_envs": 1, "n_steps": 1, "n_epochs": 1, "buffer_size": 1, "learning_starts": 0}
#: Positive numbers (a float or ``lin_<float>`` schedule where SB3 takes one).
_POSITIVE = ("learning_rate", "clip_range", "clip_range_vf", "max_grad_norm", "vf_coef")
#: Numbers in [0, 1].
_UNIT = ("gamma", "gae_lambda", "tau")


def eval_settings(hyperparams: dict[str, Any]) -> tuple[int | None, int]:
    """``(eval_freq, n_eval_episodes)`` of an entry: its MSE callback's (or the defaults).

    ``eval_freq`` is in total env steps (None: the trainer's default; <= 0: no periodic evaluation,
    the final one only).
    """
    freq: Any = None
    episodes: Any = N_EVAL_EPISODES
    for name, kwargs in zoo_entries(hyperparams.get("callback"), "callback"):
        if name == MSE_CALLBACK:
            # log_path is zoo's (obsgym train writes into its run folder).
            unknown = set(kwargs) - {"eval_freq", "n_eval_episodes", "seed", "log_path", "verbose"}
            if unknown:
                raise ConfigError(
                    f"{MSE_CALLBACK} takes eval_freq, n_eval_episodes, seed, log_path and "
                    f"verbose; got {sorted(unknown)}"
                )
            freq = kwargs.get("eval_freq", freq)
            episodes = kwargs.get("n_eval_episodes", episodes)
    try:
        if isinstance(freq, bool) or isinstance(episodes, bool):
            raise TypeError
        freq_out = None if freq is None else int(freq)
        episodes_out = int(episodes)
    except (TypeError, ValueError):
        raise ConfigError(
            f"eval_freq and n_eval_episodes must be integers; got {freq!r} and {episodes!r}"
        ) from None
    if episodes_out < 2:  # a confidence interval needs two
        raise ConfigError(f"n_eval_episodes must be >= 2; got {episodes!r}")
    return freq_out, episodes_out


def load_hyperparams(
    algo: str, env_id: str, path: Path | None = None
) -> tuple[dict[str, Any], str]:
    """The hyperparameter entry of ``env_id`` (or ``default``) and the key it came from.

    Raises
    ------
    ConfigError
        Unknown algorithm, missing file, or a file without the id and without ``default``.
    """
    if algo not in ALGOS:
        raise ConfigError(f"algo must be one of {', '.join(ALGOS)}; got {algo!r}")
    file = path or hyperparams_path(algo)
    if not file.is_file():
        raise ConfigError(f"hyperparameter file {file} does not exist")
    try:
        table = yaml.safe_load(file.read_bytes().decode("utf-8")) or {}
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"hyperparameter file {file} must be UTF-8 text; byte {err.start} is not ({err.reason})"
        ) from None
    except yaml.YAMLError as err:
        where = getattr(err, "problem_mark", None)
        at = f" at line {where.line + 1}, column {where.column + 1}" if where is not None else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ConfigError(f"hyperparameter file {file} must be valid YAML; {problem}{at}") from None
    if not isinstance(table, dict):
        raise ConfigError(f"{file} must hold a mapping of env id -> hyperparameters")
    key = env_id if env_id in table else "default"
    if key not in table:
        raise ConfigError(f"{file} has neither an entry {env_id!r} nor a 'default' entry")
    entry = table[key] or {}
    if not isinstance(entry, dict):
        raise ConfigError(f"{file}: entry {key!r} must be a mapping; got {entry!r}")
    return numbers(copy.deepcopy(entry)), key


def _number(name: str, value: Any) -> float:
    text = value[4:] if isinstance(value, str) and value.startswith("lin_") else value
    if isinstance(text, bool):
        raise ConfigError(f"{name} must be a number; got {value!r}")
    try:
        return float(text)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number or lin_<number>; got {value!r}") from None


def as_integer(name: str, value: Any) -> int:
    """``value`` as an int; integral floats such as ``1e4`` are accepted."""
    try:
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise ValueError
        f = float(value)
        if not f.is_integer():
            raise ValueError
    except ValueError:
        raise ConfigError(f"{name} must be an integer; got {value!r}") from None
    return int(f)


def validate_hyperparams(algo: str, hp: dict[str, Any]) -> None:
    """Refuse out-of-range hyperparameters before anything is built (``ConfigError``).

    Checks the counts (``n_envs``, ``n_steps``, ``batch_size``, ``n_epochs``, ``buffer_size``,
    ``learning_starts``), positive rates and clip ranges and discount factors in [0, 1]. SB3 checks
    the rest when the model is built, still before any run folder exists.
    """
    on_policy = algo in ("ppo", "recurrent-ppo")
    low_batch = 2 if on_policy else 1  # PPO normalises advantages per batch
    for name, low in {**_MIN_INT, "batch_size": low_batch}.items():
        if name in hp and as_integer(name, hp[name]) < low:
            where = f" for {algo}" if name == "batch_size" else ""
            raise ConfigError(f"{name} must be >= {low}{where}; got {hp[name]!r}")
    for name in _POSITIVE:
        if name in hp and hp[name] is not None and _number(name, hp[name]) <= 0:
            raise ConfigError(f"{name} must be > 0; got {hp[name]!r}")
    for name in _UNIT:
        if name in hp and not 0.0 <= _number(name, hp[name]) <= 1.0:
            raise ConfigError(f"{name} must be in [0, 1]; got {hp[name]!r}")
    ent = hp.get("ent_coef")
    if isinstance(ent, (int, float)) and not isinstance(ent, bool) and ent < 0:
        raise ConfigError(f"ent_coef must be >= 0; got {ent!r}")
    if on_policy and "n_steps" in hp:
        n = as_integer("n_steps", hp["n_steps"]) * as_integer("n_envs", hp.get("n_envs", 1))
        if n < 2:
            raise ConfigError(f"n_steps * n_envs must be >= 2 for {algo}; got {n}")
