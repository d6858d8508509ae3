"""``obsgym evaluate``: a saved model or the baselines of an id, over seeded episodes.

Models roll out through :func:`train.sb3.rollout.rollout` (SB3's ``evaluate_policy``; the
supervised ones through :mod:`train.supervised.evaluate`); baselines are the engine's rows
(:func:`train.evaluation.engine.score_id`), the numbers of ``obsgym report``. Episode ``i`` is
seeded ``seed + i``; the default first seed :data:`REPORT_SEED` is disjoint from the training seeds
and the validation seeds of the evaluation callback.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from baselines.errors import ObsGymError
from obsgym.reference import EstimatorSpec
from obsgym.registration import ENV_SPECS
from train.config import REPORT_SEED, resolve_env_id
from train.errors import ConfigError, RunFolderError
from train.evaluation.engine import DEFAULT_EPISODES, Candidate, baseline_specs, score_id
from train.evaluation.runs import (
    FiniteActions,
    SavedRun,
    SkippedRun,
    find_runs,
    load_run,
    scan_runs,
)
from train.names import closest
from train.sb3.rollout import Rollout, rollout
from train.supervised.evaluate import evaluate_supervised

__all__ = [
    "REPORT_SEED", "BaselineScore", "SavedRun", "SkippedRun", "agent_candidate",
    "baseline_by_name", "baseline_specs", "collect_runs", "evaluate_run", "find_runs", "load_run",
    "scan_runs", "score_baselines",
]  # fmt: skip


def evaluate_run(
    run: SavedRun, n_episodes: int, seed: int = REPORT_SEED, env_id: str | None = None
) -> Rollout:
    """Roll a saved model out on its id (or ``env_id``) with its env kwargs."""
    if run.supervised:  # kalmannet / gru: train.supervised.evaluate
        checkpoint = "best" if run.model_path.name.startswith("best") else "final"
        return evaluate_supervised(run.path, n_episodes, seed, env_id, checkpoint)
    target = resolve_env_id(env_id) if env_id else run.env_id
    if target != run.env_id:
        raise ConfigError(f"the model was trained on {run.env_id}; it cannot act on {target} "
                          "(other spaces)")  # fmt: skip
    return rollout(FiniteActions(run.load_model(), run.path), target, n_episodes, seed,
                   run.env_kwargs, normalizer=run.normalizer(),
                   policy_io=run.config.hyperparams)  # fmt: skip


def collect_runs(
    runs_dirs: Sequence[str | Path] = (), run_folders: Sequence[str | Path] = (), *,
    checkpoint: str = "final", trust_pickle: bool = False, trust: bool = False,
    command: str = "obsgym",
) -> tuple[list[SavedRun], list[SkippedRun]]:
    """The usable runs under ``runs_dirs`` and among ``run_folders`` (weights checked).

    Each run folder counts once (a sweep's runs usually lie under a runs folder given too;
    a folder named twice in ``run_folders`` is warned about on stderr, as ``command``).
    Folders that cannot be used are returned with their one-line reason; ``trust_pickle``
    and ``trust`` are :func:`train.evaluation.runs.load_run`'s.
    """
    runs: dict[Path, SavedRun] = {}
    skipped: list[SkippedRun] = []
    for root in runs_dirs:
        found, bad = scan_runs(root, checkpoint=checkpoint, trust_pickle=trust_pickle, trust=trust)
        for run in found:
            runs.setdefault(run.path.resolve(), run)
        skipped += bad
    named: set[Path] = set()
    for folder in map(Path, run_folders):
        try:
            run = load_run(folder, checkpoint, trust_pickle=trust_pickle, trust=trust)
            where = run.path.resolve()
            if where in named:
                print(f"{command}: warning: the run list names {folder} more than once; it is "
                      "reported once", file=sys.stderr)  # fmt: skip
            named.add(where)
            if where in runs:
                continue
            run.check()
        except (ConfigError, RunFolderError, ObsGymError, OSError, ValueError, TypeError) as err:
            skipped.append(SkippedRun(folder, str(err).splitlines()[0]))
            continue
        runs[where] = run
    return sorted(runs.values(), key=lambda r: str(r.path)), skipped


def agent_candidate(
    run: SavedRun, name: str | None = None, time_s: float = float("nan")
) -> Candidate:
    """A saved run as an ``agent`` row of the engine (it acts on the table's id)."""
    supervised = run.supervised  # kalmannet / gru (train.supervised)
    steps = run.result.get("timesteps", run.config.n_timesteps)
    kw = ", ".join(f"{k}={v}" for k, v in sorted(run.env_kwargs.items()))
    what = ("training sequence steps" if supervised else "steps") + (
        f"; env kwargs {kw}" if kw else "")  # fmt: skip
    return Candidate(name or run.label, "agent", f"{run.algo} trained {steps} {what}",
                     lambda eps: evaluate_run(run, eps.n_episodes, eps.seed, eps.env_id),
                     form="supervised" if supervised else "policy", time_s=time_s)  # fmt: skip


def baseline_by_name(env_id: str, name: str) -> EstimatorSpec:
    """The named baseline of ``env_id`` (case-insensitive); ``ConfigError`` explaining otherwise.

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
    if ids := where.get(name.lower()):
        raise ConfigError(
            f"baseline {name!r} does not apply to {env_id}; it applies to {', '.join(ids)} "
            f"({'and its Gain id' if len(ids) == 1 else 'and their Gain ids'}); "
            f"the baselines of {env_id} are {', '.join(specs)}"
        )
    close = closest(name, list(specs))
    raise ConfigError(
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
    scored_on : str
        The id whose episodes it ran on (a Gain id's paired Estimate id).
    design_time_s : float
        Seconds in ``spec.build()``, all sampling phases.
    summary : dict
        The engine row's summary (:attr:`train.evaluation.engine.Row.summary`).
    """

    name: str
    kind: str
    scored_on: str
    design_time_s: float
    summary: dict[str, Any]


def score_baselines(
    env_id: str, n_episodes: int = DEFAULT_EPISODES, seed: int = REPORT_SEED,
    names: list[str] | None = None,
) -> list[BaselineScore]:  # fmt: skip
    """Every applicable baseline of ``env_id`` (or those in ``names``) on the report episodes."""
    scores = score_id(env_id, n_episodes, seed, names=names)
    return [BaselineScore(r.name, r.kind, r.scored_on, r.time_s, r.summary) for r in scores.rows]
