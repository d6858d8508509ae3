"""``obsgym evaluate``: a saved model or a baseline on an id, over seeded episodes.

Both go through :func:`train.evaluation.rollout.rollout` (SB3's ``evaluate_policy``):
models directly, baselines through :class:`train.evaluation.policies.BaselinePolicy` on
the id itself (Estimate ids) or on its paired Estimate id (Gain ids: same
scenario and seeds, hence the same episodes). Episode ``i`` is seeded
``seed + i``; the default first seed :data:`REPORT_SEED` is disjoint from the
training seeds and the validation seeds of the evaluation callback.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from obsgym.envs._base import SCENARIO_KWARGS
from obsgym.reference import EstimatorSpec, available_estimators
from train.config import REPORT_SEED, CLIError, paired_estimate_id, resolve_env_id
from train.evaluation.policies import BaselinePolicy
from train.evaluation.rollout import Rollout, rollout
from train.evaluation.runs import SavedRun, SkippedRun, find_runs, load_run, scan_runs
from train.supervised.evaluate import evaluate_supervised

__all__ = [
    "REPORT_SEED",
    "BaselineResult",
    "SavedRun",
    "SkippedRun",
    "baseline_specs",
    "evaluate_baseline",
    "evaluate_run",
    "find_runs",
    "load_run",
    "scan_runs",
]


def evaluate_run(
    run: SavedRun, n_episodes: int, seed: int = REPORT_SEED, env_id: str | None = None
) -> Rollout:
    """Roll a saved model out on its id (or ``env_id``) with its env kwargs."""
    if run.supervised:  # kalmannet / gru: train.supervised.evaluate
        checkpoint = "best" if run.model_path.name.startswith("best") else "final"
        return evaluate_supervised(run.path, n_episodes, seed, env_id, checkpoint)
    target = resolve_env_id(env_id) if env_id else run.env_id
    if target != run.env_id:
        raise CLIError(
            f"the model was trained on {run.env_id}; it cannot act on {target} (other spaces)"
        )
    return rollout(
        run.load_model(),
        target,
        n_episodes,
        seed,
        run.env_kwargs,
        normalizer=run.normalizer(),
        policy_io=run.config["hyperparams"],
    )


def baseline_specs(
    env_id: str, env_kwargs: dict[str, Any] | None = None
) -> tuple[str, dict[str, EstimatorSpec]]:
    """The Estimate id baselines of ``env_id`` run on, and the estimators that apply there."""
    import gymnasium as gym

    est_id = paired_estimate_id(env_id)
    scenario_kwargs = {
        k: v for k, v in (env_kwargs or {}).items() if k in ("scenario", *SCENARIO_KWARGS)
    }
    env = gym.make(est_id, **scenario_kwargs)
    try:
        return est_id, available_estimators(env.unwrapped.scenario)  # type: ignore[attr-defined]
    finally:
        env.close()


@dataclass
class BaselineResult:
    """A baseline's rollout and its design time (seconds in ``build``, all phases)."""

    spec: EstimatorSpec
    rollout: Rollout
    design_time: float
    scored_on: str


def evaluate_baseline(
    spec: EstimatorSpec,
    env_id: str,
    n_episodes: int,
    seed: int = REPORT_SEED,
    env_kwargs: dict[str, Any] | None = None,
) -> BaselineResult:
    """Roll a baseline out via :class:`BaselinePolicy` on the paired Estimate id of ``env_id``."""
    est_id = paired_estimate_id(env_id)
    scenario_kwargs = {
        k: v for k, v in (env_kwargs or {}).items() if k in ("scenario", *SCENARIO_KWARGS)
    }
    holder: dict[str, BaselinePolicy] = {}

    def make(env: Any) -> BaselinePolicy:
        holder["policy"] = BaselinePolicy(spec, env)
        return holder["policy"]

    t0 = time.perf_counter()
    r = rollout(make, est_id, n_episodes, seed, scenario_kwargs)
    r.wall_time = time.perf_counter() - t0
    return BaselineResult(spec, r, holder["policy"].design_time, est_id)


def baseline_by_name(env_id: str, name: str) -> EstimatorSpec:
    """The named baseline of ``env_id`` (case-insensitive); ``CLIError`` explaining otherwise.

    The message lists the baselines of ``env_id`` and the close names among
    them; a baseline that exists but does not apply to ``env_id`` (``mcv``
    on an LTI id) is named with the ids it applies to.
    """
    from obsgym.registration import ENV_SPECS
    from train.config import closest

    env_id = resolve_env_id(env_id)
    _, specs = baseline_specs(env_id)
    folded = {k.lower(): k for k in specs}
    if name.lower() in folded:
        return specs[folded[name.lower()]]
    where: dict[str, list[str]] = {}
    for spec in ENV_SPECS:
        if spec.kind == "estimate":
            for other in baseline_specs(spec.id)[1]:
                where.setdefault(other.lower(), []).append(spec.id)
    if name.lower() in where:
        ids = where[name.lower()]
        raise CLIError(
            f"baseline {name!r} does not apply to {env_id}; it applies to {', '.join(ids)} "
            f"({'and its Gain id' if len(ids) == 1 else 'and their Gain ids'}); "
            f"the baselines of {env_id} are {', '.join(specs)}"
        )
    close = closest(name, list(specs))
    raise CLIError(
        f"unknown baseline {name!r} for {env_id}; available: {', '.join(specs)}"
        + (f" (closest: {', '.join(close)})" if close else "")
    )
