"""Scoring a supervised run like any estimator: its policy adapter through the one rollout.

:func:`evaluate_supervised` rolls a trained model out through :func:`train.sb3.rollout.rollout`:
on an Estimate id with :class:`~train.supervised.policy.LearnedPolicy`; on a **Gain** id the
model drives that Gain env, which scores it like any gain agent: a ``kalmannet`` with its gain
(:class:`~train.supervised.policy.LearnedGainPolicy`: the env's nominal observer applies
KalmanNet's gain), a ``gru`` with the gain that moves the observer's prior onto its estimate
(:class:`~train.supervised.policy.EstimateGainPolicy`).
``train.evaluation.evaluate.evaluate_run`` calls it for ``kalmannet`` and ``gru`` runs, so
``obsgym evaluate --model RUN`` and ``obsgym report`` rank them on the same episodes as the
baselines and the SB3 agents.
"""

from __future__ import annotations

from pathlib import Path

from obsgym.envs import SCENARIO_KWARGS
from train.config import resolve_env_id
from train.sb3.rollout import Rollout, rollout
from train.supervised.policy import learned_policy
from train.supervised.runner import load_estimator, read_config

__all__ = ["evaluate_supervised"]


def evaluate_supervised(
    run_dir: str | Path,
    n_episodes: int,
    seed: int,
    env_id: str | None = None,
    checkpoint: str = "final",
) -> Rollout:
    """Episodes ``seed + i`` of ``env_id`` (default: the run's id), as the module docstring says.

    Raises
    ------
    DimensionError
        If ``env_id`` has other dimensions than the id the model was trained on.
    RunFolderError
        If the weights are corrupted or do not fit the run's architecture.
    """
    config = read_config(run_dir)
    own = config["env_id"]
    target = resolve_env_id(env_id) if env_id else own
    kwargs = dict(config.get("env_kwargs") or {}) if target == own else {}
    estimator = load_estimator(run_dir, checkpoint, env_id=target, env_kwargs=kwargs)
    scenario_kwargs = {k: v for k, v in kwargs.items() if k in ("scenario", *SCENARIO_KWARGS)}
    return rollout(
        lambda env: learned_policy(estimator, env), target, n_episodes, seed, scenario_kwargs
    )
