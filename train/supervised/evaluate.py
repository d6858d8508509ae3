"""Scoring a supervised run like any estimator: :class:`LearnedPolicy` through the one rollout.

:func:`evaluate_supervised` rolls a trained model out on the paired Estimate id
of its id (the same scenario and seeds, hence the same episodes, as the
baselines are scored on), through :func:`train.evaluation.rollout.rollout`.
``train.evaluation.evaluate.evaluate_run`` calls it for ``kalmannet`` and
``gru`` runs, so ``obsgym evaluate --model RUN`` and ``obsgym report`` rank
them as rows on the same episodes as the baselines and the SB3 agents.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from obsgym.envs._base import SCENARIO_KWARGS
from train.config import paired_estimate_id, resolve_env_id
from train.evaluation.rollout import Rollout, rollout
from train.supervised.config import SUPERVISED_ALGOS
from train.supervised.policy import LearnedPolicy
from train.supervised.runner import load_estimator, read_config

__all__ = ["SUPERVISED_ALGOS", "evaluate_supervised", "is_supervised_run"]


def is_supervised_run(config: dict[str, Any]) -> bool:
    """Whether a run's config is a supervised (kalmannet or gru) run."""
    return config.get("algo") in SUPERVISED_ALGOS


def evaluate_supervised(
    run_dir: str | Path,
    n_episodes: int,
    seed: int,
    env_id: str | None = None,
    checkpoint: str = "final",
) -> Rollout:
    """Episodes ``seed + i`` of the paired Estimate id of ``env_id`` (default: the run's id).

    Raises
    ------
    DimensionError
        If ``env_id`` has other dimensions than the id the model was trained on.
    WeightsError
        If the weights are corrupted or do not fit the run's architecture.
    """
    config = read_config(run_dir)
    own = config["env_id"]
    target = resolve_env_id(env_id) if env_id else own
    kwargs = dict(config.get("env_kwargs") or {}) if target == own else {}
    estimator = load_estimator(run_dir, checkpoint, env_id=target, env_kwargs=kwargs)
    est_id = paired_estimate_id(target)
    scenario_kwargs = {k: v for k, v in kwargs.items() if k in ("scenario", *SCENARIO_KWARGS)}
    return rollout(
        lambda env: LearnedPolicy(estimator, env), est_id, n_episodes, seed, scenario_kwargs
    )
