"""Hyperparameters of the supervised estimators: shipped YAML, defaults and validation.

``train/hyperparams/kalmannet.yml`` and ``gru.yml`` hold one entry per env id plus ``default``
(rl-zoo semantics, as for the SB3 algorithms: an entry is complete, the keys it leaves out take
the values of :data:`DEFAULTS`).

Training keys (both algorithms):

``n_timesteps``       budget in **training sequence steps**: every episode step that goes
                      through a forward and backward pass counts once (a batch of ``B`` episodes
                      of ``T`` steps is ``B * T``); ``--timesteps`` overrides it
``learning_rate``     Adam's step size
``lr_schedule``       ``constant``, or ``cosine``: annealed to 0 over ``n_timesteps``
``weight_decay``      Adam's L2 penalty
``batch_size``        episodes per gradient step (per chunk with truncated BPTT)
``tbptt``             truncated backpropagation through time: chunk length in steps
                      (the state is carried over, detached); 0 = full BPTT
``n_train_episodes``  episodes per epoch
``fresh_data``        draw new episodes every epoch (true) or reuse the first epoch's
``grad_clip``         clip the gradient's global norm (0 = no clipping)
``eval_freq``         validation every this many sequence steps
``n_eval_episodes``   validation episodes (seeds from ``VALIDATION_SEED``)
``patience``          stop after this many validations without improvement (0 = never)
``env_kwargs``        keyword arguments of the env (they may change the scenario)

Architecture keys: ``in_mult``, ``out_mult``, ``hidden_mult`` (kalmannet, see
:class:`train.supervised.models.KalmanNet`); ``hidden_size``, ``num_layers`` (gru); ``squash``
(both: ``asinh`` of the scaled inputs, for ids with outliers).
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import yaml

from train.assignments import merge, numbers
from train.config import HYPERPARAMS_DIR
from train.errors import ConfigError

__all__ = [
    "DEFAULTS", "MAX_SIZES", "SUPERVISED_ALGOS", "check_hyperparams", "load_entry",
    "resolve_device", "supervised_hyperparams_path",
]  # fmt: skip

SUPERVISED_ALGOS = ("kalmannet", "gru")

_COMMON: dict[str, Any] = {
    "n_timesteps": 2_000_000,
    "learning_rate": 1e-3,
    "lr_schedule": "constant",
    "weight_decay": 0.0,
    "batch_size": 32,
    "tbptt": 0,
    "n_train_episodes": 1024,
    "fresh_data": True,
    "grad_clip": 1.0,
    "eval_freq": 100_000,
    "n_eval_episodes": 256,
    "patience": 10,
    "env_kwargs": {},
}

#: Every key of each algorithm with its default.
DEFAULTS: dict[str, dict[str, Any]] = {
    "kalmannet": {**_COMMON, "in_mult": 5, "out_mult": 40, "hidden_mult": 1, "squash": False},
    "gru": {**_COMMON, "hidden_size": 64, "num_layers": 1, "squash": False},
}

_POSITIVE_INT = (
    "n_timesteps", "batch_size", "n_train_episodes", "eval_freq", "n_eval_episodes",
    "in_mult", "out_mult", "hidden_mult", "hidden_size", "num_layers",
)  # fmt: skip
_NONNEGATIVE_INT = ("tbptt", "patience")
#: Largest architecture sizes (a wider model is refused, not allocated).
MAX_SIZES = dict(hidden_size=4096, num_layers=16, in_mult=256, out_mult=256, hidden_mult=64)
_POSITIVE_FLOAT = ("learning_rate",)
_NONNEGATIVE_FLOAT = ("weight_decay", "grad_clip")


def check_hyperparams(algo: str, hyperparams: dict[str, Any]) -> dict[str, Any]:
    """The complete, validated entry: defaults filled in, types and ranges checked.

    Raises
    ------
    ConfigError
        ``"<key> must <expectation>; got <value>"`` for the first bad key, or the unknown keys
        with the known ones.
    """
    if algo not in DEFAULTS:
        raise ConfigError(f"algo must be one of {', '.join(DEFAULTS)}; got {algo!r}")
    known = DEFAULTS[algo]
    unknown = sorted(set(hyperparams) - set(known))
    if unknown:
        raise ConfigError(
            f"hyperparameters of {algo} must be among {', '.join(known)}; got unknown "
            f"{', '.join(unknown)}"
        )
    hp = merge(known, hyperparams)
    for key in _POSITIVE_INT + _NONNEGATIVE_INT:
        if key not in hp:
            continue
        val = hp[key]
        if isinstance(val, float) and val.is_integer():
            val = int(val)
        minimum = 1 if key in _POSITIVE_INT else 0
        if isinstance(val, bool) or not isinstance(val, int) or val < minimum:
            what = "a positive integer" if minimum else "a non-negative integer"
            raise ConfigError(f"{key} must be {what}; got {hp[key]!r}")
        if key in MAX_SIZES and val > MAX_SIZES[key]:
            raise ConfigError(f"{key} must be at most {MAX_SIZES[key]}; got {hp[key]!r}")
        hp[key] = val
    for key in _POSITIVE_FLOAT + _NONNEGATIVE_FLOAT:
        val = hp[key]
        ok = isinstance(val, (int, float)) and not isinstance(val, bool) and math.isfinite(val)
        positive = key in _POSITIVE_FLOAT
        if not ok or (val <= 0 if positive else val < 0):
            what = "a positive finite number" if positive else "a non-negative finite number"
            raise ConfigError(f"{key} must be {what}; got {val!r}")
        hp[key] = float(val)
    if hp["lr_schedule"] not in ("constant", "cosine"):
        raise ConfigError(f"lr_schedule must be 'constant' or 'cosine'; got {hp['lr_schedule']!r}")
    for key in ("fresh_data", "squash"):
        if not isinstance(hp[key], bool):
            raise ConfigError(f"{key} must be true or false; got {hp[key]!r}")
    if not isinstance(hp["env_kwargs"], dict):
        raise ConfigError(f"env_kwargs must be a mapping; got {hp['env_kwargs']!r}")
    return hp


def supervised_hyperparams_path(algo: str) -> Path:
    """The shipped hyperparameter file of a supervised algorithm (``gru.yml``)."""
    return HYPERPARAMS_DIR / f"{algo}.yml"


def load_entry(algo: str, env_id: str, path: Path | None) -> tuple[dict[str, Any], str]:
    """The entry of ``env_id`` (or ``default``) in ``path`` (or the shipped file), and its key."""
    file = path or supervised_hyperparams_path(algo)
    if not file.is_file():
        raise ConfigError(f"hyperparameter file {file} does not exist")
    try:
        table = yaml.safe_load(file.read_bytes().decode("utf-8")) or {}
    except (UnicodeDecodeError, yaml.YAMLError) as err:
        reason = str(err).strip().splitlines()[0]
        raise ConfigError(f"hyperparameter file {file} must be UTF-8 YAML; {reason}") from None
    if not isinstance(table, dict):
        raise ConfigError(f"{file} must hold a mapping of env id -> hyperparameters")
    key = env_id if env_id in table else "default"
    entry = table.get(key) or {}
    if not isinstance(entry, dict):
        raise ConfigError(f"{file}: entry {key!r} must be a mapping; got {entry!r}")
    return numbers(copy.deepcopy(entry)), key


def resolve_device(device: str) -> str:
    """``"cpu"`` or ``"cuda"`` from ``"auto"``, ``"cpu"`` or ``"cuda"``.

    Raises
    ------
    ConfigError
        For ``"cuda"`` when torch sees no GPU, or an unknown name.
    """
    import torch

    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cpu":
        return "cpu"
    if device == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(
                "device must be a GPU torch can see for --device cuda; got none "
                "(torch.cuda.is_available() is False): use --device auto or cpu"
            )
        return "cuda"
    raise ConfigError(f"device must be 'auto', 'cpu' or 'cuda'; got {device!r}")
