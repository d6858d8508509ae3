"""The Optuna search space of ``obsgym sweep --search optuna`` (define-by-run).

For PPO the space is helper zoo's ``train.sb3.optuna_space.sample_ppo_params(trial, env_id)`` when
that module is installed (it samples the gain scale of Gain ids too); until then, and for the other
algorithms, the samplers below.

rl-zoo's ``--optimize`` samples the algorithm's main hyperparameters with Optuna; these spaces
follow its ``hyperparams_opt.py`` ranges, narrowed to what matters on obsgym's ids (the exploration
scale ``log_std_init`` and the discount ``gamma``: see the comments of
``train/hyperparams/ppo.yml``). Each function takes an ``optuna.Trial``, samples with
``trial.suggest_*`` and returns the override set (nested like ``--hyperparams``), which Ray Tune's
``OptunaSearch`` passes to the trial as constants under ``sampled``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from train.errors import ConfigError

__all__ = [
    "SEARCH_SPACES", "SearchSpace", "sample_off_policy_params", "sample_ppo_params",
    "sample_supervised_params",
]  # fmt: skip


def sample_ppo_params(trial: Any) -> dict[str, Any]:
    """PPO and RecurrentPPO: learning rate, discount, GAE, epochs, rollout length, exploration."""
    n_steps = trial.suggest_categorical("n_steps", [128, 256, 512, 1024])
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 3e-3, log=True),
        "gamma": trial.suggest_categorical("gamma", [0.0, 0.5, 0.9, 0.99]),
        "gae_lambda": trial.suggest_categorical("gae_lambda", [0.0, 0.5, 0.9, 0.95]),
        "n_epochs": trial.suggest_categorical("n_epochs", [5, 10, 20]),
        "n_steps": n_steps,
        "batch_size": trial.suggest_categorical("batch_size", [64, 128, 256]),
        "policy_kwargs": {"log_std_init": trial.suggest_float("log_std_init", -4.0, -0.5)},
    }


def sample_off_policy_params(trial: Any) -> dict[str, Any]:
    """SAC and TD3: learning rate, discount, batch size, soft update rate."""
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 3e-3, log=True),
        "gamma": trial.suggest_categorical("gamma", [0.0, 0.5, 0.9, 0.99]),
        "batch_size": trial.suggest_categorical("batch_size", [64, 128, 256, 512]),
        "tau": trial.suggest_categorical("tau", [0.005, 0.01, 0.02, 0.05]),
    }


def sample_supervised_params(trial: Any) -> dict[str, Any]:
    """KalmanNet and the GRU estimator: Adam's step size and L2 penalty, batch, clipping."""
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 1e-2, log=True),
        "weight_decay": trial.suggest_categorical("weight_decay", [0.0, 1e-6, 1e-4]),
        "batch_size": trial.suggest_categorical("batch_size", [16, 32, 64]),
        "grad_clip": trial.suggest_categorical("grad_clip", [0.5, 1.0, 10.0]),
    }


#: Sampler of each algorithm.
SEARCH_SPACES: dict[str, Callable[[Any], dict[str, Any]]] = {
    "ppo": sample_ppo_params,
    "recurrent-ppo": sample_ppo_params,
    "sac": sample_off_policy_params,
    "td3": sample_off_policy_params,
    "kalmannet": sample_supervised_params,
    "gru": sample_supervised_params,
}


class SearchSpace:
    """The define-by-run space of ``OptunaSearch``: ``constants`` plus ``sampled``.

    A class, not a closure, because Tune pickles its searcher with the experiment state.

    Parameters
    ----------
    algo : str
        A key of :data:`SEARCH_SPACES`.
    constants : dict
        Returned as they are with every sample (the trial's fixed part).
    """

    def __init__(self, algo: str, constants: dict[str, Any]) -> None:
        if algo not in SEARCH_SPACES:
            raise ConfigError(
                f"algo must be one of {', '.join(SEARCH_SPACES)} to search; got {algo!r}"
            )
        self.algo, self.constants = algo, dict(constants)
        # looked up once, here: Tune warns when one sample takes more than a second
        self._zoo = _zoo_ppo_sampler() if algo == "ppo" else None

    def __call__(self, trial: Any) -> dict[str, Any]:
        if self._zoo is not None:
            sampled = self._zoo(trial, (self.constants.get("trial") or {}).get("env_id"))
        else:
            sampled = SEARCH_SPACES[self.algo](trial)
        return {**self.constants, "sampled": sampled}


def _zoo_ppo_sampler() -> Callable[[Any, str | None], dict[str, Any]] | None:
    """``train.sb3.optuna_space.sample_ppo_params`` if that module exists, else None."""
    try:
        from train.sb3.optuna_space import sample_ppo_params as zoo  # type: ignore[import-not-found]
    except ImportError:
        return None
    return zoo  # type: ignore[no-any-return]
