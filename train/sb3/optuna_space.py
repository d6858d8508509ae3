"""An Optuna search space for PPO on obsgym's ids (``obsgym sweep --search optuna``, rl-zoo3).

rl-zoo3's PPO sampler draws ``gamma`` in ``[0.97, 0.9999]`` and never ``log_std_init``;
neither fits obsgym: an estimate's effect on future errors is short-lived (the shipped
entries use ``gamma = 0.5``, 0 for Estimate ids, where the action never changes the
future) and SB3's default exploration (``log_std_init = 0``: gains the size of the whole
action box) learns nothing. This space:

===================  ==========================================  =====================
raw parameter         distribution                                hyperparameter
===================  ==========================================  =====================
``gamma``             uniform ``[0, 0.99]``                        ``gamma``
``gae_lambda``        uniform ``[0, 0.99]``                        ``gae_lambda``
``log_std_init``      uniform ``[-4, 0]``                          ``policy_kwargs``
``gain_scale``        log-uniform ``[1, 16]`` (Gain ids)           ``env_kwargs``
``learning_rate``     log-uniform ``[1e-5, 2e-3]``                 ``learning_rate``
``n_steps_pow``       int ``[5, 10]``                              ``n_steps = 2^pow``
``batch_size_pow``    int ``[5, 9]``                               ``min(2^pow, n_steps)``
``n_epochs``          one of 1, 5, 10, 20                          ``n_epochs``
``clip_range``        one of 0.1, 0.2, 0.3, 0.4                    ``clip_range``
``ent_coef``          log-uniform ``[1e-8, 1e-2]``                 ``ent_coef``
``max_grad_norm``     uniform ``[0.3, 2]``                         ``max_grad_norm``
``net_arch``          one of tiny, small, medium                   ``policy_kwargs``
===================  ==========================================  =====================

(``tiny`` = 64, ``small`` = 64-64, ``medium`` = 256-256, separate actor and critic.)

Three ways in:

- :func:`sample_ppo_params` ``(trial, env_id=None) -> dict``: an entry's keys in obsgym's
  form (``policy_kwargs``, ``env_kwargs``), merged into the shipped entry by ``obsgym
  sweep --search optuna`` (:func:`train.runs.config.resolve_run_config`'s ``hyperparams``).
- :func:`zoo_sample_ppo_params` and :func:`convert_ppo_params`, with the signatures of
  rl-zoo3's ``HYPERPARAMS_SAMPLER`` / ``HYPERPARAMS_CONVERTER``; :func:`register_with_zoo`
  puts them in place of zoo's PPO ones.
- ``python -m train.sb3.optuna_space <rl_zoo3.train arguments>`` registers them and runs
  rl-zoo3's training script, so ``-optimize`` searches this space::

      python -m train.sb3.optuna_space --algo ppo --env obsgym/LTIGain-v0 \\
          --gym-packages obsgym --conf-file train/hyperparams/ppo.yml \\
          -optimize --n-trials 20 -n 100000 --sampler tpe --pruner median

rl-zoo3's objective passes a sample to the algorithm only: under zoo fix the gain scale
with ``--env-kwargs gain_scale:4.0``.
"""

from __future__ import annotations

import sys
from typing import Any

import obsgym  # noqa: F401  (registers the ids, for rl-zoo3's train in this process)
from train.config import env_info

__all__ = [
    "NET_ARCHS",
    "convert_ppo_params",
    "main",
    "register_with_zoo",
    "sample_ppo_params",
    "suggest_ppo_params",
    "zoo_sample_ppo_params",
]

#: Policy and value networks of the ``net_arch`` choice (SB3's ``net_arch`` dicts).
NET_ARCHS: dict[str, dict[str, list[int]]] = {
    "tiny": {"pi": [64], "vf": [64]},
    "small": {"pi": [64, 64], "vf": [64, 64]},
    "medium": {"pi": [256, 256], "vf": [256, 256]},
}


def suggest_ppo_params(trial: Any, gain: bool = True) -> dict[str, Any]:
    """The raw parameters of the space from an ``optuna.Trial`` (``gain_scale`` if ``gain``)."""
    params: dict[str, Any] = {
        "gamma": trial.suggest_float("gamma", 0.0, 0.99),
        "gae_lambda": trial.suggest_float("gae_lambda", 0.0, 0.99),
        "log_std_init": trial.suggest_float("log_std_init", -4.0, 0.0),
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 2e-3, log=True),
        "n_steps_pow": trial.suggest_int("n_steps_pow", 5, 10),
        "batch_size_pow": trial.suggest_int("batch_size_pow", 5, 9),
        "n_epochs": trial.suggest_categorical("n_epochs", [1, 5, 10, 20]),
        "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3, 0.4]),
        "ent_coef": trial.suggest_float("ent_coef", 1e-8, 1e-2, log=True),
        "max_grad_norm": trial.suggest_float("max_grad_norm", 0.3, 2.0),
        "net_arch": trial.suggest_categorical("net_arch", list(NET_ARCHS)),
    }
    if gain:
        params["gain_scale"] = trial.suggest_float("gain_scale", 1.0, 16.0, log=True)
    return params


def convert_ppo_params(params: dict[str, Any]) -> dict[str, Any]:
    """Raw parameters -> hyperparameters (``policy_kwargs``, ``env_kwargs``; YAML-safe values).

    Examples
    --------
    >>> hp = convert_ppo_params({"gamma": 0.5, "gae_lambda": 0.9, "log_std_init": -2.0,
    ...     "learning_rate": 3e-4, "n_steps_pow": 8, "batch_size_pow": 9, "n_epochs": 10,
    ...     "clip_range": 0.2, "ent_coef": 1e-8, "max_grad_norm": 0.5, "net_arch": "small",
    ...     "gain_scale": 4.0})
    >>> hp["n_steps"], hp["batch_size"], hp["env_kwargs"]
    (256, 256, {'gain_scale': 4.0})
    >>> hp["policy_kwargs"]
    {'log_std_init': -2.0, 'net_arch': {'pi': [64, 64], 'vf': [64, 64]}}
    """
    n_steps = 2 ** int(params["n_steps_pow"])
    out: dict[str, Any] = {
        "gamma": float(params["gamma"]),
        "gae_lambda": float(params["gae_lambda"]),
        "learning_rate": float(params["learning_rate"]),
        "n_steps": n_steps,
        # A power of two no larger than n_steps: divides every rollout (n_steps * n_envs).
        "batch_size": min(2 ** int(params["batch_size_pow"]), n_steps),
        "n_epochs": int(params["n_epochs"]),
        "clip_range": float(params["clip_range"]),
        "ent_coef": float(params["ent_coef"]),
        "max_grad_norm": float(params["max_grad_norm"]),
        "policy_kwargs": {
            "log_std_init": float(params["log_std_init"]),
            "net_arch": {k: list(v) for k, v in NET_ARCHS[str(params["net_arch"])].items()},
        },
    }
    if "gain_scale" in params:
        out["env_kwargs"] = {"gain_scale": float(params["gain_scale"])}
    return out


def sample_ppo_params(trial: Any, env_id: str | None = None) -> dict[str, Any]:
    """A PPO hyperparameter sample for obsgym (``gain_scale`` unless ``env_id`` is an Estimate id).

    Parameters
    ----------
    trial : optuna.Trial
    env_id : str, optional
        The id the sample is for; an Estimate id has no gain scale.

    Returns
    -------
    dict
        Keys of a hyperparameter entry: PPO's arguments, ``policy_kwargs``
        (``log_std_init``, ``net_arch``) and, for Gain ids, ``env_kwargs.gain_scale``.
        Merge it into the entry (nested mappings key by key).
    """
    gain = env_id is None or env_info(env_id).kind == "gain"
    return convert_ppo_params(suggest_ppo_params(trial, gain=gain))


def zoo_sample_ppo_params(
    trial: Any, n_actions: int, n_envs: int, additional_args: dict[str, Any]
) -> dict[str, Any]:
    """rl-zoo3's sampler signature: the sample without ``env_kwargs`` (zoo gives it to PPO)."""
    return convert_ppo_params(suggest_ppo_params(trial, gain=False))


def register_with_zoo(algos: tuple[str, ...] = ("ppo",)) -> None:
    """Make rl-zoo3's ``-optimize`` (and ``--trial-id`` loading) use this space for ``algos``."""
    from rl_zoo3 import hyperparams_opt

    for algo in algos:
        hyperparams_opt.HYPERPARAMS_SAMPLER[algo] = zoo_sample_ppo_params
        hyperparams_opt.HYPERPARAMS_CONVERTER[algo] = _zoo_convert


def _zoo_convert(sampled_params: dict[str, Any]) -> dict[str, Any]:
    out = convert_ppo_params(sampled_params)
    out.pop("env_kwargs", None)
    return out


def main(argv: list[str] | None = None) -> None:
    """``python -m train.sb3.optuna_space ...``: rl-zoo3's ``train.py`` with this space."""
    from rl_zoo3.train import train

    register_with_zoo()
    sys.argv = [sys.argv[0], *(sys.argv[1:] if argv is None else argv)]
    train()


if __name__ == "__main__":
    main()
