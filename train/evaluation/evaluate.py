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

import gymnasium as gym
import numpy as np

from obsgym.envs._base import SCENARIO_KWARGS
from obsgym.reference import EstimatorSpec, available_estimators
from obsgym.registration import ENV_SPECS
from train.config import REPORT_SEED, CLIError, closest, paired_estimate_id, resolve_env_id
from train.evaluation.policies import BaselinePolicy
from train.evaluation.rollout import Rollout, rollout, summarize
from train.evaluation.runs import SavedRun, SkippedRun, find_runs, load_run, scan_runs
from train.evaluation.uncertain_report import evaluate_uncertain, is_uncertain
from train.supervised.evaluate import evaluate_supervised

__all__ = [
    "REPORT_SEED",
    "BaselineResult",
    "BaselineScore",
    "SavedRun",
    "SkippedRun",
    "baseline_specs",
    "evaluate_baseline",
    "evaluate_run",
    "find_runs",
    "load_run",
    "scan_runs",
    "score_baselines",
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
        policy_io=run.config.hyperparams,
    )


def baseline_specs(
    env_id: str, env_kwargs: dict[str, Any] | None = None
) -> tuple[str, dict[str, EstimatorSpec]]:
    """The Estimate id baselines of ``env_id`` run on, and the estimators that apply there."""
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


@dataclass(frozen=True)
class BaselineScore:
    """One baseline (or bound) of an id scored on the report episodes, as ``report`` scores it.

    Attributes
    ----------
    name : str
    kind : {"baseline", "bound"}
        ``bound``: not implementable (``kalman_oracle`` knows each episode's unknowns).
    scored_on : str
        The id whose episodes it ran on (a Gain id's paired Estimate id).
    design_time_s : float
        Seconds in ``spec.build()``, all sampling phases.
    summary : dict
        ``n_episodes``, ``mse_db``, ``ci_low_db``, ``ci_high_db``, ``diverged`` (and, on ids
        without unknowns, every metric of :func:`train.evaluation.rollout.summarize`).
    """

    name: str
    kind: str
    scored_on: str
    design_time_s: float
    summary: dict[str, Any]


def score_baselines(
    env_id: str, n_episodes: int, seed: int = REPORT_SEED, names: list[str] | None = None
) -> list[BaselineScore]:
    """Every applicable baseline of ``env_id`` (or those in ``names``) on the report episodes.

    The same numbers as ``obsgym report``: on ids with unknowns theta every
    baseline and bound is scored at array level against the clairvoyant bound
    (:func:`train.evaluation.uncertain_report.evaluate_uncertain`), on the
    others each baseline acts through the rollout code
    (:func:`evaluate_baseline`).
    """
    env_id = resolve_env_id(env_id)
    if is_uncertain(env_id):
        table = evaluate_uncertain(env_id, n_episodes, seed, names=names)
        return [
            BaselineScore(
                r.name,
                r.kind,
                env_id,
                r.design_time,
                {
                    "n_episodes": r.summary.n_episodes,
                    "mse_db": r.summary.mean_db,
                    "ci_low_db": r.summary.ci_low_db,
                    "ci_high_db": r.summary.ci_high_db,
                    "mean_ratio": r.summary.mean_ratio,
                    "diverged": int(np.sum(~np.isfinite(r.ratios))),
                },
            )
            for r in table.rows
            if r.summary is not None
        ]
    _, specs = baseline_specs(env_id)
    out = []
    for name, spec in specs.items():
        if names is not None and name not in names:
            continue
        b = evaluate_baseline(spec, env_id, n_episodes, seed)
        out.append(
            BaselineScore(name, "baseline", b.scored_on, b.design_time, summarize(b.rollout))
        )
    return out
